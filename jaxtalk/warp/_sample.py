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


def coords_for(image: jax.Array, coords: jax.Array) -> jax.Array:
    """A sampling map in a float image's dtype (kept as it is for integer images)."""
    return coords.astype(image.dtype) if jnp.issubdtype(image.dtype, jnp.floating) else coords
