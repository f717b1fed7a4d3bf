"""Image metamorphosis between viseme images (paper §4, fig. 2) and the coarticulation warp (§6.1).

Conventions as in `jaxtalk.warp`: images are (H, W, C) floats in [0, 1]; points are (n, 2) arrays
of (x, y) pixel coordinates (x = column, y = row).

- `morph` warps both images onto the intermediate shape (1 − t)·P₀ + t·P₁ and cross-dissolves
  them (fig. 2e).
- `morph_to_shape` warps both images directly onto any target shape (e.g. a coarticulated one)
  and blends them: one resampling per image.
- `correction_warp` is the paper's further warp of §6.1: from the linear shape of a linear morph
  onto the coarticulated shape (a second resampling).
- `cross_dissolve` is the plain colour interpolation the paper compares with (fig. 2f).

The two warps of a morph are solved on the same centres (the target shape and the anchors), so
one factorisation and one kernel evaluation over the grid serve both images; the maps are made by
`jaxtalk.warp`'s two programs, and the sampling and blend are a third.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks, warp


def _maps_onto(points0, points1, target, anchors, radii, shape, options: warp.WarpOptions):
    """Backward maps (H, W, 2) of image 0 and image 1 onto `target`, from one shared solve (the
    two point sets side by side, `warp.warp_rbf`), as `warp`'s two programs."""
    both = _checks.join_columns(points0, points1)
    parts = warp.map_fields(both, target, anchors, radii, shape=shape, options=options)
    return warp.maps_from_fields(parts, shape=shape, options=options)


def blend_warped(
    image0: jax.Array, image1: jax.Array, map0: jax.Array, map1: jax.Array, weight1: jax.Array | float
) -> jax.Array:
    """Both images sampled at their maps and blended, `weight1` being image 1's share."""
    a = warp.sample_bilinear(image0, warp.coords_for(image0, map0))
    b = warp.sample_bilinear(image1, warp.coords_for(image1, map1))
    return (1 - weight1) * a + weight1 * b


_blend_warped_jit = jax.jit(blend_warped)


@dataclasses.dataclass(frozen=True)
class _Pair:
    """A morph's arguments, checked: both images, their points (and the target) in one dtype."""

    image0: jax.Array
    image1: jax.Array
    points0: jax.Array
    points1: jax.Array
    kernel: str
    anchors: jax.Array | None
    radii: jax.Array | None
    target: jax.Array | None


def _pair_args(
    image0, image1, points0, points1, kernel, grid, anchors, radii, target=None, options=None
) -> _Pair:
    image0 = _checks.image(image0, "image0")
    image1 = _checks.image(image1, "image1")
    if image0.shape != image1.shape:
        raise ValueError(
            f"image1: expected the shape of image0 {tuple(image0.shape)}, got {tuple(image1.shape)}"
        )
    p0 = _checks.points(points0, "points0")
    p1 = _checks.points(points1, "points1", n=p0.shape[0])
    kernel = _checks.choice(kernel, "kernel", warp.KERNELS)
    if options is not None:
        kernel = options.kernel if isinstance(options, warp.WarpOptions) else kernel
    dtype = np.result_type(p0.dtype, p1.dtype)
    if target is not None:
        target = _checks.points(target, "target_points", n=p0.shape[0])
        dtype = np.result_type(dtype, target.dtype)
        target = _checks.cast(target, dtype)
    if anchors is not None:
        anchors = _checks.points(anchors, "anchors")
        dtype = np.result_type(dtype, anchors.dtype)
        anchors = _checks.cast(anchors, dtype)
    if radii is not None:
        radii = _checks.cast(_checks.float_array(radii, "radii"), dtype)
        if kernel != "tps":
            _checks.positive(radii, "radii")
    p0, p1 = _checks.cast(p0, dtype), _checks.cast(p1, dtype)
    return _Pair(image0, image1, p0, p1, kernel, anchors, radii, target)


def _layout(target, pair: _Pair, kernel, grid, patch, options) -> tuple[warp.WarpOptions, jax.Array | None]:
    """The options (given, or resolved from the keywords `kernel`, `grid` and `patch`) and the radii
    of a morph onto `target`."""
    shape = pair.image0.shape
    opts = warp.options_for(options, shape[:2], kernel=kernel, grid=grid, patch=patch, focus=target,
                            anchors=pair.anchors)  # fmt: skip
    centres = _checks.join(target, pair.anchors)
    if centres.shape[0] < (3 if opts.kernel == "tps" else 2):
        raise ValueError(f"points0: too few control points ({centres.shape[0]}) for kernel {opts.kernel!r}")
    _checks.distinct(centres, "target shape" if pair.anchors is None else "target shape + anchors")
    radii = pair.radii
    if radii is not None:
        radii = jnp.broadcast_to(radii, centres.shape[:1])
    return opts, radii


def morph_to_shape(
    image0: jax.Array,
    image1: jax.Array,
    points0: jax.Array,
    points1: jax.Array,
    target_points: jax.Array,
    weight: jax.Array | float,
    *,
    kernel: warp.Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
    options: warp.WarpOptions | None = None,
) -> jax.Array:
    """Warp both images onto `target_points` and blend them, `weight` being image 1's share.

    **Arguments:**

    - `image0`, `image1`: (H, W, C) images of the same shape.
    - `points0`, `points1`: (n, 2) feature points of each image.
    - `target_points`: (n, 2) shape to warp both onto.
    - `weight`: scalar in [0, 1], the colour weight of image 1.
    - `kernel`, `grid`, `anchors`, `radii`, `patch`, `options`: as in `jaxtalk.warp.warp_image`.

    **Returns:** the (H, W, C) blended image.
    """
    pair = _pair_args(image0, image1, points0, points1, kernel, grid, anchors, radii, target_points, options)
    weight = _checks.unit_interval(weight, "weight")
    opts, radii = _layout(pair.target, pair, kernel, grid, patch, options)
    shape = tuple(pair.image0.shape[:2])
    map0, map1 = _maps_onto(pair.points0, pair.points1, pair.target, pair.anchors, radii, shape, opts)
    return _blend_warped_jit(pair.image0, pair.image1, map0, map1, _checks.cast(weight, pair.image0.dtype))


def morph(
    image0: jax.Array,
    image1: jax.Array,
    points0: jax.Array,
    points1: jax.Array,
    t: jax.Array | float,
    *,
    kernel: warp.Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
    options: warp.WarpOptions | None = None,
) -> jax.Array:
    """Morph from `image0` (t = 0) to `image1` (t = 1) (paper §4, fig. 2e).

    Both images are warped onto the intermediate shape Pₜ = (1 − t)·P₀ + t·P₁ and cross-dissolved
    with weights (1 − t, t).

    **Arguments:**

    - `image0`, `image1`: (H, W, C) images of the same shape.
    - `points0`, `points1`: (n, 2) matching feature points.
    - `t`: scalar in [0, 1].
    - `kernel`, `grid`, `anchors`, `radii`, `patch`, `options`: as in `jaxtalk.warp.warp_image`.

    **Returns:** the (H, W, C) in-between image.
    """
    pair = _pair_args(image0, image1, points0, points1, kernel, grid, anchors, radii, options=options)
    p0, p1 = pair.points0, pair.points1
    t = _checks.cast(_checks.unit_interval(t, "t"), p0.dtype)
    target = (1 - t) * p0 + t * p1
    opts, radii = _layout(target, pair, kernel, grid, patch, options)
    map0, map1 = _maps_onto(p0, p1, target, pair.anchors, radii, tuple(pair.image0.shape[:2]), opts)
    return _blend_warped_jit(pair.image0, pair.image1, map0, map1, _checks.cast(t, pair.image0.dtype))


@jax.jit
def _dissolve_jit(image0, image1, t):
    return (1 - t) * image0 + t * image1


def cross_dissolve(image0: jax.Array, image1: jax.Array, t: jax.Array | float) -> jax.Array:
    """Linear colour interpolation (1 − t)·I₀ + t·I₁, the double-exposure baseline (fig. 2f)."""
    image0 = _checks.image(image0, "image0")
    image1 = _checks.image(image1, "image1")
    if image0.shape != image1.shape:
        raise ValueError(
            f"image1: expected the shape of image0 {tuple(image0.shape)}, got {tuple(image1.shape)}"
        )
    t = _checks.cast(_checks.unit_interval(t, "t"), image0.dtype)
    return _dissolve_jit(image0, image1, t)


def correction_warp(
    image: jax.Array,
    linear_points: jax.Array,
    target_points: jax.Array,
    *,
    kernel: warp.Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: tuple[int, int] | Literal["auto"] | None = "auto",
    options: warp.WarpOptions | None = None,
) -> jax.Array:
    """The paper's §6.1 further warp: move a linear morph from its linear shape onto a target.

    **Arguments:**

    - `image`: (H, W, C) result of `morph` at some t.
    - `linear_points`: (n, 2) its shape, (1 − t)·P₀ + t·P₁.
    - `target_points`: (n, 2) the coarticulated shape (from the dominance blend of the PCs).

    **Returns:** the (H, W, C) corrected image.
    """
    return warp.warp_image(
        image,
        linear_points,
        target_points,
        kernel=kernel,
        grid=grid,
        anchors=anchors,
        radii=radii,
        patch=patch,
        options=options,
    )
