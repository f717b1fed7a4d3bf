"""Where the coarse grid is not enough: a `Region` of the image in which some kernels are
evaluated exactly, at every pixel.

A kernel whose radius (paper eq. 3) is a few grid cells or less is too sharp for the coarse grid:
the grid's bilinear error on an IMQ kernel of radius r is about (stride / r)² / 8 of its peak. On
faces those are the lips' kernels (nearby points that move apart as the mouth opens) and the
anchors beside them; the plain coarse grid is off by several pixels there. Inside a region the
map is the exact sum of those kernels plus the rest of the field upsampled from the grid (smooth
there); outside it, the grid alone.

A region is static and hashable, so it can be a compile-time argument. It is either placed at
each call, centred on the bounding box of the moving points (`warp_image`'s ``patch``), or fixed
in advance for every shape a program will warp onto (`region_for`, the renderer's).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks
from jaxtalk.warp._grid import grid_nodes, node_displacements, pixel_coords, upsample
from jaxtalk.warp._rbf import RBF, kernel_sum, kernel_sum_streamed, subset

#: A kernel is sharp, and needs exact evaluation near its centre, when its radius is under this
#: many grid cells: the coarse grid's bilinear error on an IMQ kernel of radius r is about
#: (stride / r)² / 8 of its peak, under 1.4 % from three cells up.
SHARP_CELLS = 3.0


@dataclasses.dataclass(frozen=True)
class Region:
    """A block of `rows` × `cols` pixels in which the kernels of the centres `exact` are evaluated
    exactly.

    **Fields:**

    - `rows`, `cols`: its size in pixels.
    - `exact`: indices into the warp's centres (the n moving points, then the anchors) of the
      kernels evaluated exactly inside it.
    - `origin`: its top-left (row, col), a multiple of the grid stride; ``None`` to centre it on
      the bounding box of the moving points at each call.
    """

    rows: int
    cols: int
    exact: tuple[int, ...]
    origin: tuple[int, int] | None = None


class FieldParts(NamedTuple):
    """The small arrays that determine a displacement field (`field_parts`).

    - `nodes`: f(x) − x at the coarse-grid nodes, (gh, gw, k) (every pixel at stride 1).
    - `sharp`: the region's exact kernels summed at the nodes, (gh, gw, k); None without a region.
    - `exact`: those kernels' sum at every pixel of the region, (rows, cols, k); None without one.
    - `origin`: a placed region's top-left (row, col); None without one or for a fixed one.
    """

    nodes: jax.Array
    sharp: jax.Array | None = None
    exact: jax.Array | None = None
    origin: jax.Array | None = None


def _nearest_other(points: np.ndarray) -> np.ndarray:
    d2 = ((points[:, None] - points[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return np.sqrt(d2.min(axis=1))


def region_for(
    shape: tuple[int, int], stride: int, points, *, anchors=None, margin: int = 3,
    sharp: float = SHARP_CELLS,
) -> Region | None:  # fmt: skip
    """The fixed `Region` for every destination shape a program will warp onto.

    A centre's kernel needs exact evaluation where its radius (paper eq. 3) is under `sharp` grid
    cells (`SHARP_CELLS`) in any of the shapes. The region is the bounding box of those points
    plus `margin` cells; anchors within two cells of it with sharp kernels are evaluated exactly
    too.

    **Arguments:**

    - `shape`: image (rows, cols); `stride`: the coarse-grid stride.
    - `points`: (s, n, 2) destination shapes, all of them (e.g. every viseme of a head).
    - `anchors`: optional (m, 2) fixed points, the centres after the n points.

    **Returns:** the region, or None when `stride` is 1 (the map is dense anyway).
    """
    height, width = shape
    if stride == 1:
        return None
    sets = np.asarray(points, np.float64).reshape(-1, *np.shape(points)[-2:])
    n = sets.shape[1]
    fixed = np.zeros((0, 2)) if anchors is None else np.asarray(anchors, np.float64)
    radius = np.full(n + len(fixed), np.inf)
    for pts in sets:
        radius = np.minimum(radius, _nearest_other(np.concatenate([pts, fixed])))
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
    return Region(rows, cols, tuple(int(i) for i in exact), (row, col))


def auto_patch(height: int, width: int, stride: int, focus) -> tuple[int, int] | None:
    """The size (rows, cols) of the region that ``patch="auto"`` centres on the `focus` points.

    The bounding box of the moving points plus a margin of two grid cells (less one cell, at most,
    where the region is moved onto the grid), rounded up to multiples of 8 so that shapes, and so
    compilations, repeat; the whole image when the points are traced. None at stride 1.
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


def placed_region(patch, height: int, width: int, stride: int, focus, anchors=None) -> Region | None:
    """The `Region` that `warp_image`'s `patch` argument means, placed at each call.

    Its exact kernels are the n moving points' (`focus`: (n, 2), or (B, n, 2) for a batch, which
    gets one size for all its members; they are the kernels that move apart) and those of the
    anchors whose nearest other anchor is within `SHARP_CELLS` grid cells (all of them when the
    anchors are traced and cannot be inspected). None for ``patch=None`` or at stride 1; a
    `ValueError` names the argument when it is malformed.
    """
    if patch is None or stride == 1:
        if patch is not None and not (isinstance(patch, str) and patch == "auto"):
            _patch_size(patch, height, width)  # still checked
        return None
    if isinstance(patch, str) and patch == "auto":
        box = focus
        if focus is not None and _checks.is_concrete(focus) and np.ndim(focus) == 3:
            # a batch: one size, large enough for every member's bounding box
            box = np.array([[0.0, 0.0], np.ptp(np.asarray(focus, np.float64), axis=1).max(axis=0)])
        size = auto_patch(height, width, stride, box)
    else:
        size = _patch_size(patch, height, width)
    n = np.shape(focus)[-2]
    m = 0 if anchors is None else np.shape(anchors)[0]
    if anchors is None or not _checks.is_concrete(anchors):
        listed = range(m)
    elif m < 2:
        listed = ()
    else:
        close = _nearest_other(np.asarray(anchors, np.float64)) < SHARP_CELLS * stride
        listed = (int(i) for i in np.flatnonzero(close))
    return Region(size[0], size[1], (*range(n), *(n + i for i in listed)))


def _placed_origin(focus: jax.Array, height: int, width: int, size: tuple[int, int], stride: int):
    """Top-left (row, col) of a region of `size` centred on the bounding box of `focus`, moved
    down to a multiple of `stride` (so that the coarse-grid nodes that cover it are a block of the
    grid's)."""
    lo, hi = jnp.min(focus, axis=0), jnp.max(focus, axis=0)
    centre = 0.5 * (lo + hi)
    col = jnp.clip(jnp.round(centre[0] - size[1] / 2), 0, width - size[1])
    row = jnp.clip(jnp.round(centre[1] - size[0] / 2), 0, height - size[0])
    origin = jnp.stack([row, col]).astype(jnp.int32)
    return (origin // stride) * stride


def field_parts(
    rbf: RBF, shape: tuple[int, int], stride: int, *, region: Region | None = None, focus=None
) -> FieldParts:
    """The small arrays that determine the displacement field f(x) − x of every pixel: the first
    of the two programs of a map (`jaxtalk.warp` says why there are two); `compose_field` makes
    the field from them.

    **Arguments:**

    - `rbf`: the warp's interpolant (`warp_rbf`).
    - `shape`: image (rows, cols); `stride`: the coarse-grid stride (1: dense, every pixel).
    - `region`: where sharp kernels are evaluated exactly, or None for the plain coarse grid.
    - `focus`: (n, 2) the moving points, which a region without an origin is centred on.

    A fixed region's node field goes through the kernel matrix and its pixel coordinates are
    constants: that is the arithmetic the renderer's frames are pinned to
    (`tests/test_frames_pinned.py`). A placed region streams its sums (nothing after them in the
    program for XLA to fuse them into) and moves the centres by −origin rather than the pixels by
    +origin (distances do not change), so that one pixel grid serves every member of a vmapped
    batch and XLA fuses the sum into one pass over it.
    """
    height, width = shape
    dtype = rbf.weights.dtype
    if region is None or stride == 1:
        return FieldParts(node_displacements(rbf, height, width, stride))
    sub = subset(rbf, list(region.exact))
    grid = grid_nodes(height, width, stride, dtype)
    if region.origin is not None:
        row, col = region.origin
        nodes = node_displacements(rbf, height, width, stride, streamed=False)
        sharp = kernel_sum(sub, grid).reshape(nodes.shape)
        ys, xs = np.mgrid[row : row + region.rows, col : col + region.cols]
        pix = jnp.asarray(np.stack([xs.ravel(), ys.ravel()], axis=1), dtype)
        exact = kernel_sum_streamed(sub, pix).reshape(region.rows, region.cols, -1)
        return FieldParts(nodes, sharp, exact)
    nodes = node_displacements(rbf, height, width, stride)
    sharp = kernel_sum_streamed(sub, grid).reshape(nodes.shape)
    origin = _placed_origin(focus, height, width, (region.rows, region.cols), stride)
    shift = origin[::-1].astype(dtype)
    moved = dataclasses.replace(sub, centres=sub.centres - shift, shift=sub.shift - shift)
    local = pixel_coords(region.rows, region.cols, dtype).reshape(-1, 2)
    exact = kernel_sum_streamed(moved, local).reshape(region.rows, region.cols, -1)
    return FieldParts(nodes, sharp, exact, origin)


def compose_field(
    parts: FieldParts, shape: tuple[int, int], stride: int, *, region: Region | None = None
) -> jax.Array:
    """The (H, W, k) displacement field from `field_parts`: the nodes upsampled and, inside the
    region, the exact kernels' sum plus the rest of the field (nodes − sharp) upsampled from the
    block of nodes that covers it."""
    if parts.sharp is None or region is None:
        return upsample(parts.nodes, *shape, stride)
    rows, cols = region.rows, region.cols
    nr, nc = math.ceil((rows - 1) / stride) + 1, math.ceil((cols - 1) / stride) + 1
    # a fixed origin is a constant of the program (a static slice), a placed one is data
    row, col = jnp.asarray(parts.origin if region.origin is None else region.origin, jnp.int32)
    zero = jnp.int32(0)
    rest = parts.nodes - parts.sharp
    block = jax.lax.dynamic_slice(rest, (row // stride, col // stride, zero), (nr, nc, rest.shape[2]))
    inside = parts.exact + upsample(block, rows, cols, stride)
    disp = upsample(parts.nodes, *shape, stride)
    return jax.lax.dynamic_update_slice(disp, inside, (row, col, zero))
