"""RBF scattered-data interpolation and image warping (paper §4.1).

Conventions, for this module and the whole engine:

- **Images** are float arrays of shape (H, W, C) with values in [0, 1]. Conversion to and from
  uint8 happens at the IO edge; `sample_bilinear` also samples uint8 images (in float, unrounded),
  which the renderer uses to move a quarter of the bytes.
- **Points** are (n, 2) arrays of (x, y) pixel coordinates: x is the column, y the row, and the
  centre of pixel ``image[row, col]`` sits at (x, y) = (col, row).

An RBF interpolant (paper eq. 1) is

    f(x) = p(x) + Σᵢ wᵢ φ(‖x − cᵢ‖; rᵢ)

with kernels

- ``"imq"`` — inverse multiquadric φ(d) = 1/√(d² + r²) (paper eq. 2, the default),
- ``"gaussian"`` — φ(d) = exp(−(d/r)²),
- ``"tps"`` — thin-plate spline φ(d) = d² log d (no radius), always with its affine term,

per-centre radii rᵢ = minⱼ≠ᵢ ‖cᵢ − cⱼ‖ (paper eq. 3) unless given, and a polynomial term p that is
the identity p(x) = x for warps (as in the paper), a full affine map (TPS), or absent.

Warps use backward mapping: for every output pixel we evaluate where to sample the source, so the
result has no holes (the paper's forward warp with scanline fill is not needed). The sampling map
may be evaluated on a coarse grid and bilinearly upsampled (paper §4.1, last paragraph).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks

Kernel = Literal["imq", "gaussian", "tps"]
Polynomial = Literal["identity", "affine", "none"]
KERNELS: tuple[str, ...] = ("imq", "gaussian", "tps")
POLYNOMIALS: tuple[str, ...] = ("identity", "affine", "none")


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["centres", "weights", "radii", "affine", "shift", "scale"],
    meta_fields=["kernel", "polynomial"],
)
@dataclasses.dataclass(frozen=True)
class RBF:
    """A fitted RBF interpolant, a JAX pytree (so it can cross `jit`, `vmap` and `grad`).

    **Fields:**

    - `centres`: (n, d) centres cᵢ.
    - `weights`: (n, k) weights wᵢ of the k output components.
    - `radii`: (n,) radii rᵢ (unused by ``"tps"``).
    - `affine`: (d + 1, k) coefficients of the affine term [1, x̂] (zero unless
      ``polynomial == "affine"``).
    - `shift`, `scale`: the kernel and the affine term see normalised coordinates
      x̂ = (x − shift) / scale (radii scaled alike). The interpolant is the same for any choice
      (every kernel here is scale-invariant up to terms the weights absorb), but in float32 the
      solve is far better conditioned on unit-sized coordinates than on pixel coordinates.
    - `kernel`, `polynomial`: static names, see the module docstring.
    """

    centres: jax.Array
    weights: jax.Array
    radii: jax.Array
    affine: jax.Array
    shift: jax.Array
    scale: jax.Array
    kernel: str
    polynomial: str


# --------------------------------------------------------------------------------------------
# Kernels and radii


def _sqdist(x: jax.Array, c: jax.Array) -> jax.Array:
    """Squared distances (m, n) between points x (m, d) and centres c (n, d)."""
    # One coordinate at a time: an (m, n, d) broadcast reduced over its short last axis is ~4×
    # slower on XLA's CPU backend.
    return sum((x[:, k, None] - c[None, :, k]) ** 2 for k in range(x.shape[1]))


def _phi(d2: jax.Array, radii: jax.Array, kernel: str) -> jax.Array:
    """The kernel as a function of the *squared* distance, so gradients stay finite at d = 0."""
    if kernel == "imq":
        return jax.lax.rsqrt(d2 + radii**2)
    if kernel == "gaussian":
        return jnp.exp(-d2 / radii**2)
    if kernel == "tps":
        safe = jnp.where(d2 > 0, d2, 1.0)
        return jnp.where(d2 > 0, 0.5 * d2 * jnp.log(safe), 0.0)
    raise ValueError(f"kernel: expected one of {KERNELS}, got {kernel!r}")


def nearest_radii(centres: jax.Array) -> jax.Array:
    """Per-centre radii rᵢ = minⱼ≠ᵢ ‖cᵢ − cⱼ‖ (paper eq. 3).

    **Arguments:**

    - `centres`: (n, d) points, n ≥ 2, all distinct.

    **Returns:** (n,) radii, in the units of `centres`.
    """
    d2 = _sqdist(centres, centres)
    n = centres.shape[0]
    d2 = jnp.where(jnp.eye(n, dtype=bool), jnp.inf, d2)
    return jnp.sqrt(jnp.min(d2, axis=1))


# --------------------------------------------------------------------------------------------
# Fitting and evaluation


def _gauss_jordan(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b, by Gauss–Jordan elimination with partial pivoting, in plain JAX.

    The rows are not swapped: each step picks the largest entry of its column among the rows not
    yet used, scales that row to a unit pivot and clears the column everywhere else; the rows are
    put in order once at the end.
    """
    n = a.shape[0]
    rows = jnp.arange(n)

    def step(i, carry):
        m, free, order = carry
        column = m[:, i]
        pivot = jnp.argmax(jnp.where(free, jnp.abs(column), -1.0))
        row = m[pivot] / m[pivot, i]
        chosen = rows == pivot
        m = jnp.where(chosen[:, None], row[None, :], m - column[:, None] * row[None, :])
        return m, free & ~chosen, order.at[i].set(pivot.astype(rows.dtype))

    start = (jnp.concatenate([a, b], axis=1), jnp.ones(n, bool), jnp.zeros_like(rows))
    m, _, order = jax.lax.fori_loop(0, n, step, start)
    return m[order, n:]


def _linear_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """`jnp.linalg.solve(a, b)` for the small kernel systems of the warps, without LAPACK.

    jaxlib 0.10.2's CPU LAPACK solve deadlocks when the same vmapped program runs from two threads
    at once (every XLA worker idle, the result never ready; `tests/test_warp.py` runs the case in
    a subprocess). These systems are small (the points and the anchors, about 50): the elimination
    costs what LAPACK's does in batches of 8 and 2× in batches of 32, 0.04 ms more per warp
    (README, *Speed*). Differentiable, through `custom_linear_solve`
    as in `jnp.linalg.solve`: the gradient solves with aᵀ rather than unrolling the loop.
    """
    fixed = jax.lax.stop_gradient(a)
    return jax.lax.custom_linear_solve(
        lambda x: a @ x,
        b,
        solve=lambda _, rhs: _gauss_jordan(fixed, rhs),
        transpose_solve=lambda _, rhs: _gauss_jordan(fixed.T, rhs),
    )


def _solve(centres: jax.Array, values: jax.Array, radii: jax.Array, kernel: str, affine: bool):
    """Weights (and affine coefficients) of the interpolant of `values` at `centres`."""
    n, d = centres.shape
    a = _phi(_sqdist(centres, centres), radii[None, :], kernel)
    if not affine:
        return _linear_solve(a, values), jnp.zeros((d + 1, values.shape[1]), values.dtype)
    p = jnp.concatenate([jnp.ones((n, 1), centres.dtype), centres], axis=1)
    top = jnp.concatenate([a, p], axis=1)
    bottom = jnp.concatenate([p.T, jnp.zeros((d + 1, d + 1), centres.dtype)], axis=1)
    rhs = jnp.concatenate([values, jnp.zeros((d + 1, values.shape[1]), values.dtype)], axis=0)
    sol = _linear_solve(jnp.concatenate([top, bottom], axis=0), rhs)
    return sol[:n], sol[n:]


def _fit(centres, values, radii, kernel: str, polynomial: str) -> RBF:
    if radii is None:
        radii = nearest_radii(centres)
    shift = jnp.mean(centres, axis=0)
    scale = jnp.maximum(jnp.max(jnp.abs(centres - shift)), 1e-12)
    rhs = values - _tile(centres, values.shape[1]) if _offset(polynomial, values, centres) else values
    weights, affine = _solve((centres - shift) / scale, rhs, radii / scale, kernel, polynomial == "affine")
    return RBF(centres, weights, radii, affine, shift, scale, kernel, polynomial)


def _tile(x: jax.Array, k: int) -> jax.Array:
    """x (m, d) repeated side by side to k columns: the identity term of k/d stacked warps."""
    return jnp.tile(x, (1, k // x.shape[1]))


def _offset(polynomial: str, values: jax.Array, centres: jax.Array) -> bool:
    """Whether the fit works on values − x (the identity term) rather than on the values.

    Always for "identity"; also for "affine" when the values are points (or stacked points):
    the affine term absorbs the identity, so the interpolant is unchanged, but small
    displacements keep float32 from losing digits to the size of pixel coordinates.
    """
    k, d = values.shape[1], centres.shape[1]
    return polynomial == "identity" or (polynomial == "affine" and k % d == 0)


def _default_polynomial(kernel: str) -> str:
    return "affine" if kernel == "tps" else "identity"


def fit_rbf(
    centres: jax.Array,
    values: jax.Array,
    *,
    kernel: Kernel = "imq",
    radii: jax.Array | None = None,
    polynomial: Polynomial | None = None,
) -> RBF:
    """Fit an RBF interpolant through `values` at `centres` (paper eqs. 1–3).

    **Arguments:**

    - `centres`: (n, d) distinct centres cᵢ (for a warp, the (x, y) control points).
    - `values`: (n, k) values to reproduce at the centres (for a warp, the matching points).
    - `kernel`: ``"imq"`` (default), ``"gaussian"`` or ``"tps"``.
    - `radii`: (n,) or scalar radii; default paper eq. 3, the distance to the nearest other
      centre. Ignored by ``"tps"``.
    - `polynomial`: ``"identity"`` (f(x) = x + Σ wᵢ φᵢ, the paper's choice; needs k = d, or
      k = m·d for m warps on the same centres, the identity repeated),
      ``"affine"`` (f(x) = a₀ + A x + Σ wᵢ φᵢ, with the usual side conditions) or ``"none"``.
      Default: ``"affine"`` for ``"tps"`` (TPS as usually defined), ``"identity"`` otherwise.

    **Returns:** an `RBF` pytree; `evaluate(rbf, centres)` reproduces `values`.

    Example:
    >>> import numpy as np
    >>> src = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    >>> rbf = fit_rbf(src, src + [1.0, 2.0])
    >>> np.allclose(evaluate(rbf, src), src + [1.0, 2.0], atol=1e-4)
    True
    """
    kernel = _checks.choice(kernel, "kernel", KERNELS)
    if polynomial is None:
        polynomial = _default_polynomial(kernel)
    polynomial = _checks.choice(polynomial, "polynomial", POLYNOMIALS)
    centres = _checks.points(centres, "centres", dim=None)
    values = _checks.float_array(values, "values")
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != centres.shape[0]:
        raise ValueError(
            f"values: expected shape ({centres.shape[0]}, k) to match centres {tuple(centres.shape)}, "
            f"got {tuple(values.shape)}"
        )
    _checks.check_finite(values, "values")
    if centres.shape[0] < (centres.shape[1] + 1 if polynomial == "affine" else 2):
        raise ValueError(f"centres: too few centres ({centres.shape[0]}) for kernel {kernel!r}")
    if polynomial == "identity" and values.shape[1] % centres.shape[1]:
        raise ValueError(
            f"polynomial: 'identity' needs values of the centres' dimension {centres.shape[1]} "
            "(or a multiple of it, for stacked warps), "
            f"got {values.shape[1]}; use polynomial='none' or 'affine'"
        )
    _checks.distinct(centres, "centres")
    dtype = jnp.result_type(centres.dtype, values.dtype)
    centres, values = centres.astype(dtype), values.astype(dtype)
    if radii is not None:
        radii = _checks.per_point(radii, "radii", centres.shape[0], dtype)
        if kernel != "tps":
            _checks.positive(radii, "radii")
    return _fit_jit(centres, values, radii, kernel, polynomial)


_fit_jit = jax.jit(_fit, static_argnums=(3, 4))


def _kernel_sum(rbf: RBF, x: jax.Array) -> jax.Array:
    """Σᵢ wᵢ φᵢ(x), without the polynomial term."""
    xn = (x - rbf.shift) / rbf.scale
    cn = (rbf.centres - rbf.shift) / rbf.scale
    phi = _phi(_sqdist(xn, cn), (rbf.radii / rbf.scale)[None, :], rbf.kernel)
    # k is 2 or 4: one multiply-add per column beats a skinny matmul on XLA CPU, batched or not
    return jnp.stack([phi @ rbf.weights[:, j] for j in range(rbf.weights.shape[1])], axis=1)


def _kernel_sum_streamed(rbf: RBF, x: jax.Array) -> jax.Array:
    """As `_kernel_sum`, one centre at a time, so that XLA fuses the whole sum into one pass over
    `x` and never writes the (m, n) kernel matrix (for a dense window of a batch of frames, tens
    of megabytes of memory traffic).

    The IMQ and gaussian kernels are evaluated on pixel coordinates, not normalised ones (the IMQ
    kernel is homogeneous of degree −1, so the scale moves into the weights): `x` then stays a
    constant shared by every frame of a vmapped batch, which keeps the fusion a single pass.
    """
    if rbf.kernel == "tps":
        xn, cn = (x - rbf.shift) / rbf.scale, (rbf.centres - rbf.shift) / rbf.scale
        radii, weights = None, rbf.weights
    else:
        xn, cn, radii = x, rbf.centres, rbf.radii
        weights = rbf.weights * rbf.scale if rbf.kernel == "imq" else rbf.weights
    k = rbf.weights.shape[1]
    # every term at the output's full (m, k) shape: a chain of same-shape elementwise ops, which
    # XLA fuses whole (a (m, 1) kernel broadcast over k is left unfused, one pass per centre)
    px, py = jnp.broadcast_to(xn[:, 0:1], (x.shape[0], k)), jnp.broadcast_to(xn[:, 1:2], (x.shape[0], k))
    out = jnp.zeros((x.shape[0], k), rbf.weights.dtype)
    for i in range(cn.shape[0]):
        d2 = (px - cn[i, 0]) ** 2 + (py - cn[i, 1]) ** 2
        out = out + _phi(d2, None if radii is None else radii[i], rbf.kernel) * weights[i]
    return out


def _with_polynomial(rbf: RBF, out: jax.Array, x: jax.Array, *, minus_x: bool = False) -> jax.Array:
    """A kernel sum `out` at the points `x` completed to f(x), or with `minus_x` to f(x) − x.

    Where the fit works on values − x (`_offset`) the kernel sum already is f(x) − x, so the
    identity is added for f(x) and never added and subtracted again for f(x) − x, which in float32
    would lose the small displacement's digits to the size of pixel coordinates.
    """
    if rbf.polynomial == "affine":
        out = out + rbf.affine[0] + ((x - rbf.shift) / rbf.scale) @ rbf.affine[1:]
    offset = _offset(rbf.polynomial, out, x)
    if offset and not minus_x:
        out = out + _tile(x, out.shape[1])
    elif minus_x and not offset:
        out = out - _tile(x, out.shape[1])
    return out


def _evaluate(rbf: RBF, x: jax.Array) -> jax.Array:
    return _with_polynomial(rbf, _kernel_sum(rbf, x), x)


def evaluate(rbf: RBF, query_points: jax.Array) -> jax.Array:
    """Evaluate a fitted interpolant.

    **Arguments:**

    - `rbf`: from `fit_rbf`.
    - `query_points`: (m, d) points.

    **Returns:** (m, k) values.
    """
    x = _checks.points(query_points, "query_points", dim=rbf.centres.shape[1])
    return _evaluate_jit(rbf, x.astype(rbf.weights.dtype))


_evaluate_jit = jax.jit(_evaluate)


# --------------------------------------------------------------------------------------------
# Coarse grids and sampling maps


def grid_shape(height: int, width: int, grid: int) -> tuple[int, int]:
    """Number of coarse-grid nodes (rows, cols) at stride `grid` covering an H×W image."""
    return (math.ceil((height - 1) / grid) + 1, math.ceil((width - 1) / grid) + 1)


def _upsample_rows(field: jax.Array, n: int, stride: int) -> jax.Array:
    """Linear interpolation along axis 0 from nodes 0, s, 2s, … to rows 0 … n−1.

    Node i covers rows i·s … i·s + s − 1 with weights (1 − a/s, a/s): a broadcast and a reshape,
    no gather and no matmul.
    """
    shape = (1, stride) + (1,) * (field.ndim - 1)
    frac = jnp.asarray(np.arange(stride) / stride, field.dtype).reshape(shape)
    inner = field[:-1, None] * (1 - frac) + field[1:, None] * frac
    return jnp.concatenate([inner.reshape((-1, *field.shape[1:])), field[-1:]], axis=0)[:n]


def _upsample_cols(field: jax.Array, n: int, stride: int) -> jax.Array:
    """As `_upsample_rows`, along axis 1 of an (h, m, k) field."""
    frac = jnp.asarray(np.arange(stride) / stride, field.dtype).reshape(1, 1, stride, 1)
    inner = field[:, :-1, None] * (1 - frac) + field[:, 1:, None] * frac
    h, _, k = field.shape
    return jnp.concatenate([inner.reshape(h, -1, k), field[:, -1:]], axis=1)[:, :n]


def _grid_nodes(height: int, width: int, stride: int, dtype) -> jax.Array:
    gh, gw = grid_shape(height, width, stride)
    ys, xs = np.meshgrid(np.arange(gh) * stride, np.arange(gw) * stride, indexing="ij")
    return jnp.asarray(np.stack([xs.ravel(), ys.ravel()], axis=1), dtype=dtype)


def _upsample(field: jax.Array, height: int, width: int, stride: int) -> jax.Array:
    """Bilinearly upsample a (gh, gw, k) node field to (H, W, k); separable, one axis at a time."""
    if stride == 1:
        return field
    return _upsample_cols(_upsample_rows(field, height, stride), width, stride)


def _pixel_coords(height: int, width: int, dtype) -> jax.Array:
    """(H, W, 2) (x, y) of every pixel, from iotas: XLA computes them where they are used, where
    a constant array would be read from memory (0.3 ms of a 0.7 ms upsampled map at 512²)."""
    ys = jax.lax.broadcasted_iota(dtype, (height, width), 0)
    xs = jax.lax.broadcasted_iota(dtype, (height, width), 1)
    return jnp.stack([xs, ys], axis=-1)


def _patch_origin(
    focus: jax.Array, height: int, width: int, patch: tuple[int, int], stride: int = 1
) -> jax.Array:
    """Top-left (row, col) of a patch of size `patch` centred on the bounding box of `focus`,
    moved down to a multiple of `stride` (so that the coarse-grid nodes that cover it are a block
    of the grid's)."""
    lo, hi = jnp.min(focus, axis=0), jnp.max(focus, axis=0)
    centre = 0.5 * (lo + hi)
    col = jnp.clip(jnp.round(centre[0] - patch[1] / 2), 0, width - patch[1])
    row = jnp.clip(jnp.round(centre[1] - patch[0] / 2), 0, height - patch[0])
    origin = jnp.stack([row, col]).astype(jnp.int32)
    return (origin // stride) * stride


#: A kernel is sharp, and needs exact evaluation near its centre, when its radius is under this
#: many grid cells: the coarse grid's bilinear error on an IMQ kernel of radius r is about
#: (stride / r)² / 8 of its peak, under 1.4 % from three cells up.
SHARP_CELLS = 3.0


class Window(NamedTuple):
    """A dense patch at a fixed place, for programs that warp many frames of one head.

    `rows` × `cols` pixels from (`row`, `col`), both multiples of the grid stride. Inside it the
    kernels of the centres listed in `exact` (indices into dst points + anchors: the sharp ones,
    with radii of a few grid cells or less) are evaluated exactly, the rest (smooth there) through
    the coarse grid. Static and hashable, so one compiled program serves every frame; `window_for`
    builds one.
    """

    rows: int
    cols: int
    row: int
    col: int
    exact: tuple[int, ...]


def window_for(
    shape: tuple[int, int], stride: int, points, anchors=None, *, margin: int = 3,
    sharp: float = SHARP_CELLS,
) -> Window | None:  # fmt: skip
    """The static `Window` for every destination shape a program will warp onto.

    A centre's kernel needs exact evaluation where its radius (paper eq. 3) is under `sharp` grid
    cells (`SHARP_CELLS`) in any of the shapes. The window is the
    bounding box of those points plus `margin` cells; anchors within two cells of it with sharp
    kernels are evaluated exactly too.

    **Arguments:**

    - `shape`: image (rows, cols); `stride`: the coarse-grid stride.
    - `points`: (s, n, 2) destination shapes, all of them (e.g. every viseme of a head).
    - `anchors`: optional (m, 2) fixed points, the centres after the n points.

    **Returns:** the window, or None when `stride` is 1 (the map is dense anyway).
    """
    height, width = shape
    if stride == 1:
        return None
    sets = np.asarray(points, np.float64).reshape(-1, *np.shape(points)[-2:])
    n = sets.shape[1]
    fixed = np.zeros((0, 2)) if anchors is None else np.asarray(anchors, np.float64)
    radius = np.full(n + len(fixed), np.inf)
    for pts in sets:
        c = np.concatenate([pts, fixed])
        d2 = ((c[:, None] - c[None]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        radius = np.minimum(radius, np.sqrt(d2.min(axis=1)))
    is_sharp = radius < sharp * stride
    if not is_sharp[:n].any():
        is_sharp[:n] = True
    focus = sets[:, is_sharp[:n]].reshape(-1, 2)
    lo = focus.min(axis=0) - margin * stride
    hi = focus.max(axis=0) + margin * stride
    row = int(np.clip(np.floor(lo[1] / stride), 0, None)) * stride
    col = int(np.clip(np.floor(lo[0] / stride), 0, None)) * stride
    rows = min(height - row, math.ceil((hi[1] + 1 - row) / stride) * stride)
    cols = min(width - col, math.ceil((hi[0] + 1 - col) / stride) * stride)
    reach = 2 * stride
    near_x = (fixed[:, 0] > col - reach) & (fixed[:, 0] < col + cols + reach)
    near = near_x & (fixed[:, 1] > row - reach) & (fixed[:, 1] < row + rows + reach)
    exact = np.flatnonzero(np.concatenate([is_sharp[:n], is_sharp[n:] & near]))
    return Window(rows, cols, row, col, tuple(int(i) for i in exact))


def window_fields(rbf: RBF, shape: tuple[int, int], stride: int, win: Window):
    """The small arrays that determine a windowed displacement field (see `compose_window`).

    **Returns:** ``(nodes, rest, exact)``: the displacement at the coarse-grid nodes
    (gh, gw, k); the part of it not due to the window's exact centres (gh, gw, k); and those
    centres' exact displacement at every pixel of the window (rows, cols, k).

    Kept apart from `compose_window` because XLA's CPU backend, given both in one program, fuses
    the window's kernel sums into the full-image update and evaluates them at every pixel; as two
    programs the costly part runs once, over the window only.
    """
    height, width = shape
    gh, gw = grid_shape(height, width, stride)
    k = rbf.weights.shape[1]
    nodes = _grid_nodes(height, width, stride, rbf.weights.dtype)
    node_disp = (_evaluate(rbf, nodes) - _tile(nodes, k)).reshape(gh, gw, k)
    sub = _subset(rbf, win.exact)
    rest = node_disp - _kernel_sum(sub, nodes).reshape(gh, gw, k)
    ys, xs = np.mgrid[win.row : win.row + win.rows, win.col : win.col + win.cols]
    pix = jnp.asarray(np.stack([xs.ravel(), ys.ravel()], axis=1), rbf.weights.dtype)
    exact = _kernel_sum_streamed(sub, pix).reshape(win.rows, win.cols, k)
    return node_disp, rest, exact


def compose_window(fields, shape: tuple[int, int], stride: int, win: Window) -> jax.Array:
    """The (H, W, k) displacement from `window_fields`: the nodes upsampled, and inside the window
    the exact part plus the rest upsampled from the nodes that cover it."""
    node_disp, rest, exact = fields
    return _paste(node_disp, rest, exact, (win.row, win.col), (win.rows, win.cols), shape, stride)


def _paste(nodes, rest, exact, origin, size: tuple[int, int], shape: tuple[int, int], stride: int):
    """The upsampled `nodes`, with the block of `size` pixels at `origin` (row, col; a multiple of
    the stride, fixed or traced) replaced by `exact` plus `rest` upsampled from the nodes that
    cover it (the halves of `compose_window` and `compose_patch`)."""
    rows, cols = size
    nr, nc = math.ceil((rows - 1) / stride) + 1, math.ceil((cols - 1) / stride) + 1
    row, col = jnp.asarray(origin, jnp.int32)  # one index type, with or without x64
    zero = jnp.int32(0)
    block = jax.lax.dynamic_slice(rest, (row // stride, col // stride, zero), (nr, nc, rest.shape[2]))
    inside = exact + _upsample(block, rows, cols, stride)
    disp = _upsample(nodes, *shape, stride)
    return jax.lax.dynamic_update_slice(disp, inside, (row, col, zero))


def _displacements(
    rbf: RBF,
    height: int,
    width: int,
    stride: int,
    patch: tuple[int, int] | Window | None = None,
    focus: jax.Array | None = None,
) -> jax.Array:
    """Displacement f(x) − x of every pixel, (H, W, k).

    Evaluated on the coarse grid of `stride` and bilinearly upsampled; inside a `patch` (rows, cols)
    around the `focus` points, or inside a static `Window`, the sharp kernels are evaluated exactly
    (`patch_fields`, `window_fields`). In one program: the public functions run the two halves as
    two, which XLA's CPU backend runs faster (`patch_fields` says why).
    """
    if isinstance(patch, Window) and stride > 1:
        fields = window_fields(rbf, (height, width), stride, patch)
        return compose_window(fields, (height, width), stride, patch)
    if patch is not None and stride > 1:
        fields = patch_fields(rbf, (height, width), stride, patch, focus)
        return compose_patch(fields, (height, width), stride, patch)
    if stride == 1:  # dense: streamed (see `_displacement`)
        pixels = _grid_nodes(height, width, 1, rbf.weights.dtype)
        return _displacement(rbf, pixels).reshape(height, width, rbf.weights.shape[1])
    return _upsample(_node_displacements(rbf, height, width, stride), height, width, stride)


def _node_displacements(rbf: RBF, height: int, width: int, stride: int, *, streamed: bool = False):
    """f(x) − x at the coarse-grid nodes, (gh, gw, k).

    Through the kernel matrix by default: where the upsampling follows in the same program, a
    streamed sum would be fused into it and evaluated again at every pixel (8.7 ms instead of 1.1
    at 256²). `streamed` for programs that end at the nodes (`patch_fields`, `_plain_nodes`),
    where the streamed sum is the faster (2.2 against 3.2 ms for a batch of 32 at 256²).
    """
    k = rbf.weights.shape[1]
    nodes = _grid_nodes(height, width, stride, rbf.weights.dtype)
    disp = _displacement(rbf, nodes) if streamed else _evaluate(rbf, nodes) - _tile(nodes, k)
    return disp.reshape(*grid_shape(height, width, stride), k)


class Patch(NamedTuple):
    """A resolved dense patch: its size, and which anchors' kernels are evaluated exactly in it.

    `anchors`: indices into the anchors of those whose nearest other anchor is within
    `SHARP_CELLS` grid cells (their kernels are too narrow for the coarse grid), or None for all
    of them (when the anchors are not known in advance, under a trace). `sharp_anchors` picks them.
    """

    rows: int
    cols: int
    anchors: tuple[int, ...] | None = None


def sharp_anchors(anchors, stride: int) -> tuple[int, ...] | None:
    """Indices of the `anchors` closer than `SHARP_CELLS` grid cells to another anchor; None when
    they are traced (not known in advance), which makes every anchor exact."""
    if anchors is None:
        return ()
    if not _checks.is_concrete(anchors):
        return None
    a = np.asarray(anchors, np.float64)
    if len(a) < 2:
        return ()
    d2 = ((a[:, None] - a[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return tuple(int(i) for i in np.flatnonzero(d2.min(axis=1) < (SHARP_CELLS * stride) ** 2))


def _subset(rbf: RBF, index) -> RBF:
    """The kernels of the interpolant's centres `index` alone, for their sum.

    A thin-plate spline's come in pixel units (its normalisation moved into the weights: the
    kernel is scale-invariant only up to a quadratic, which the side conditions cancel in the full
    sum but not in a part of it), so that what the rest of the sum leaves to a coarse grid is the
    same however the spline was solved.
    """
    index = np.asarray(index, np.int32)
    sub = dataclasses.replace(
        rbf, centres=rbf.centres[index], weights=rbf.weights[index], radii=rbf.radii[index]
    )
    if rbf.kernel == "tps":
        unit = dict(shift=jnp.zeros_like(rbf.shift), scale=jnp.ones_like(rbf.scale))
        sub = dataclasses.replace(sub, weights=sub.weights / rbf.scale**2, **unit)
    return sub


def patch_fields(
    rbf: RBF, shape: tuple[int, int], stride: int, patch: tuple[int, int] | Patch, focus: jax.Array
):
    """The small arrays that determine a patched displacement field (see `compose_patch`).

    The patch (rows, cols) is centred on the bounding box of the `focus` points, which are the
    interpolant's first centres (the moving points; any further centres are fixed anchors), and
    placed on a multiple of the stride. Inside it the kernels of the focus points are evaluated
    exactly, one pixel at a time: they are close together and move apart (closed lips opening),
    which no coarse grid follows. So are the kernels of the anchors that `patch` lists (a `Patch`;
    a plain (rows, cols) lists all of them): those close to another anchor, whose radii (paper
    eq. 3) are too small for the grid. The other anchors' kernels and the polynomial term are
    smooth and come, like everywhere else, from the coarse grid.

    **Returns:** ``(nodes, sharp, exact, origin)``: the displacement at the coarse-grid nodes
    (gh, gw, k); the part of it due to the exact kernels (the focus points' and the listed
    anchors'), at the nodes; those kernels' sum at every pixel of the patch (rows, cols, k); and
    the patch's top-left (row, col).

    Kept apart from `compose_patch` in the public functions because XLA's CPU backend, given both
    in one program, runs the pair about 1.5× slower (at 512²: 3.1 against 1.9 ms for the map).
    The difference ``nodes − sharp`` is left to `compose_patch` for the same reason: a streamed
    sum used twice in one program (returned, and subtracted from) is not fused into one pass but
    split into a pass per centre, 4.0 against 2.7 ms of node sums for a batch of 32 at 256².
    """
    height, width = shape
    n = focus.shape[0]
    listed = patch.anchors if isinstance(patch, Patch) else None
    listed = range(rbf.centres.shape[0] - n) if listed is None else listed
    sharp = _subset(rbf, [*range(n), *(n + i for i in listed)])
    # streamed sums at the nodes: in this program no upsampling follows for XLA to fuse them into
    nodes = _node_displacements(rbf, height, width, stride, streamed=True)
    grid = _grid_nodes(height, width, stride, rbf.weights.dtype)
    at_nodes = _kernel_sum_streamed(sharp, grid).reshape(nodes.shape)
    origin = _patch_origin(focus, height, width, patch, stride)
    # the centres move by −origin rather than the pixels by +origin (distances do not change): the
    # patch's pixel grid stays one constant for every member of a batch, and XLA fuses the
    # streamed sum into one pass over it (2.5× faster than the kernel matrix for a vmapped batch)
    shift = origin[::-1].astype(rbf.weights.dtype)
    moved = dataclasses.replace(sharp, centres=sharp.centres - shift, shift=sharp.shift - shift)
    local = _pixel_coords(patch[0], patch[1], rbf.weights.dtype).reshape(-1, 2)
    exact = _kernel_sum_streamed(moved, local).reshape(patch[0], patch[1], -1)
    return nodes, at_nodes, exact, origin


def compose_patch(fields, shape: tuple[int, int], stride: int, patch: tuple[int, int]) -> jax.Array:
    """The (H, W, k) displacement from `patch_fields`: the nodes upsampled, and inside the patch
    the exact part plus the rest (nodes − sharp) upsampled from the block of nodes that covers it."""
    nodes, sharp, exact, origin = fields
    return _paste(nodes, nodes - sharp, exact, origin, tuple(patch[:2]), shape, stride)


def _displacement(rbf: RBF, x: jax.Array) -> jax.Array:
    """f(x) − x at the points `x`, (m, k).

    The kernel sum is streamed (`_kernel_sum_streamed`): XLA fuses it into a single pass that never
    writes the (m, n) kernel matrix. Against `_evaluate`, on 22 points + 28 anchors: a dense 256²
    map 4× faster, 1024² 1.7×.
    """
    return _with_polynomial(rbf, _kernel_sum_streamed(rbf, x), x, minus_x=True)


def _warp_rbf(src, dst, anchors, kernel: str, radii) -> RBF:
    """The backward warp's RBF: from `dst` (+ fixed anchors) to `src` (+ the same anchors)."""
    centres, values = dst, src
    if anchors is not None:
        centres = jnp.concatenate([dst, anchors], axis=0)
        values = jnp.concatenate([src, anchors], axis=0)
    return _fit(centres, values, radii, kernel, _default_polynomial(kernel))


def _map_from(src, dst, anchors, shape, kernel, stride, radii, patch=None):
    """Backward sampling map (H, W, 2): for each output pixel, where to read the source."""
    rbf = _warp_rbf(src, dst, anchors, kernel, radii)
    height, width = shape
    disp = _displacements(rbf, height, width, stride, patch, dst)
    return _pixel_coords(height, width, rbf.weights.dtype) + disp


def _patch_map_fields(src, dst, anchors, shape, kernel, stride, radii, patch):
    """First program of a patched map: the solve and `patch_fields`."""
    return patch_fields(_warp_rbf(src, dst, anchors, kernel, radii), shape, stride, patch, dst)


def _patch_map_compose(fields, shape, stride, patch):
    """Second program of a patched map: the map from `patch_fields`' arrays."""
    return _pixel_coords(*shape, fields[0].dtype) + compose_patch(fields, shape, stride, patch)


def _plain_nodes(src, dst, anchors, shape, kernel, stride, radii):
    """First program of a plain coarse-grid map: the solve and the displacement at the nodes
    (streamed sums: no upsampling follows in this program)."""
    return _node_displacements(_warp_rbf(src, dst, anchors, kernel, radii), *shape, stride, streamed=True)


def _plain_compose(nodes, shape, stride):
    """Second program of a plain coarse-grid map: the nodes upsampled, plus the pixel grid."""
    return _pixel_coords(*shape, nodes.dtype) + _upsample(nodes, *shape, stride)


_map_jit = jax.jit(_map_from, static_argnums=(3, 4, 5, 7))
_plain_nodes_jit = jax.jit(_plain_nodes, static_argnums=(3, 4, 5))
_plain_compose_jit = jax.jit(_plain_compose, static_argnums=(1, 2))
_plain_nodes_batch_jit = jax.jit(
    jax.vmap(_plain_nodes, in_axes=(0, 0, None, None, None, None, None)), static_argnums=(3, 4, 5)
)
_plain_compose_batch_jit = jax.jit(jax.vmap(_plain_compose, in_axes=(0, None, None)), static_argnums=(1, 2))
_patch_fields_jit = jax.jit(_patch_map_fields, static_argnums=(3, 4, 5, 7))
_patch_compose_jit = jax.jit(_patch_map_compose, static_argnums=(1, 2, 3))
_map_batch_jit = jax.jit(
    jax.vmap(_map_from, in_axes=(0, 0, None, None, None, None, None, None)), static_argnums=(3, 4, 5, 7)
)
_patch_fields_batch_jit = jax.jit(
    jax.vmap(_patch_map_fields, in_axes=(0, 0, None, None, None, None, None, None)),
    static_argnums=(3, 4, 5, 7),
)
_patch_compose_batch_jit = jax.jit(
    jax.vmap(_patch_map_compose, in_axes=(0, None, None, None)), static_argnums=(1, 2, 3)
)


def _sampling_map(src, dst, anchors, shape, kernel, stride, radii, patch, *, batch: bool = False):
    """The backward map from checked arguments: as one program when dense, otherwise as two (the
    small fields, then the full-resolution map), which XLA's CPU backend runs faster."""
    if stride == 1:
        return (_map_batch_jit if batch else _map_jit)(src, dst, anchors, shape, kernel, stride, radii, patch)
    if patch is None:
        solve = _plain_nodes_batch_jit if batch else _plain_nodes_jit
        nodes = solve(src, dst, anchors, shape, kernel, stride, radii)
        return (_plain_compose_batch_jit if batch else _plain_compose_jit)(nodes, shape, stride)
    if batch:
        fields = _patch_fields_batch_jit(src, dst, anchors, shape, kernel, stride, radii, patch)
        return _patch_compose_batch_jit(fields, shape, stride, patch)
    fields = _patch_fields_jit(src, dst, anchors, shape, kernel, stride, radii, patch)
    return _patch_compose_jit(fields, shape, stride, patch)


def sample_bilinear(image: jax.Array, coords: jax.Array) -> jax.Array:
    """Sample `image` (H, W, C) at (x, y) `coords` (..., 2), clamping at the border.

    A float image gives its own dtype; an integer one (uint8) is interpolated in the coordinates'
    float dtype, unrounded. Differentiable in both the pixels and the coordinates.
    """
    height, width = image.shape[:2]
    x = jnp.clip(coords[..., 0], 0.0, width - 1)
    y = jnp.clip(coords[..., 1], 0.0, height - 1)
    x0 = jnp.minimum(jnp.floor(x), width - 2)
    y0 = jnp.minimum(jnp.floor(y), height - 2)
    # integer images (uint8 frames) are interpolated in the coordinates' float type
    dtype = image.dtype if jnp.issubdtype(image.dtype, jnp.floating) else coords.dtype
    fx = (x - x0)[..., None].astype(dtype)
    fy = (y - y0)[..., None].astype(dtype)
    idx = y0.astype(jnp.int32) * width + x0.astype(jnp.int32)
    flat = image.reshape(height * width, image.shape[2])

    def take(i):
        return jnp.take(flat, i, axis=0, mode="clip").astype(dtype)

    top = take(idx) * (1 - fx) + take(idx + 1) * fx
    bottom = take(idx + width) * (1 - fx) + take(idx + width + 1) * fx
    return top * (1 - fy) + bottom * fy


_sample_jit = jax.jit(sample_bilinear)


def _coords_for(image: jax.Array, coords: jax.Array) -> jax.Array:
    """A sampling map in the image's float dtype (kept as it is for integer images)."""
    return coords.astype(image.dtype) if jnp.issubdtype(image.dtype, jnp.floating) else coords


# --------------------------------------------------------------------------------------------
# Public warp API


def auto_grid(height: int, width: int) -> int:
    """The coarse-grid stride that ``grid="auto"`` picks for an H×W image: 8, or less below 128².

    Stride 8 with the dense patch of `auto_patch` keeps the map within 0.35 px of the dense map on
    face-like configurations (22 lip and chin points plus anchors, closed ↔ open mouths) from 128²
    to 1024²; `tests/test_warp.py` checks the bound and `benchmarks/warp.py` prints the figures.
    """
    return max(1, min(8, min(height, width) // 16))


def auto_patch(height: int, width: int, stride: int, focus) -> tuple[int, int] | None:
    """The size (rows, cols) of the dense patch that ``patch="auto"`` puts around `focus` points.

    The map is sharpest between nearby control points that move apart (closed lips opening), where
    no coarse grid can follow it: the paper's plain coarse grid is off by several pixels there
    (`benchmarks/warp.py`). Inside the bounding box of the moving points plus a margin of two grid
    cells (less one cell, at most, where the patch is moved onto the grid), the moving points'
    kernels (and those of anchors close together) are therefore evaluated exactly (`patch_fields`);
    elsewhere, and for the other kernels, the field is smooth and the coarse grid is accurate.
    Sizes are rounded up to multiples of 8 so that shapes, and so compilations, repeat.
    """
    if stride == 1:
        return None
    if focus is None or not _checks.is_concrete(focus):
        return (height, width)
    f = np.asarray(focus, dtype=np.float64)
    ext = f.max(axis=0) - f.min(axis=0) + 4 * stride
    rows = min(height, int(math.ceil(ext[1] / 8) * 8))
    cols = min(width, int(math.ceil(ext[0] / 8) * 8))
    return (rows, cols)


def _warp_args(image, src_points, dst_points, kernel, grid, anchors, radii, patch):
    image = _checks.image(image, "image")
    src = _checks.points(src_points, "src_points")
    dst = _checks.points(dst_points, "dst_points", n=src.shape[0])
    kernel = _checks.choice(kernel, "kernel", KERNELS)
    dtype = np.result_type(src.dtype, dst.dtype)
    if anchors is not None:
        anchors = _checks.points(anchors, "anchors")
        dtype = np.result_type(dtype, anchors.dtype)
        anchors = _checks.cast(anchors, dtype)
    src, dst = _checks.cast(src, dtype), _checks.cast(dst, dtype)
    centres = _checks.join(dst, anchors)
    if centres.shape[0] < (3 if kernel == "tps" else 2):
        raise ValueError(f"dst_points: too few control points ({centres.shape[0]}) for kernel {kernel!r}")
    _checks.distinct(centres, "dst_points" if anchors is None else "dst_points + anchors")
    grid = _resolve_grid(grid, image.shape[0], image.shape[1])
    patch = _resolve_patch(patch, image.shape[0], image.shape[1], grid, dst, anchors)
    if radii is not None:
        radii = _checks.per_point(radii, "radii", centres.shape[0], dtype)
        if kernel != "tps":
            _checks.positive(radii, "radii")
    return image, src, dst, anchors, grid, radii, patch


def _resolve_grid(grid, height: int, width: int) -> int:
    if isinstance(grid, str) and grid == "auto":
        return auto_grid(height, width)
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 1:
        raise ValueError(f"grid: expected a positive integer stride or 'auto', got {grid!r}")
    return int(grid)


def _resolve_patch(patch, height: int, width: int, stride: int, focus, anchors=None) -> Patch | None:
    if patch is None or stride == 1:
        if patch is not None and not (isinstance(patch, str) and patch == "auto"):
            _patch_size(patch, height, width)  # still checked
        return None
    size = auto_patch(height, width, stride, focus) if isinstance(patch, str) and patch == "auto" else None
    if size is None:
        size = _patch_size(patch, height, width)
    return Patch(*size, sharp_anchors(anchors, stride))


def _patch_size(patch, height: int, width: int) -> tuple[int, int]:
    if isinstance(patch, str):
        raise ValueError(f"patch: expected 'auto', None or (rows, cols), got {patch!r}")
    try:
        rows, cols = (int(v) for v in patch)
    except (TypeError, ValueError):
        raise ValueError(f"patch: expected 'auto', None or (rows, cols), got {patch!r}") from None
    if not (1 <= rows <= height and 1 <= cols <= width):
        raise ValueError(f"patch: expected 1 ≤ rows ≤ {height} and 1 ≤ cols ≤ {width}, got {(rows, cols)}")
    return rows, cols


def sampling_map(
    shape: tuple[int, int],
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
) -> jax.Array:
    """The backward map of a warp: for each output pixel, the (x, y) source position to sample.

    The RBF is solved from `dst_points` to `src_points` (plus fixed `anchors`) and evaluated on a
    coarse grid of stride `grid`, then bilinearly upsampled; inside `patch` its sharp kernels are
    evaluated exactly. Arguments as in `warp_image`.

    **Returns:** (H, W, 2) array of (x, y) source coordinates.
    """
    height, width = (int(s) for s in shape)
    dummy = jnp.zeros((max(height, 2), max(width, 2), 1), jnp.float32)
    _, src, dst, anchors, grid, radii, patch = _warp_args(
        dummy, src_points, dst_points, kernel, grid, anchors, radii, patch
    )
    return _sampling_map(src, dst, anchors, (height, width), kernel, grid, radii, patch)


def warp_image(
    image: jax.Array,
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
) -> jax.Array:
    """Warp `image` so that what sat at `src_points` now sits at `dst_points` (paper §4.1).

    **Arguments:**

    - `image`: (H, W, C) float image in [0, 1].
    - `src_points`, `dst_points`: (n, 2) matching (x, y) control points.
    - `kernel`: ``"imq"`` (default), ``"gaussian"`` or ``"tps"``.
    - `grid`: stride of the coarse grid on which the map is evaluated and then bilinearly
      upsampled (paper §4.1); ``1`` is dense; ``"auto"`` (default) is 8, less for small images
      (`auto_grid`).
    - `patch`: size (rows, cols) of a window around `dst_points` where the kernels of the moving
      points, and of anchors within three grid cells of another anchor, are evaluated exactly at
      every pixel (the rest of the map, smooth there, still comes from the grid); ``"auto"``
      (default) sizes it from their bounding box (`auto_patch`), which keeps the map within 0.5 px
      of the dense one; ``None`` is the paper's plain coarse grid, faster but off by pixels between
      nearby moving points such as the lips.
    - `anchors`: optional (m, 2) points that stay fixed (image border, upper face), so the rest
      of the head does not drift.
    - `radii`: optional per-centre radii (paper eq. 3 by default).

    **Returns:** the warped (H, W, C) image. Backward mapping with bilinear sampling clamped at
    the border: no holes. Differentiable in the image and in the points.
    """
    image, src, dst, anchors, grid, radii, patch = _warp_args(
        image, src_points, dst_points, kernel, grid, anchors, radii, patch
    )
    coords = _sampling_map(src, dst, anchors, tuple(image.shape[:2]), kernel, grid, radii, patch)
    # Two separate programs on purpose: fused into one, XLA's CPU backend recomputes the map
    # inside each of the four gathers (DESIGN.md, performance notes).
    return _sample_jit(image, _checks.cast(coords, image.dtype))


_sample_batch_jit = jax.jit(jax.vmap(sample_bilinear))
# one image warped many ways: sampled where it is, not copied B times first
_sample_shared_jit = jax.jit(jax.vmap(sample_bilinear, in_axes=(None, 0)))


def warp_batch(
    images: jax.Array,
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
) -> jax.Array:
    """`warp_image` over a batch, vmapped: one compile per batch size and image size.

    **Arguments:**

    - `images`: (B, H, W, C) images, or one (H, W, C) image warped B ways.
    - `src_points`, `dst_points`: (B, n, 2) point sets, or (n, 2) shared by the whole batch.
    - other options as in `warp_image` (the radii are always those of paper eq. 3).

    **Returns:** (B, H, W, C) warped images.
    """
    images = _checks.float_array(images, "images")
    if images.ndim not in (3, 4):
        raise ValueError(
            f"images: expected (B, H, W, C) images or one (H, W, C) image, got shape {images.shape}"
        )
    src = _checks.float_array(src_points, "src_points")
    dst = _checks.float_array(dst_points, "dst_points")
    sizes = {a.shape[0] for a, nd in ((images, 4), (src, 3), (dst, 3)) if a.ndim == nd}
    if len(sizes) != 1 or src.shape[-1:] != (2,) or dst.shape[-2:] != src.shape[-2:]:
        raise ValueError(
            "images, src_points, dst_points: expected a batch (B, …) in at least one of them, one "
            "batch size, and (n, 2) points; got shapes "
            f"{tuple(images.shape)}, {tuple(src.shape)}, {tuple(dst.shape)}"
        )
    (b,) = sizes
    shared = images.ndim == 3
    src, dst = _broadcast_batch(src, b), _broadcast_batch(dst, b)
    _checks.image_shape(images.shape[-3:], "images" if shared else "images[0]")
    height, width = images.shape[-3:-1]
    _checks.check_finite(src, "src_points")
    _checks.check_finite(dst, "dst_points")
    if _checks.is_concrete(dst) and anchors is not None:
        _checks.distinct(np.asarray(anchors), "anchors")
    if _checks.is_concrete(dst):
        d = np.asarray(dst, np.float64)
        d2 = np.where(np.eye(d.shape[1], dtype=bool), np.inf, ((d[:, :, None] - d[:, None, :]) ** 2).sum(-1))
        close = np.argwhere(d2 <= (1e-6 * max(1.0, float(np.abs(d).max()))) ** 2)
        if close.size:
            _checks.distinct(d[int(close[0, 0])], f"dst_points[{int(close[0, 0])}]")
    kernel = _checks.choice(kernel, "kernel", KERNELS)
    dtype = jnp.result_type(src.dtype, dst.dtype)
    if anchors is not None:
        anchors = _checks.cast(_checks.points(anchors, "anchors"), dtype)
    stride = _resolve_grid(grid, height, width)
    focus = np.asarray(dst).reshape(-1, 2) if _checks.is_concrete(dst) else None
    auto = isinstance(patch, str) and patch == "auto"
    patch = _resolve_patch(patch, height, width, stride, focus, anchors)
    if auto and patch is not None and focus is not None and b > 1:
        # one patch size for the whole batch: large enough for every member's bounding box
        extents = np.ptp(np.asarray(dst), axis=1).max(axis=0)
        size = auto_patch(height, width, stride, np.array([[0.0, 0.0], extents]))
        patch = Patch(*size, patch.anchors)
    src, dst = _checks.cast(src, dtype), _checks.cast(dst, dtype)
    coords = _sampling_map(src, dst, anchors, (height, width), kernel, stride, None, patch, batch=True)
    return (_sample_shared_jit if shared else _sample_batch_jit)(images, _checks.cast(coords, images.dtype))


def _broadcast_batch(points, b: int):
    """(n, 2) points shared by a batch as (b, n, 2); on the host when concrete (a view, no
    device dispatch)."""
    if points.ndim != 2:
        return points
    if _checks.is_concrete(points):
        return np.broadcast_to(np.asarray(points), (b, *points.shape))
    return jnp.broadcast_to(points, (b, *points.shape))


def border_anchors(height: int, width: int, *, per_side: int = 5, inset: float = 0.0) -> jax.Array:
    """Fixed anchor points evenly spaced along the image border (corners included).

    **Arguments:**

    - `height`, `width`: image size in pixels.
    - `per_side`: points on each side, corners included (≥ 2).
    - `inset`: distance of the anchors from the border, in pixels.

    **Returns:** (4·per_side − 4, 2) float32 (x, y) points.
    """
    if per_side < 2:
        raise ValueError(f"per_side: expected at least 2, got {per_side}")
    x0, y0, x1, y1 = inset, inset, width - 1 - inset, height - 1 - inset
    t = np.linspace(0.0, 1.0, per_side)
    top = np.stack([x0 + t * (x1 - x0), np.full_like(t, y0)], 1)
    bottom = np.stack([x0 + t * (x1 - x0), np.full_like(t, y1)], 1)
    left = np.stack([np.full_like(t, x0), y0 + t * (y1 - y0)], 1)[1:-1]
    right = np.stack([np.full_like(t, x1), y0 + t * (y1 - y0)], 1)[1:-1]
    return jnp.asarray(np.concatenate([top, bottom, left, right]), dtype=jnp.float32)
