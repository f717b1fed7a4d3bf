"""The compiled programs that make backward maps, and why a map is two of them.

A map is made in two stages: `field_parts` (the solve, the field at the coarse-grid nodes and the
exact kernels inside the region: small arrays) and `compose_field` (the full-resolution field from
them), and the sampling of the image at the map comes after. Each stage is its own XLA program
(here, and in `jaxtalk.morph` and `jaxtalk.render`, which call the same two functions inside their
own programs): XLA's CPU backend fuses whatever it can into the consumers of a value, so in one
program it evaluates the region's kernel sums at every pixel of the image rather than of the
region, and the streamed node sums at every pixel rather than at the nodes (in the measured cases
1.5× and up to 8× slower). Likewise the map and its sampling: fused, the map is recomputed inside
each of the four gathers of bilinear sampling. Check the compiled HLO
(``jax.jit(f).lower(...).compile().as_text()``) before merging two of these programs.
"""

from __future__ import annotations

import functools

import jax

from jaxtalk.warp._grid import pixel_coords
from jaxtalk.warp._options import WarpOptions
from jaxtalk.warp._rbf import warp_rbf
from jaxtalk.warp._region import FieldParts, compose_field, field_parts
from jaxtalk.warp._sample import coords_for, sample_bilinear


def _fields(src, dst, anchors, radii, shape: tuple[int, int], options: WarpOptions) -> FieldParts:
    rbf = warp_rbf(src, dst, anchors=anchors, kernel=options.kernel, radii=radii)
    return field_parts(rbf, shape, options.stride, region=options.region, focus=dst)


def _maps(parts: FieldParts, shape: tuple[int, int], options: WarpOptions) -> tuple[jax.Array, ...]:
    disp = compose_field(parts, shape, options.stride, region=options.region)
    height, width = shape
    coords = pixel_coords(height, width, disp.dtype)
    if disp.shape[-1] == 2:
        return (coords + disp,)
    both = coords[..., None, :] + disp.reshape(height, width, -1, 2)
    return tuple(both[..., j, :] for j in range(both.shape[2]))


@functools.partial(jax.jit, static_argnames=("shape", "options", "batch"))
def map_fields(src, dst, anchors, radii, *, shape: tuple[int, int], options: WarpOptions,
               batch: bool = False) -> FieldParts:  # fmt: skip
    """First program of a map: the solve of the warp from `dst` (+ `anchors`) to `src` and its
    `FieldParts`.

    **Arguments:**

    - `src`: (n, 2m) m source point sets side by side (m warps onto one `dst`, one solve).
    - `dst`: (n, 2) destination points; `anchors`: (a, 2) fixed points or None.
    - `radii`: (n + a,) radii or None (paper eq. 3).
    - `shape`, `options`: the image (rows, cols) and the `WarpOptions`, both static.
    - `batch`: `src` and `dst` carry a leading batch axis (anchors and radii shared).

    Unchecked: `warp_image`, `warp_batch` and `jaxtalk.morph` check their arguments first.
    """
    fn = functools.partial(_fields, shape=shape, options=options)
    return (jax.vmap(fn, in_axes=(0, 0, None, None)) if batch else fn)(src, dst, anchors, radii)


@functools.partial(jax.jit, static_argnames=("shape", "options", "batch"))
def maps_from_fields(parts: FieldParts, *, shape: tuple[int, int], options: WarpOptions,
                     batch: bool = False) -> tuple[jax.Array, ...]:  # fmt: skip
    """Second program of a map: the m backward maps (H, W, 2) of `map_fields`' parts."""
    fn = functools.partial(_maps, shape=shape, options=options)
    return (jax.vmap(fn) if batch else fn)(parts)


def _sample(image, coords):
    return sample_bilinear(image, coords_for(image, coords))


_sample_one = jax.jit(_sample)
_sample_batch = jax.jit(jax.vmap(_sample))
# one image warped many ways: sampled where it is, not copied B times first
_sample_shared = jax.jit(jax.vmap(_sample, in_axes=(None, 0)))


def sample(image: jax.Array, coords: jax.Array, *, batch: bool = False, shared: bool = False) -> jax.Array:
    """The sampling program: `image` (H, W, C) at `coords` (H', W', 2), or with `batch` images
    (B, H, W, C) at maps (B, H', W', 2), or with `shared` one image at B maps."""
    if shared:
        return _sample_shared(image, coords)
    return (_sample_batch if batch else _sample_one)(image, coords)
