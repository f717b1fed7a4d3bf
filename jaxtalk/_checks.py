"""Argument checks shared by the public functions.

Every public function validates its inputs *before* anything is traced, so that bad input gives a
`ValueError` naming the argument instead of a traceback from inside JAX or a NaN. Value checks
(finiteness, coincident points, ranges) run only on concrete arrays: under `jax.jit`, `vmap` or
`grad` the values are tracers and only shapes can be checked.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np


def is_concrete(*xs: Any) -> bool:
    """True when none of `xs` is a JAX tracer, i.e. their values can be inspected."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def float_array(x: Any, name: str) -> Any:
    """`x` as a floating array; integers become float32, floats keep their precision (float64
    becomes float32 when JAX's x64 mode is off, as JAX itself would, without its warning).

    Concrete input stays on the host (a NumPy array, or the JAX array it was): the jitted
    functions take either, and host checks cost no device dispatch. Tracers pass through.
    """
    if isinstance(x, jax.core.Tracer | jax.Array):
        arr = x
    else:
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name}: expected a numeric array, got {type(x).__name__}") from err
    dtype = np.dtype(arr.dtype)
    if np.issubdtype(dtype, np.floating):
        canonical = np.dtype(jax.dtypes.canonicalize_dtype(dtype))
        return arr if canonical == dtype else arr.astype(canonical)
    if np.issubdtype(dtype, np.integer) or dtype == np.bool_:
        return arr.astype(np.float32)
    raise ValueError(f"{name}: expected a real-valued array, got dtype {dtype}")


def cast(x: Any, dtype: Any) -> Any:
    """`x` in `dtype`, without a copy (or a device dispatch) when it already is."""
    return x if np.dtype(x.dtype) == np.dtype(dtype) else x.astype(dtype)


def join(*xs: Any) -> Any:
    """Concatenate point arrays along axis 0, on the host when all are concrete."""
    xs = [x for x in xs if x is not None]
    if is_concrete(*xs):
        return np.concatenate([np.asarray(x) for x in xs])
    import jax.numpy as jnp

    return jnp.concatenate(xs)


def join_columns(*xs: Any) -> Any:
    """Concatenate arrays side by side (axis 1), on the host when all are concrete."""
    if is_concrete(*xs):
        return np.concatenate([np.asarray(x) for x in xs], axis=1)
    import jax.numpy as jnp

    return jnp.concatenate(xs, axis=1)


def _index(idx: Any) -> tuple[int, ...]:
    """An index from `np.argwhere` as plain ints (so that messages read ``(3, 1)``)."""
    return tuple(int(i) for i in idx)


def check_finite(x: Any, name: str) -> None:
    if is_concrete(x):
        a = np.asarray(x)
        if not np.isfinite(a).all():
            bad = _index(np.argwhere(~np.isfinite(a))[0])
            raise ValueError(f"{name}: expected finite values, found {a[bad].item()} at index {bad}")


def points(x: Any, name: str, *, n: int | None = None, dim: int | None = 2) -> Any:
    """Validate an (n, dim) array of points and return it as a float array."""
    arr = float_array(x, name)
    if arr.ndim != 2 or (dim is not None and arr.shape[1] != dim):
        want = f"(n, {dim})" if dim is not None else "(n, d)"
        raise ValueError(f"{name}: expected an array of shape {want}, got shape {tuple(arr.shape)}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name}: expected {n} points to match the other point set, got {arr.shape[0]}")
    check_finite(arr, name)
    return arr


def distinct(x: Any, name: str) -> None:
    """Reject coincident points: they make paper eq. 3 give a zero radius and the system singular."""
    if not is_concrete(x) or x.shape[0] < 2:
        return
    p = np.asarray(x, dtype=np.float64)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    i, j = np.unravel_index(np.argmin(d2), d2.shape)
    scale = max(1.0, float(np.abs(p).max()))
    if d2[i, j] <= (1e-6 * scale) ** 2:
        raise ValueError(
            f"{name}: points {min(i, j)} and {max(i, j)} coincide at {p[i].tolist()}; "
            "control points must be distinct (paper eq. 3 would give a zero radius)"
        )


def image(x: Any, name: str) -> Any:
    """Validate an H×W×C image with H, W ≥ 2 and return it as a float array.

    Pixel values are not scanned (that would cost a pass over every frame); the shape is checked.
    """
    arr = float_array(x, name)
    image_shape(arr.shape, name)
    return arr


def image_shape(shape: tuple[int, ...], name: str) -> None:
    """The shape check of `image` alone (for a batch's images, without slicing one out)."""
    if len(shape) != 3:
        raise ValueError(f"{name}: expected an image of shape (H, W, C), got shape {tuple(shape)}")
    if shape[0] < 2 or shape[1] < 2 or shape[2] < 1:
        raise ValueError(f"{name}: expected H ≥ 2, W ≥ 2 and C ≥ 1, got shape {tuple(shape)}")


def unit_interval(t: Any, name: str) -> Any:
    arr = float_array(t, name)
    if arr.ndim != 0:
        raise ValueError(f"{name}: expected a scalar, got shape {tuple(arr.shape)}")
    if is_concrete(arr):
        v = float(arr)
        if not (0.0 <= v <= 1.0):
            raise ValueError(f"{name}: expected a value in [0, 1], got {v}")
    return arr


def positive(x: Any, name: str) -> None:
    if is_concrete(x):
        a = np.asarray(x)
        if not np.all(np.isfinite(a)) or not np.all(a > 0):
            bad = _index(np.argwhere(~(np.isfinite(a) & (a > 0)))[0])
            raise ValueError(f"{name}: expected finite values > 0, got {a[bad].item()} at index {bad}")


def per_point(x: Any, name: str, n: int, dtype: Any) -> Any:
    """A scalar or (n,) array (one value per control point) as an (n,) array of `dtype`."""
    arr = float_array(x, name)
    if arr.shape not in ((), (1,), (n,)):
        raise ValueError(f"{name}: expected a scalar or one value per control point, shape ({n},), "
                         f"got shape {tuple(arr.shape)}")  # fmt: skip
    import jax.numpy as jnp

    return jnp.broadcast_to(cast(arr, dtype), (n,))


def choice(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def whole_argument(low: int, high: int | None, expected: str):
    """An argparse ``type``: a whole number in [low, high] (no upper bound when `high` is None),
    else argparse's error "expected <expected>, got '<text>'"."""
    import argparse

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse
