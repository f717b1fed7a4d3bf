"""The head-motion model's own arithmetic, shared by the file's checks, the fit and the animation:
a new path from it, and the similarity of a pose (its stationarity is the file's check, `_file`)."""

from __future__ import annotations

import numpy as np

from jaxtalk.living._file import Motion


def similarity_matrix(params: np.ndarray) -> np.ndarray:
    """(…, 3, 3) similarity matrices from (…, 4) = (a, b, tx, ty)."""
    p = np.asarray(params, np.float64)
    out = np.zeros((*p.shape[:-1], 3, 3))
    a, b, tx, ty = np.moveaxis(p, -1, 0)
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = a, -b, tx
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = b, a, ty
    out[..., 2, 2] = 1.0
    return out


def pose_matrix(params: np.ndarray, pivot) -> np.ndarray:
    """(…, 3, 3) the similarity of (…, 4) = (dx, dy, θ, log scale) about `pivot`: the inverse of
    `motion_params`."""
    p = np.asarray(params, np.float64)
    c = np.asarray(pivot, np.float64)
    s = np.exp(p[..., 3])
    a, b = s * np.cos(p[..., 2]), s * np.sin(p[..., 2])
    tx = c[0] + p[..., 0] - (a * c[0] - b * c[1])
    ty = c[1] + p[..., 1] - (b * c[0] + a * c[1])
    return similarity_matrix(np.stack([a, b, tx, ty], axis=-1))


def motion_path(motion: Motion, speech: np.ndarray, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(T, 4) a new pose path for frames at `fps` whose states are `speech` (T,) bools: the model
    run at its own rate (from rest, after a warm-up), then sampled at the frames' times."""
    speech = np.asarray(speech, bool)
    n = len(speech)
    duration = n / fps
    steps = int(np.ceil(duration * motion.fps)) + 2
    warm = 4 * int(motion.fps)
    p = motion.order
    x = np.zeros((warm + steps + p, 4))
    own_times = np.arange(steps) / motion.fps
    state = np.concatenate(
        [np.zeros(warm, int), speech[np.minimum((own_times * fps).astype(int), n - 1)].astype(int)]
    )
    noise = rng.standard_normal((len(state), 4))
    for k, s in enumerate(state):
        t = k + p
        lags = x[t - p : t][::-1]  # x_{t−1} … x_{t−p}
        x[t] = np.einsum("ji,ij->j", motion.coef[s], lags) + motion.sigma[s] * noise[k]
    path = x[p + warm :]
    times = np.arange(n) / fps
    return np.stack([np.interp(times, own_times, path[:, j]) for j in range(4)], axis=-1)
