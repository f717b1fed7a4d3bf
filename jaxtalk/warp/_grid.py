"""The coarse grid (paper §4.1, last paragraph): a map evaluated at every `stride`-th pixel and
bilinearly upsampled, and the full-resolution pixel grid."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk.warp._rbf import RBF, displacement


def grid_shape(height: int, width: int, grid: int) -> tuple[int, int]:
    """Number of coarse-grid nodes (rows, cols) at stride `grid` covering an H×W image."""
    return (math.ceil((height - 1) / grid) + 1, math.ceil((width - 1) / grid) + 1)


def auto_grid(height: int, width: int) -> int:
    """The coarse-grid stride that ``grid="auto"`` picks for an H×W image: 8, or less below 128².

    Stride 8 with the exact region of `auto_patch` keeps the map within 0.35 px of the dense map on
    face-like configurations (22 lip and chin points plus anchors, closed ↔ open mouths) from 128²
    to 1024²; `tests/test_warp.py` checks the bound and `benchmarks/warp.py` prints the figures.
    """
    return max(1, min(8, min(height, width) // 16))


def resolve_grid(grid, height: int, width: int) -> int:
    """The stride that `grid` (a positive integer or ``"auto"``) means for an H×W image; a
    `ValueError` names the argument otherwise."""
    if isinstance(grid, str) and grid == "auto":
        return auto_grid(height, width)
    if isinstance(grid, bool) or not isinstance(grid, int | np.integer) or grid < 1:
        raise ValueError(f"grid: expected a positive integer stride or 'auto', got {grid!r}")
    return int(grid)


def grid_nodes(height: int, width: int, stride: int, dtype) -> jax.Array:
    """(gh·gw, 2) (x, y) of the coarse-grid nodes, row by row (stride 1: every pixel)."""
    gh, gw = grid_shape(height, width, stride)
    ys, xs = np.meshgrid(np.arange(gh) * stride, np.arange(gw) * stride, indexing="ij")
    return jnp.asarray(np.stack([xs.ravel(), ys.ravel()], axis=1), dtype=dtype)


def pixel_coords(height: int, width: int, dtype) -> jax.Array:
    """(H, W, 2) (x, y) of every pixel, from iotas: XLA computes them where they are used, where
    a constant array would be read from memory (0.3 ms of a 0.7 ms upsampled map at 512²)."""
    ys = jax.lax.broadcasted_iota(dtype, (height, width), 0)
    xs = jax.lax.broadcasted_iota(dtype, (height, width), 1)
    return jnp.stack([xs, ys], axis=-1)


def node_displacements(rbf: RBF, height: int, width: int, stride: int, *, streamed: bool = True):
    """f(x) − x at the coarse-grid nodes, (gh, gw, k) (`displacement` says when to stream)."""
    nodes = grid_nodes(height, width, stride, rbf.weights.dtype)
    disp = displacement(rbf, nodes, streamed=streamed)
    return disp.reshape(*grid_shape(height, width, stride), rbf.weights.shape[1])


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


def upsample(field: jax.Array, height: int, width: int, stride: int) -> jax.Array:
    """Bilinearly upsample a (gh, gw, k) node field to (H, W, k); separable, one axis at a time."""
    if stride == 1:
        return field
    return _upsample_cols(_upsample_rows(field, height, stride), width, stride)
