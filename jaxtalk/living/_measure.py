"""Measuring blinks and head motion: the same functions measure the corpus a head is built from
(`jaxtalk.capture.living`) and the rendered videos (`benchmarks/living.py`)."""

from __future__ import annotations

import numpy as np

from jaxtalk.living._file import STATES, Motion, stationary
from jaxtalk.living._motion import motion_path, similarity_matrix


def blink_events(ear: np.ndarray, tracked: np.ndarray, fps: float = 25.0, *, closed: float = 0.75,
                 deep: float = 0.6, opened: float = 0.9, longest: float = 0.6):  # fmt: skip
    """The blinks in one clip's eye aspect ratio `ear` (T,) at `fps`: runs of frames under `closed`
    × the clip's median that reach under `deep` × it, each widened to the frames under `opened` ×
    the median around it, and lasting at most `longest` seconds (a longer dip is a lowered gaze or
    drooping lids, not a blink).

    **Returns:** ``(complete, partial)``: (onset, offset) frame pairs (inclusive) of the blinks
    seen whole, tracked throughout with an open, tracked frame before and after, and the number
    of blinks cut by the clip's ends or by lost frames (they count for the rate only).
    """
    ear = np.asarray(ear, np.float64)
    tracked = np.asarray(tracked, bool) & np.isfinite(ear)
    if tracked.sum() < 3:
        return [], 0
    median = np.median(ear[tracked])
    low = tracked & (ear < closed * median)
    dip = tracked & (ear < opened * median)
    complete, partial = [], 0
    t = 0
    n = len(ear)
    while t < n:
        if not low[t]:
            t += 1
            continue
        end = t
        while end + 1 < n and low[end + 1]:
            end += 1
        on, off = t, end
        while on > 0 and dip[on - 1]:
            on -= 1
        while off + 1 < n and dip[off + 1]:
            off += 1
        if ear[t : end + 1].min() < deep * median and (off - on + 1) / fps <= longest:
            ends = on > 0 and off + 1 < n and tracked[on - 1] and tracked[off + 1]
            if ends and tracked[on : off + 1].all():
                complete.append((on, off))
            else:
                partial += 1
        t = max(end, off) + 1
    return complete, partial


def similarity_params(matrices: np.ndarray) -> np.ndarray:
    """(…, 4) = (a, b, tx, ty) of (…, 3, 3) similarity matrices [[a, −b, tx], [b, a, ty]]."""
    m = np.asarray(matrices, np.float64)
    return np.stack([m[..., 0, 0], m[..., 1, 0], m[..., 0, 2], m[..., 1, 2]], axis=-1)


def motion_params(matrices: np.ndarray, tracked: np.ndarray, pivot) -> np.ndarray:
    """The head's pose in each frame relative to the clip's mean pose, as seen in the crop:
    (T, 4) = (dx, dy, θ, log scale) of R_t = M̄ · M_t⁻¹ about `pivot`, where M_t (T, 3, 3) are the
    stabilising transforms (frame → crop) and M̄ the mean of their parameters over the `tracked`
    frames. NaN where not tracked."""
    tracked = np.asarray(tracked, bool) & np.all(np.isfinite(matrices), axis=(-2, -1))
    out = np.full((len(matrices), 4), np.nan)
    if not tracked.any():
        return out
    mean = similarity_matrix(similarity_params(matrices[tracked]).mean(axis=0))
    c = np.asarray(pivot, np.float64)
    for t in np.flatnonzero(tracked):
        r = mean @ np.linalg.inv(matrices[t])
        a, b = r[0, 0], r[1, 0]
        moved = r[:2, :2] @ c + r[:2, 2]
        out[t] = (moved[0] - c[0], moved[1] - c[1], np.arctan2(b, a), np.log(np.hypot(a, b)))
    return out


def band_power(x: np.ndarray, fps: float, bands=((0.0, 1.0), (1.0, 4.0))) -> np.ndarray:
    """Power of the mean-removed series `x` (T,) in each frequency band [lo, hi) Hz: the sum of its
    periodogram's bins there, normalised so that all bins together give its variance."""
    x = np.asarray(x, np.float64)
    x = x - x.mean()
    n = len(x)
    spectrum = np.abs(np.fft.rfft(x)) ** 2 / n**2
    spectrum[1 : (n + 1) // 2] *= 2  # one-sided: each bin but 0 (and Nyquist) stands for two
    freqs = np.fft.rfftfreq(n, 1.0 / fps)
    return np.array([spectrum[(freqs >= lo) & (freqs < hi) & (freqs > 0)].sum() for lo, hi in bands])


def _fit_ar(series: list[np.ndarray], speech: list[np.ndarray], order: int) -> tuple[np.ndarray, np.ndarray]:
    coef = np.zeros((2, 4, order))
    sigma = np.zeros((2, 4))
    for state in range(2):
        for j in range(4):
            rows, targets = [], []
            for x, sp in zip(series, speech, strict=True):
                v = x[:, j]
                for t in range(order, len(v)):
                    window = v[t - order : t + 1]
                    if bool(sp[t]) == bool(state) and np.all(np.isfinite(window)):
                        rows.append(window[:-1][::-1])
                        targets.append(window[-1])
            if len(rows) <= 2 * order:
                raise ValueError(f"motion: too few tracked {STATES[state]} frames to fit ({len(rows)})")
            a, y = np.asarray(rows), np.asarray(targets)
            phi = np.linalg.lstsq(a, y, rcond=None)[0]
            coef[state, j] = _stable(phi)
            sigma[state, j] = np.std(y - a @ phi)
    return coef, sigma


def _stable(phi: np.ndarray) -> np.ndarray:
    while not stationary(phi):
        phi = 0.98 * phi
    return phi


def fit_motion(series: list[np.ndarray], speech: list[np.ndarray], *, order: int = 3, pivot, fps: float,
               correct_bias: bool = True) -> Motion:  # fmt: skip
    """Fit the motion model: for each of the 4 pose numbers and each state, least squares of x_t on
    x_{t−1} … x_{t−order} over every frame t of that state whose lags are tracked (the clips'
    `motion_params` in `series`, their (T,) speech masks in `speech`).

    Each clip's pose is relative to its own mean, and the clips are short (GRID's are 3 s), which
    makes a least-squares fit less persistent and less noisy than the motion (the short-sample bias
    of autoregressions): 0.75 of the real power under 1 Hz on GRID s1. With `correct_bias` the fit
    is corrected once by simulation (the bootstrap correction): the model is run on clips of the
    same lengths, states and lost frames, each clip's mean removed, fitted again, and the
    coefficients moved by the difference (2 φ − φ_sim) and the noise scaled by σ / σ_sim. The
    simulation is seeded, so the fit is deterministic. A fit that is not stationary is shrunk
    until it is.
    """
    coef, sigma = _fit_ar(series, speech, order)
    model = Motion(coef, sigma, np.asarray(pivot, np.float64), float(fps))
    if not correct_bias:
        return model
    rng = np.random.default_rng(20261216)
    simulated = []
    for x, sp in zip(series, speech, strict=True):
        ok = np.all(np.isfinite(x), axis=1)
        path = motion_path(model, np.asarray(sp, bool), fps, rng)
        y = np.full_like(path, np.nan)
        if ok.any():
            y[ok] = path[ok] - path[ok].mean(axis=0)
        simulated.append(y)
    coef_sim, sigma_sim = _fit_ar(simulated, speech, order)
    corrected = np.stack([[_stable(2 * coef[s, j] - coef_sim[s, j]) for j in range(4)] for s in range(2)])
    scale = np.divide(sigma, sigma_sim, out=np.ones_like(sigma), where=sigma_sim > 0)
    return Motion(corrected, sigma * scale, model.pivot, model.fps)
