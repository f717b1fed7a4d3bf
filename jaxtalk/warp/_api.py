"""The public warps: checked arguments in, warped images or maps out."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks
from jaxtalk.warp._options import WarpOptions, options_for
from jaxtalk.warp._programs import map_fields, maps_from_fields, sample
from jaxtalk.warp._rbf import KERNELS, Kernel

Patch = tuple[int, int] | Literal["auto"] | None


@dataclasses.dataclass(frozen=True)
class _Checked:
    """A public warp's arguments, checked: the image, the points in one dtype, and the options."""

    image: jax.Array
    src: jax.Array
    dst: jax.Array
    anchors: jax.Array | None
    radii: jax.Array | None
    options: WarpOptions


def _warp_args(image, src_points, dst_points, kernel, grid, anchors, radii, patch, options) -> _Checked:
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
    options = options_for(
        options, image.shape[:2], kernel=kernel, grid=grid, patch=patch, focus=dst, anchors=anchors
    )
    centres = _checks.join(dst, anchors)
    if centres.shape[0] < (3 if options.kernel == "tps" else 2):
        raise ValueError(
            f"dst_points: too few control points ({centres.shape[0]}) for kernel {options.kernel!r}"
        )
    _checks.distinct(centres, "dst_points" if anchors is None else "dst_points + anchors")
    if radii is not None:
        radii = _checks.per_point(radii, "radii", centres.shape[0], dtype)
        if options.kernel != "tps":
            _checks.positive(radii, "radii")
    return _Checked(image, src, dst, anchors, radii, options)


def sampling_map(
    shape: tuple[int, int],
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: Patch = "auto",
    options: WarpOptions | None = None,
) -> jax.Array:
    """The backward map of a warp: for each output pixel, the (x, y) source position to sample.

    The RBF is solved from `dst_points` to `src_points` (plus fixed `anchors`) and evaluated on a
    coarse grid of stride `grid`, then bilinearly upsampled; inside `patch` its sharp kernels are
    evaluated exactly. Arguments as in `warp_image`.

    **Returns:** (H, W, 2) array of (x, y) source coordinates.
    """
    height, width = (int(s) for s in shape)
    dummy = np.zeros((max(height, 2), max(width, 2), 1), np.float32)
    c = _warp_args(dummy, src_points, dst_points, kernel, grid, anchors, radii, patch, options)
    shape = (height, width)
    parts = map_fields(c.src, c.dst, c.anchors, c.radii, shape=shape, options=c.options)
    return maps_from_fields(parts, shape=shape, options=c.options)[0]


def warp_image(
    image: jax.Array,
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    radii: jax.Array | None = None,
    patch: Patch = "auto",
    options: WarpOptions | None = None,
) -> jax.Array:
    """Warp `image` so that what sat at `src_points` now sits at `dst_points` (paper §4.1).

    **Arguments:**

    - `image`: (H, W, C) float image in [0, 1].
    - `src_points`, `dst_points`: (n, 2) matching (x, y) control points.
    - `kernel`: ``"imq"`` (default), ``"gaussian"`` or ``"tps"``.
    - `grid`: stride of the coarse grid on which the map is evaluated and then bilinearly
      upsampled (paper §4.1); ``1`` is dense; ``"auto"`` (default) is 8, less for small images
      (`auto_grid`).
    - `patch`: size (rows, cols) of a region around `dst_points` where the kernels of the moving
      points, and of anchors within three grid cells of another anchor, are evaluated exactly at
      every pixel (the rest of the map, smooth there, still comes from the grid); ``"auto"``
      (default) sizes it from their bounding box (`auto_patch`), which keeps the map within 0.5 px
      of the dense one; ``None`` is the paper's plain coarse grid, faster but off by pixels between
      nearby moving points such as the lips.
    - `anchors`: optional (m, 2) points that stay fixed (image border, upper face), so the rest
      of the head does not drift.
    - `radii`: optional per-centre radii (paper eq. 3 by default).
    - `options`: a `WarpOptions` (kernel, stride, region) in place of `kernel`, `grid` and
      `patch`, for a caller that fixes them once.

    **Returns:** the warped (H, W, C) image. Backward mapping with bilinear sampling clamped at
    the border: no holes. Differentiable in the image and in the points.
    """
    c = _warp_args(image, src_points, dst_points, kernel, grid, anchors, radii, patch, options)
    shape = tuple(c.image.shape[:2])
    parts = map_fields(c.src, c.dst, c.anchors, c.radii, shape=shape, options=c.options)
    return sample(c.image, maps_from_fields(parts, shape=shape, options=c.options)[0])


def warp_batch(
    images: jax.Array,
    src_points: jax.Array,
    dst_points: jax.Array,
    *,
    kernel: Kernel = "imq",
    grid: int | Literal["auto"] = "auto",
    anchors: jax.Array | None = None,
    patch: Patch = "auto",
    options: WarpOptions | None = None,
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
    shape = tuple(images.shape[-3:-1])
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
    options = options_for(options, shape, kernel=kernel, grid=grid, patch=patch, focus=dst, anchors=anchors)
    src, dst = _checks.cast(src, dtype), _checks.cast(dst, dtype)
    parts = map_fields(src, dst, anchors, None, shape=shape, options=options, batch=True)
    coords = maps_from_fields(parts, shape=shape, options=options, batch=True)[0]
    return sample(images, coords, batch=not shared, shared=shared)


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
