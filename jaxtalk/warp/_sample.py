"""Bilinear sampling of an image at a backward map."""

from __future__ import annotations

import jax
import jax.numpy as jnp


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


#: The Keys cubic convolution's parameter (Keys, IEEE Trans. ASSP 1981): −½ is the choice that
#: reproduces quadratics, the usual "bicubic".
KEYS_A = -0.5


def _keys(t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The four weights of the Keys kernel for taps at −1, 0, 1, 2 around a fraction t ∈ [0, 1)."""
    a = KEYS_A

    def near(d):  # |d| ≤ 1
        return ((a + 2) * d - (a + 3)) * d * d + 1

    def far(d):  # 1 < |d| < 2
        return ((a * d - 5 * a) * d + 8 * a) * d - 4 * a

    return far(1 + t), near(t), near(1 - t), far(2 - t)


def sample_bicubic(image: jax.Array, coords: jax.Array) -> jax.Array:
    """As `sample_bilinear`, with Keys' cubic convolution (a = −½) over the 4 × 4 nearest pixels.

    Bilinear interpolation at a half-pixel offset averages two pixels and so halves the finest
    detail; the cubic kernel keeps most of it (on a face, the variance of the Laplacian after a
    half-pixel shift: 0.57 of the original bilinear, about 0.8 cubic) for four times the reads.
    The result can overshoot the input's range near edges by a few per cent; the renderer clips
    when it rounds to uint8.
    """
    height, width = image.shape[:2]
    x = jnp.clip(coords[..., 0], 0.0, width - 1)
    y = jnp.clip(coords[..., 1], 0.0, height - 1)
    x0, y0 = jnp.floor(x), jnp.floor(y)
    dtype = image.dtype if jnp.issubdtype(image.dtype, jnp.floating) else coords.dtype
    wx = [w[..., None].astype(dtype) for w in _keys(x - x0)]
    wy = [w[..., None].astype(dtype) for w in _keys(y - y0)]
    cols = [jnp.clip(x0 + k, 0, width - 1).astype(jnp.int32) for k in (-1, 0, 1, 2)]
    rows = [jnp.clip(y0 + k, 0, height - 1).astype(jnp.int32) * width for k in (-1, 0, 1, 2)]
    flat = image.reshape(height * width, image.shape[2])
    out = 0
    for r, w_r in zip(rows, wy, strict=True):
        line = 0
        for c, w_c in zip(cols, wx, strict=True):
            line = line + jnp.take(flat, r + c, axis=0, mode="clip").astype(dtype) * w_c
        out = out + line * w_r
    return out


def coords_for(image: jax.Array, coords: jax.Array) -> jax.Array:
    """A sampling map in a float image's dtype (kept as it is for integer images)."""
    return coords.astype(image.dtype) if jnp.issubdtype(image.dtype, jnp.floating) else coords
