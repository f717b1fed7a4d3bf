"""A living face: blinks and head motion, learned from the recordings a head was built from.

A head may carry ``idle.npz`` (written by ``python -m jaxtalk.capture idle`` and by ``capture
build``), with two parts, each optional:

- **Blinks**: short sequences of the eye region of the speaker's own blinks, in the head's
  stabilised crop (``blink_frames``, ``blink_lengths``: every sequence starts and ends with open
  eyes), the region's box and soft mask, and the speaker's blink statistics measured on the
  corpus: rate per minute and every blink's duration. The renderer places blinks by a renewal
  process fitted to the rate (`place_blinks`) and shows each sequence's eyes under the mask,
  brought to the rendered face's colour (`composite_blink`). The mask lies above the nose: a
  blink never touches the mouth.
- **Head motion**: the stabilising transforms of the tracks are the recorded head motion. Each
  frame's pose relative to its clip's mean is four numbers (`motion_params`): the displacement of
  a pivot (dx, dy, pixels of the crop), a rotation θ (radians) and a log scale. An autoregressive
  model of order p per number, fitted apart for rest and for speech (`fit_motion`), generates a
  new path for every utterance (`motion_path`), and each rendered frame is resampled by that
  small similarity (`move`), its border clamped to the frame's own edge (no black edges).

Conventions as in the engine: points (x, y) pixels; times in seconds; frames (H, W, 3) uint8.
Everything random takes a `numpy.random.Generator`; the renderer seeds it from its ``seed``, so the
same seed gives the same video.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk.warp import sample_bilinear

IDLE = "idle.npz"
FORMAT = 1
#: The states of the motion model: rest (silence) and speech.
STATES = ("rest", "speech")
#: The four numbers of a pose: pivot displacement (px), rotation (rad), log scale.
PARAMS = ("dx", "dy", "theta", "log_scale")
#: Gamma shape of the intervals between blinks: more regular than a Poisson process (shape 1),
#: since a blink is seldom followed at once by another.
INTERVAL_SHAPE = 2.0
#: Phones during which no blink starts or runs, by default: the lip closures that lip-readers
#: and perception experiments attend to most.
CLOSURES = ("B", "P", "M")


@dataclasses.dataclass(frozen=True)
class Blinks:
    """The blinks of a head: `sequences` (each (L, h, w, 3) uint8 of the eye region `box` = (y0,
    y1, x0, x1) of the head's images, open eyes first and last), `mask` (h, w) in [0, 1],
    `rate` (blinks per minute in the corpus), `durations` (s, every complete blink measured)
    and `fps` (of the recordings)."""

    sequences: tuple[np.ndarray, ...]
    box: tuple[int, int, int, int]
    mask: np.ndarray
    rate: float
    durations: np.ndarray
    fps: float


@dataclasses.dataclass(frozen=True)
class Motion:
    """An autoregressive model of the head's pose: `coef` (2 states, 4 params, order), `sigma`
    (2, 4) the innovations' standard deviations, `pivot` (x, y) about which it turns and scales,
    `fps` of the recordings it was fitted on."""

    coef: np.ndarray
    sigma: np.ndarray
    pivot: np.ndarray
    fps: float

    @property
    def order(self) -> int:
        return self.coef.shape[-1]


@dataclasses.dataclass(frozen=True)
class Idle:
    """What ``idle.npz`` holds: `blinks` and `motion` (either may be None), `size` (height, width)
    of the head it belongs to, and `stats`: the figures measured on the corpus (a dict)."""

    blinks: Blinks | None
    motion: Motion | None
    size: tuple[int, int]
    stats: dict = dataclasses.field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        from jaxtalk import _io

        arrays: dict = {"format": np.int64(FORMAT), "size": np.asarray(self.size, np.int64),
                        "stats": np.asarray(json.dumps(self.stats, sort_keys=True))}  # fmt: skip
        if self.blinks is not None:
            b = self.blinks
            arrays |= {
                "blink_frames": np.concatenate(b.sequences).astype(np.uint8),
                "blink_lengths": np.asarray([len(s) for s in b.sequences], np.int64),
                "blink_box": np.asarray(b.box, np.int64),
                "blink_mask": np.asarray(b.mask, np.float32),
                "blink_rate": np.float64(b.rate),
                "blink_durations": np.asarray(b.durations, np.float64),
                "blink_fps": np.float64(b.fps),
            }
        if self.motion is not None:
            m = self.motion
            arrays |= {
                "motion_coef": np.asarray(m.coef, np.float64),
                "motion_sigma": np.asarray(m.sigma, np.float64),
                "motion_pivot": np.asarray(m.pivot, np.float64),
                "motion_fps": np.float64(m.fps),
            }
        with _io.atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)

    def resized(self, scale: float) -> Idle:
        """The same for a head scaled by `scale` (its images and points)."""
        if scale == 1:
            return self
        from skimage.transform import resize

        h, w = round(self.size[0] * scale), round(self.size[1] * scale)
        blinks = motion = None
        if self.blinks is not None:
            b = self.blinks
            y0, y1, x0, x1 = b.box
            box = (int(np.floor(y0 * scale)), int(np.ceil(y1 * scale)), int(np.floor(x0 * scale)),
                   int(np.ceil(x1 * scale)))  # fmt: skip
            box = (box[0], min(box[1], h), box[2], min(box[3], w))
            shape = (box[1] - box[0], box[3] - box[2])
            sequences = tuple(
                np.clip(
                    resize(s.astype(np.float64), (len(s), *shape, 3), anti_aliasing=True) + 0.5, 0, 255
                ).astype(np.uint8)
                for s in b.sequences
            )
            mask = np.clip(resize(b.mask.astype(np.float64), shape, anti_aliasing=True), 0, 1).astype(
                np.float32
            )
            blinks = dataclasses.replace(b, sequences=sequences, box=box, mask=mask)
        if self.motion is not None:
            m = self.motion
            sigma = m.sigma.copy()
            sigma[:, :2] *= scale
            motion = dataclasses.replace(m, sigma=sigma, pivot=m.pivot * scale)
        return Idle(blinks, motion, (h, w), self.stats)


def load(path: str | Path, size: tuple[int, int]) -> Idle:
    """Read and check an ``idle.npz`` for a head of `size` (height, width); a `ValueError` names
    the file and what is wrong."""
    from jaxtalk import _io

    p = Path(path)
    numeric = ("format", "size", "blink_frames", "blink_lengths", "blink_box", "blink_mask",
               "blink_rate", "blink_durations", "blink_fps", "motion_coef", "motion_sigma",
               "motion_pivot", "motion_fps")  # fmt: skip
    data = _io.read_npz(p, "file of blinks and head motion", ("format", "size"), numeric=numeric)

    def bad(why: str) -> ValueError:
        return ValueError(f"{p}: {why}")

    def scalar(key: str, low: float, high: float) -> float:
        a = data[key]
        if a.shape != () or not np.isfinite(a) or not low <= float(a) <= high:
            raise bad(f"{key}: expected a number in [{low:g}, {high:g}], got {a.tolist()!r}")
        return float(a)

    def whole(a) -> bool:  # finite integers, so that int() of them cannot fail
        return bool(np.all(np.isfinite(a)) and np.all(a == np.round(a)))

    if data["format"].shape != () or not whole(data["format"]) or int(data["format"]) != FORMAT:
        raise bad(f"format: expected {FORMAT}, got {data['format'].tolist()!r}")
    if (
        data["size"].shape != (2,)
        or not whole(data["size"])
        or tuple(int(v) for v in data["size"]) != tuple(size)
    ):
        raise bad(
            f"size: made for a head of {data['size'].tolist()} (height, width), this head is {list(size)}"
        )
    stats: dict = {}
    if "stats" in data:
        try:
            stats = json.loads(str(data["stats"]))
        except ValueError:
            raise bad("stats: not JSON") from None
        if not isinstance(stats, dict):
            raise bad("stats: expected a JSON object")
    blinks = motion = None
    keys = (
        "blink_frames",
        "blink_lengths",
        "blink_box",
        "blink_mask",
        "blink_rate",
        "blink_durations",
        "blink_fps",
    )
    present = [k for k in keys if k in data]
    if present and len(present) != len(keys):
        raise bad(f"blinks: missing {', '.join(k for k in keys if k not in data)}")
    if present:
        box = data["blink_box"]
        if box.shape != (4,) or box.dtype.kind not in "iu":
            raise bad("blink_box: expected 4 integers (y0, y1, x0, x1)")
        y0, y1, x0, x1 = (int(v) for v in box)
        if not (0 <= y0 < y1 <= size[0] and 0 <= x0 < x1 <= size[1]):
            raise bad(f"blink_box: {box.tolist()} is not a box inside the head's {size[0]}×{size[1]} images")
        shape = (y1 - y0, x1 - x0)
        mask = data["blink_mask"]
        if mask.shape != shape or not np.all(np.isfinite(mask)) or mask.min() < 0 or mask.max() > 1:
            raise bad(f"blink_mask: expected {shape} weights in [0, 1]")
        frames, lengths = data["blink_frames"], data["blink_lengths"]
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != (*shape, 3):
            raise bad(f"blink_frames: expected uint8 frames of shape (n, {shape[0]}, {shape[1]}, 3)")
        if lengths.ndim != 1 or lengths.dtype.kind not in "iu" or len(lengths) == 0 or lengths.min() < 3:
            raise bad("blink_lengths: expected the lengths (≥ 3 frames) of one or more sequences")
        if int(lengths.sum()) != len(frames):
            raise bad(
                f"blink_lengths: they add up to {int(lengths.sum())} frames, blink_frames has {len(frames)}"
            )
        durations = data["blink_durations"]
        if (
            durations.ndim != 1
            or len(durations) == 0
            or not np.all(np.isfinite(durations))
            or durations.min() <= 0
        ):
            raise bad("blink_durations: expected one or more positive durations (s)")
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        blinks = Blinks(
            sequences=tuple(frames[s : s + n] for s, n in zip(starts, lengths, strict=True)),
            box=(y0, y1, x0, x1), mask=mask.astype(np.float32), rate=scalar("blink_rate", 0, 200),
            durations=durations.astype(np.float64), fps=scalar("blink_fps", 1, 1000),
        )  # fmt: skip
    keys = ("motion_coef", "motion_sigma", "motion_pivot", "motion_fps")
    present = [k for k in keys if k in data]
    if present and len(present) != len(keys):
        raise bad(f"motion: missing {', '.join(k for k in keys if k not in data)}")
    if present:
        coef, sigma, pivot = data["motion_coef"], data["motion_sigma"], data["motion_pivot"]
        if (
            coef.ndim != 3
            or coef.shape[:2] != (2, 4)
            or not 1 <= coef.shape[2] <= 16
            or not np.all(np.isfinite(coef))
        ):
            raise bad("motion_coef: expected finite (2, 4, p) coefficients, 1 ≤ p ≤ 16")
        if sigma.shape != (2, 4) or not np.all(np.isfinite(sigma)) or sigma.min() < 0:
            raise bad("motion_sigma: expected (2, 4) standard deviations ≥ 0")
        if pivot.shape != (2,) or not np.all(np.isfinite(pivot)):
            raise bad("motion_pivot: expected a point (x, y)")
        for s in range(2):
            for j in range(4):
                if not stationary(coef[s, j]):
                    raise bad(f"motion_coef: the {STATES[s]} model of {PARAMS[j]} is not stationary")
        motion = Motion(coef.astype(np.float64), sigma.astype(np.float64), pivot.astype(np.float64),
                        scalar("motion_fps", 1, 1000))  # fmt: skip
    return Idle(blinks, motion, tuple(size), stats)


# ---- measuring: the same functions measure the corpus and the rendered videos ------------------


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


def similarity_matrix(params: np.ndarray) -> np.ndarray:
    """(…, 3, 3) similarity matrices from (…, 4) = (a, b, tx, ty)."""
    p = np.asarray(params, np.float64)
    out = np.zeros((*p.shape[:-1], 3, 3))
    a, b, tx, ty = np.moveaxis(p, -1, 0)
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = a, -b, tx
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = b, a, ty
    out[..., 2, 2] = 1.0
    return out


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


def stationary(coef: np.ndarray) -> bool:
    """Whether x_t = Σ coef[i] · x_{t−1−i} + noise is stationary (every root of its companion
    matrix inside the unit circle)."""
    coef = np.asarray(coef, np.float64)
    p = len(coef)
    companion = np.zeros((p, p))
    companion[0] = coef
    companion[1:, :-1] = np.eye(p - 1)
    return bool(np.max(np.abs(np.linalg.eigvals(companion))) < 1.0)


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


# ---- rendering ---------------------------------------------------------------------------------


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


def place_blinks(blinks: Blinks, n_frames: int, fps: float, rng: np.random.Generator,
                 avoid: list[tuple[float, float]] = ()) -> list[tuple[int, int]]:  # fmt: skip
    """Where blinks go in a video of `n_frames` at `fps`: (first frame, sequence index) pairs.

    Blink onsets follow a renewal process whose intervals are Gamma(`INTERVAL_SHAPE`) with the
    corpus' mean interval (60 / rate s), seen from a random moment (the first onset is the
    residual of a length-biased interval, so that a video of any length has the rate); each blink
    is one of the head's sequences, drawn uniformly (so durations follow the corpus'). A blink
    that would overlap
    an interval of `avoid` (s) is moved to start just after it; one that would not end before the
    video does is the longest sequence that does (or, with too little time left, the shortest, cut
    by the end), so that short videos keep the rate.
    """
    if blinks.rate <= 0 or n_frames < 2:
        return []
    duration = n_frames / fps
    mean = 60.0 / blinks.rate
    scale = mean / INTERVAL_SHAPE
    # a stationary start: the video begins at a uniform point of a length-biased interval
    t = rng.uniform(0.0, 1.0) * rng.gamma(INTERVAL_SHAPE + 1, scale)
    placed = []
    end_of_last = -np.inf
    first_onset = True
    while True:
        if not first_onset:
            t += rng.gamma(INTERVAL_SHAPE, scale)
        first_onset = False
        k = int(rng.integers(len(blinks.sequences)))
        if t >= duration:
            break
        length = len(blinks.sequences[k]) / blinks.fps
        start = max(t, end_of_last + 0.1)
        moved = True
        while moved:
            moved = False
            for lo, hi in avoid:
                if start < hi + 0.04 and start + length > lo - 0.04:
                    start = hi + 0.04
                    moved = True
        first = int(np.ceil(start * fps))
        if (first / fps) + length > duration:
            room = duration - first / fps
            fits = [j for j, seq in enumerate(blinks.sequences) if len(seq) / blinks.fps <= room]
            if fits:
                k = max(fits, key=lambda j: len(blinks.sequences[j]))
            else:  # the shortest, cut by the end of the video as a recording's would be
                k = min(range(len(blinks.sequences)), key=lambda j: len(blinks.sequences[j]))
            if first >= n_frames:
                break
            length = len(blinks.sequences[k]) / blinks.fps
        placed.append((first, k))
        end_of_last = first / fps + length
        t = max(t, start)
    return placed


def blink_frame(blinks: Blinks, index: int, age: float) -> np.ndarray | None:
    """The frame of sequence `index` shown `age` seconds after the blink began (None after it)."""
    seq = blinks.sequences[index]
    k = round(age * blinks.fps)
    return seq[k] if 0 <= k < len(seq) else None


def composite_blink(frame: np.ndarray, blinks: Blinks, index: int, age: float) -> np.ndarray:
    """`frame` with the eyes of blink `index` at `age` s, under the mask.

    The sequence's frames between its open first and last ones replace the frame's eye region,
    brought to its colour (each channel scaled by the ratio of the frame's mean under the mask to
    the sequence's first, open frame's); its open first and last frames leave the frame as it is,
    so the blink starts and ends on the rendered face's own eyes. The rest of the frame is
    untouched.
    """
    seq = blinks.sequences[index]
    k = round(age * blinks.fps)
    if not 0 < k < len(seq) - 1:
        return frame
    y0, y1, x0, x1 = blinks.box
    m = blinks.mask[..., None]
    here = frame[y0:y1, x0:x1].astype(np.float32)
    open_ = seq[0].astype(np.float32)
    gain = (here * m).sum(axis=(0, 1)) / np.maximum((open_ * m).sum(axis=(0, 1)), 1.0)
    shown = seq[k].astype(np.float32) * gain
    out = np.array(frame, copy=True)
    out[y0:y1, x0:x1] = np.clip(here + m * (shown - here) + 0.5, 0, 255).astype(np.uint8)
    return out


def _move_one(frame, matrix):
    h, w = frame.shape[:2]
    ys, xs = jnp.mgrid[0:h, 0:w]
    xy = jnp.stack([xs, ys], axis=-1).astype(jnp.float32)
    inv = jnp.linalg.inv(matrix.astype(jnp.float32))
    src = xy @ inv[:2, :2].T + inv[:2, 2]
    out = sample_bilinear(frame, src)
    return jnp.clip(jnp.round(out), 0, 255).astype(jnp.uint8)


_move = jax.jit(_move_one)


def move(frame: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """`frame` (H, W, 3) uint8 with its content moved by the similarity `matrix` (3 × 3, output =
    matrix · input): each output pixel samples the frame at matrix⁻¹ · x, bilinearly, clamped to
    the frame's edge where that falls outside (the border is the frame's own background, never
    black)."""
    return np.asarray(_move(np.asarray(frame), np.asarray(matrix, np.float32)))


def speech_mask(phones, times: np.ndarray) -> np.ndarray:
    """(T,) whether each frame time falls in a phone that is not silence."""
    from jaxtalk import phones as _phones

    out = np.zeros(len(times), bool)
    for p in phones:
        if p.label != _phones.SILENCE:
            out |= (times >= p.start) & (times < p.end)
    return out


def closures(phones, labels=CLOSURES) -> list[tuple[float, float]]:
    """The (start, end) times of the phones in `labels` (the bilabial closures by default)."""
    return [(p.start, p.end) for p in phones if p.label in labels]


@dataclasses.dataclass(frozen=True)
class Animation:
    """What the renderer adds to an utterance's frames: the blinks placed ((first frame, sequence)
    pairs), the pose of each frame ((T, 3, 3) matrices, or None for a still head)."""

    blinks: list[tuple[int, int]]
    poses: np.ndarray | None


def animate(idle: Idle | None, phones, times: np.ndarray, fps: float, *, motion: bool = True,
            blinks: bool = True, seed: int = 0) -> Animation:  # fmt: skip
    """The blinks and head motion of one utterance (its `phones` and frame `times`), from `seed`
    and the utterance itself: the same seed and utterance, the same animation. Without `idle`
    data, or with both off, nothing moves."""
    import zlib

    # the utterance is part of the seed: with one seed, every sentence of a batch blinks and moves
    # its own way, and the same sentence the same way each time
    said = zlib.crc32(repr([(p.label, round(p.start, 4), round(p.end, 4)) for p in phones]).encode())
    placed: list[tuple[int, int]] = []
    poses = None
    if idle is not None and blinks and idle.blinks is not None:
        rng = np.random.default_rng([seed, said, 1])
        placed = place_blinks(idle.blinks, len(times), fps, rng, closures(phones))
    if idle is not None and motion and idle.motion is not None:
        rng = np.random.default_rng([seed, said, 2])
        path = motion_path(idle.motion, speech_mask(phones, times), fps, rng)
        poses = pose_matrix(path, idle.motion.pivot)
    return Animation(placed, poses)


def living_frames(frames, idle: Idle | None, phones, times: np.ndarray, fps: float, *, motion: bool = True,
                  blinks: bool = True, seed: int = 0):  # fmt: skip
    """`frames` with the head's `motion` and `blinks` (as `animate`, picked by `seed`) applied, and
    the `Animation`."""
    anim = animate(idle, phones, times, fps, motion=motion, blinks=blinks, seed=seed)
    return apply(frames, anim, idle, fps), anim


def apply(frames, animation: Animation, idle: Idle | None, fps: float):
    """Yield `frames` (an iterable of (H, W, 3) uint8) with the `animation`'s blinks composited and
    its poses applied; frames are passed on unchanged (the same arrays) when it has neither."""
    if not animation.blinks and animation.poses is None:
        yield from frames
        return
    starts = dict(animation.blinks)
    active: list[tuple[int, int]] = []
    for t, frame in enumerate(frames):
        if t in starts:
            active.append((t, starts[t]))
        out = frame
        for first, k in active:
            out = composite_blink(out, idle.blinks, k, (t - first) / fps)
        active = [
            (first, k)
            for first, k in active
            if blink_frame(idle.blinks, k, (t + 1 - first) / fps) is not None
        ]
        if animation.poses is not None:
            out = move(out, animation.poses[t])
        yield out
