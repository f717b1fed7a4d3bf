"""RBF scattered-data interpolation: the paper's eqs. 1–3.

An interpolant (paper eq. 1) is

    f(x) = p(x) + Σᵢ wᵢ φ(‖x − cᵢ‖; rᵢ)

with kernels

- ``"imq"`` — inverse multiquadric φ(d) = 1/√(d² + r²) (paper eq. 2, the default),
- ``"gaussian"`` — φ(d) = exp(−(d/r)²),
- ``"tps"`` — thin-plate spline φ(d) = d² log d (no radius), always with its affine term,

per-centre radii rᵢ = minⱼ≠ᵢ ‖cᵢ − cⱼ‖ (paper eq. 3) unless given, and a polynomial term p that is
the identity p(x) = x for warps (as in the paper), a full affine map (TPS), or absent.

A warp is the interpolant from the destination points to the source points (backward mapping,
`warp_rbf`): evaluated at an output pixel it says where to read the source image.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks
from jaxtalk.warp._linsolve import linear_solve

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


# ------------------------------------------------------------------------------ kernels, radii


def sqdist(x: jax.Array, c: jax.Array) -> jax.Array:
    """Squared distances (m, n) between points x (m, d) and centres c (n, d)."""
    # One coordinate at a time: an (m, n, d) broadcast reduced over its short last axis is ~4×
    # slower on XLA's CPU backend.
    return sum((x[:, k, None] - c[None, :, k]) ** 2 for k in range(x.shape[1]))


def phi(d2: jax.Array, radii: jax.Array | None, kernel: str) -> jax.Array:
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
    d2 = sqdist(centres, centres)
    n = centres.shape[0]
    d2 = jnp.where(jnp.eye(n, dtype=bool), jnp.inf, d2)
    return jnp.sqrt(jnp.min(d2, axis=1))


# ------------------------------------------------------------------------------ the fit


def _solve(centres: jax.Array, values: jax.Array, radii: jax.Array, kernel: str, affine: bool):
    """Weights (and affine coefficients) of the interpolant of `values` at `centres`."""
    n, d = centres.shape
    a = phi(sqdist(centres, centres), radii[None, :], kernel)
    if not affine:
        return linear_solve(a, values), jnp.zeros((d + 1, values.shape[1]), values.dtype)
    p = jnp.concatenate([jnp.ones((n, 1), centres.dtype), centres], axis=1)
    top = jnp.concatenate([a, p], axis=1)
    bottom = jnp.concatenate([p.T, jnp.zeros((d + 1, d + 1), centres.dtype)], axis=1)
    rhs = jnp.concatenate([values, jnp.zeros((d + 1, values.shape[1]), values.dtype)], axis=0)
    sol = linear_solve(jnp.concatenate([top, bottom], axis=0), rhs)
    return sol[:n], sol[n:]


def tile(x: jax.Array, k: int) -> jax.Array:
    """x (m, d) repeated side by side to k columns: the identity term of k/d stacked warps."""
    return jnp.tile(x, (1, k // x.shape[1]))


def works_on_offsets(polynomial: str, values: jax.Array, centres: jax.Array) -> bool:
    """Whether the fit works on values − x (the identity term) rather than on the values.

    Always for "identity"; also for "affine" when the values are points (or stacked points):
    the affine term absorbs the identity, so the interpolant is unchanged, but small
    displacements keep float32 from losing digits to the size of pixel coordinates.
    """
    k, d = values.shape[1], centres.shape[1]
    return polynomial == "identity" or (polynomial == "affine" and k % d == 0)


def default_polynomial(kernel: str) -> str:
    return "affine" if kernel == "tps" else "identity"


def fit(centres, values, radii, kernel: str, polynomial: str) -> RBF:
    """`fit_rbf` without its checks, for use inside a trace."""
    if radii is None:
        radii = nearest_radii(centres)
    shift = jnp.mean(centres, axis=0)
    scale = jnp.maximum(jnp.max(jnp.abs(centres - shift)), 1e-12)
    offsets = works_on_offsets(polynomial, values, centres)
    rhs = values - tile(centres, values.shape[1]) if offsets else values
    weights, affine = _solve((centres - shift) / scale, rhs, radii / scale, kernel, polynomial == "affine")
    return RBF(centres, weights, radii, affine, shift, scale, kernel, polynomial)


_fit_jit = jax.jit(fit, static_argnums=(3, 4))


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
        polynomial = default_polynomial(kernel)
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


def warp_rbf(src, dst, *, anchors=None, kernel: str = "imq", radii=None) -> RBF:
    """The backward warp's interpolant: from `dst` (+ fixed `anchors`) to `src` (+ the same).

    `src` may hold m point sets side by side, (n, 2m): one solve then serves m warps onto the same
    `dst` (a morph's two images). Traceable and unchecked: `warp_image` and `jaxtalk.morph` check
    their arguments before they build one.
    """
    centres, values = dst, src
    if anchors is not None:
        centres = jnp.concatenate([dst, anchors], axis=0)
        values = jnp.concatenate([src, tile(anchors, src.shape[1])], axis=0)
    return fit(centres, values, radii, kernel, default_polynomial(kernel))


# ------------------------------------------------------------------------------ evaluation


def kernel_sum(rbf: RBF, x: jax.Array) -> jax.Array:
    """Σᵢ wᵢ φᵢ(x) at the points x (m, d), without the polynomial term, through the (m, n) kernel
    matrix."""
    xn = (x - rbf.shift) / rbf.scale
    cn = (rbf.centres - rbf.shift) / rbf.scale
    k_matrix = phi(sqdist(xn, cn), (rbf.radii / rbf.scale)[None, :], rbf.kernel)
    # k is 2 or 4: one multiply-add per column beats a skinny matmul on XLA CPU, batched or not
    return jnp.stack([k_matrix @ rbf.weights[:, j] for j in range(rbf.weights.shape[1])], axis=1)


def kernel_sum_streamed(rbf: RBF, x: jax.Array) -> jax.Array:
    """As `kernel_sum`, one centre at a time, so that XLA fuses the whole sum into one pass over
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
        out = out + phi(d2, None if radii is None else radii[i], rbf.kernel) * weights[i]
    return out


def with_polynomial(rbf: RBF, out: jax.Array, x: jax.Array, *, minus_x: bool = False) -> jax.Array:
    """A kernel sum `out` at the points `x` completed to f(x), or with `minus_x` to f(x) − x.

    Where the fit works on values − x (`works_on_offsets`) the kernel sum already is f(x) − x, so
    the identity is added for f(x) and never added and subtracted again for f(x) − x, which in
    float32 would lose the small displacement's digits to the size of pixel coordinates.
    """
    if rbf.polynomial == "affine":
        out = out + rbf.affine[0] + ((x - rbf.shift) / rbf.scale) @ rbf.affine[1:]
    offset = works_on_offsets(rbf.polynomial, out, x)
    if offset and not minus_x:
        out = out + tile(x, out.shape[1])
    elif minus_x and not offset:
        out = out - tile(x, out.shape[1])
    return out


def displacement(rbf: RBF, x: jax.Array, *, streamed: bool = True) -> jax.Array:
    """f(x) − x at the points `x`, (m, k).

    `streamed` (`kernel_sum_streamed`) where nothing after it in the program could absorb the sum
    (XLA would fuse a streamed sum into a following upsampling and evaluate it at every pixel);
    otherwise through the kernel matrix.
    """
    if streamed:
        return with_polynomial(rbf, kernel_sum_streamed(rbf, x), x, minus_x=True)
    return with_polynomial(rbf, kernel_sum(rbf, x), x) - tile(x, rbf.weights.shape[1])


def subset(rbf: RBF, index) -> RBF:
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


def _evaluate(rbf: RBF, x: jax.Array) -> jax.Array:
    return with_polynomial(rbf, kernel_sum(rbf, x), x)


_evaluate_jit = jax.jit(_evaluate)


def evaluate(rbf: RBF, query_points: jax.Array) -> jax.Array:
    """Evaluate a fitted interpolant.

    **Arguments:**

    - `rbf`: from `fit_rbf`.
    - `query_points`: (m, d) points.

    **Returns:** (m, k) values.
    """
    x = _checks.points(query_points, "query_points", dim=rbf.centres.shape[1])
    return _evaluate_jit(rbf, x.astype(rbf.weights.dtype))
