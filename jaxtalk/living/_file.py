"""The living face's file, ``idle.npz``: `Blinks`, `Motion`, `Idle` and its checked reading (`load`)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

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
    of the head it belongs to, `stats`: the figures measured on the corpus (a dict), and
    `posture`: (N, n, 2) float32, how each of N recorded takes held the n feature points at rest,
    from the takes' mean (or None)."""

    blinks: Blinks | None
    motion: Motion | None
    size: tuple[int, int]
    stats: dict = dataclasses.field(default_factory=dict)
    posture: np.ndarray | None = None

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
        if self.posture is not None:
            arrays["posture_offsets"] = np.asarray(self.posture, np.float32)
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
        posture = None if self.posture is None else (self.posture * scale).astype(np.float32)
        return Idle(blinks, motion, (h, w), self.stats, posture)


def stationary(coef: np.ndarray) -> bool:
    """Whether x_t = Σ coef[i] · x_{t−1−i} + noise is stationary (every root of its companion
    matrix inside the unit circle)."""
    coef = np.asarray(coef, np.float64)
    p = len(coef)
    companion = np.zeros((p, p))
    companion[0] = coef
    companion[1:, :-1] = np.eye(p - 1)
    return bool(np.max(np.abs(np.linalg.eigvals(companion))) < 1.0)


def load(path: str | Path, size: tuple[int, int]) -> Idle:
    """Read and check an ``idle.npz`` for a head of `size` (height, width); a `ValueError` names
    the file and what is wrong."""
    from jaxtalk import _io

    p = Path(path)
    numeric = ("format", "size", "blink_frames", "blink_lengths", "blink_box", "blink_mask",
               "blink_rate", "blink_durations", "blink_fps", "motion_coef", "motion_sigma",
               "motion_pivot", "motion_fps", "posture_offsets")  # fmt: skip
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
    posture = None
    if "posture_offsets" in data:
        posture = data["posture_offsets"]
        reach = max(size) / 4.0
        if (
            posture.ndim != 3
            or posture.shape[0] < 2
            or posture.shape[2] != 2
            or not np.all(np.isfinite(posture))
            or np.abs(posture).max() > reach
        ):
            raise bad(f"posture_offsets: expected (N ≥ 2, n, 2) finite offsets (px) within ±{reach:g}")
        posture = posture.astype(np.float32)
    return Idle(blinks, motion, tuple(size), stats, posture)
