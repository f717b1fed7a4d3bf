"""Lip-track datasets: tracked feature points of real speech with their phone alignment.

**The track format** (written by ``python -m jaxtalk.capture build --tracks DIR``): a folder of
``<sentence>.npz`` files, each with

- ``points`` (T, n, 2): the n feature points of every frame in the head's image coordinates
  (x, y pixels), NaN where the face was lost;
- ``times`` (T,): the time of each frame in seconds;
- ``tracked`` (T,) bool (optional; default: frames whose points are finite);
- ``phones`` (M,) ARPAbet labels (or SIL), ``phone_start`` / ``phone_end`` (M,) seconds;

and optionally ``index.json`` (ignored here: every ``.npz`` is read). Other files written by other
trackers work as long as they follow this layout.

Sentences are batched with padding and masks (`Batch`), so that the residuals of all of them are
one vectorised computation rather than a Python loop.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _io, coarticulation
from jaxtalk import phones as _phones


class TrackWarning(UserWarning):
    """A sentence left out of a dataset (too short, never tracked); the message names its file."""


@dataclasses.dataclass(frozen=True)
class Sentence:
    """One tracked sentence.

    **Fields:**

    - `name`: the file's stem.
    - `times`: (T,) frame times in seconds.
    - `points`: (T, n, 2) tracked points, NaN where the face was lost.
    - `tracked`: (T,) bool, False where the face was lost.
    - `phones`: the ARPAbet labels of the alignment; `start`, `end` (M,) their times in seconds.
    """

    name: str
    times: np.ndarray
    points: np.ndarray
    tracked: np.ndarray
    phones: tuple[str, ...]
    start: np.ndarray
    end: np.ndarray

    @property
    def visemes(self) -> np.ndarray:
        """(M,) row of each phone in the viseme tables (`jaxtalk.phones.VISEMES` order)."""
        return np.array([_phones.VISEME_INDEX[p] for p in self.phones], np.int32)

    @property
    def track(self) -> coarticulation.PhoneTrack:
        """The phones as the corrections read them (`jaxtalk.coarticulation.PhoneTrack`)."""
        return coarticulation.PhoneTrack(np.asarray(self.start), np.asarray(self.end), self.visemes,
                                         tuple(self.phones))  # fmt: skip


def read_track(path: str | Path, *, n_points: int | None = None) -> Sentence:
    """Read one track file and check it; a `ValueError` names the file and what is wrong.

    **Arguments:**

    - `path`: the ``.npz`` file.
    - `n_points`: the number of points the head has; a track with another number is refused.
    """
    path = Path(path)
    data = _io.read_npz(
        path,
        "lip-track file",
        ("points", "times", "phones", "phone_start", "phone_end"),
        numeric=("points", "times", "phone_start", "phone_end", "tracked"),
    )
    if any(np.asarray(data[k]).ndim != 1 for k in ("times", "phones", "phone_start", "phone_end")):
        raise ValueError(f"{path}: times, phones, phone_start and phone_end must be lists (1-D arrays)")
    points = np.asarray(data["points"], np.float64)
    times = np.asarray(data["times"], np.float64)
    labels = tuple(str(p) for p in data["phones"])
    start = np.asarray(data["phone_start"], np.float64)
    end = np.asarray(data["phone_end"], np.float64)
    tracked = np.asarray(data["tracked"], bool) if "tracked" in data else None
    if tracked is not None and tracked.shape != times.shape:
        raise ValueError(f"{path}: tracked must be one flag per frame, {times.shape[0]} of them")
    if points.ndim != 3 or points.shape[2] != 2:
        raise ValueError(f"{path}: points must have shape (frames, n_points, 2), got {points.shape}")
    if n_points is not None and points.shape[1] != n_points:
        raise ValueError(f"{path}: tracks have {points.shape[1]} points per frame, the head has {n_points}")
    if times.shape != (points.shape[0],) or not np.all(np.isfinite(times)):
        raise ValueError(f"{path}: times must be {points.shape[0]} finite seconds, one per frame")
    if points.shape[0] > 1 and np.any(np.diff(times) <= 0):
        raise ValueError(f"{path}: frame times must increase")
    if not (len(labels) == start.shape[0] == end.shape[0]):
        raise ValueError(f"{path}: phones, phone_start and phone_end have different lengths")
    for i, label in enumerate(labels):
        if label not in _phones.VISEME_INDEX:
            raise ValueError(
                f"{path}: phone {i} is {label!r}, which the head does not know "
                f"(expected ARPAbet phones or SIL: {', '.join(_phones.VISEMES)})"
            )
    finite = np.all(np.isfinite(points), axis=(1, 2))
    tracked = finite if tracked is None else (tracked & finite)
    if labels:
        try:
            coarticulation.Segments.create(np.zeros(len(labels), np.int32), start, end)
        except ValueError as err:
            raise ValueError(f"{path}: bad phone alignment: {err}") from None
    return Sentence(path.stem, times, points, tracked, labels, start, end)


def load_tracks(
    folder: str | Path,
    *,
    n_points: int | None = None,
    names: Sequence[str] | None = None,
) -> list[Sentence]:
    """Read every track in `folder` (sorted by name); unusable sentences are left out with a warning.

    A sentence is left out (a `TrackWarning` naming it) when it has no phone, when its frames span
    less than one phone, or when no frame of it was tracked. A folder with no usable sentence is a
    `ValueError`.

    **Arguments:**

    - `folder`: the track folder.
    - `n_points`: the head's number of points (tracks with another number are an error).
    - `names`: read only these sentences (file stems).
    """
    folder = Path(folder)
    if not folder.is_dir():
        what = "a file, not a folder" if folder.exists() else "no such directory"
        raise ValueError(f"{folder}: not a track folder ({what})")
    files = sorted(folder.glob("*.npz"))
    if names is not None:
        wanted = set(names)
        files = [f for f in files if f.stem in wanted]
        absent = wanted - {f.stem for f in files}
        if absent:
            raise ValueError(f"{folder}: no tracks for {', '.join(sorted(absent))}")
    if not files:
        raise ValueError(f"{folder}: no lip-track files (*.npz)")
    out = []
    for f in files:
        s = read_track(f, n_points=n_points)
        why = _unusable(s)
        if why:
            warnings.warn(f"{f}: {why}; left out", TrackWarning, stacklevel=2)
            continue
        out.append(s)
    if not out:
        raise ValueError(f"{folder}: none of its {len(files)} sentences is usable (see the warnings)")
    return out


def _unusable(s: Sentence) -> str:
    if not s.phones:
        return "no phones in its alignment"
    if not s.tracked.any():
        return f"no tracked frame in its {len(s.times)} frames (all NaN)"
    span = s.times[-1] - s.times[0] if len(s.times) > 1 else 0.0
    shortest = float(np.min(s.end - s.start))
    if len(s.times) < 2 or span < shortest:
        return f"{len(s.times)} frame(s) spanning {span:.3f} s, shorter than one phone"
    return ""


def split(sentences: Sequence[Sentence], held_out: float = 0.2, *, seed: int = 0):
    """Split by sentence into (training, held-out) lists, reproducibly for a given `seed`.

    At least one sentence goes to each side when there are two or more.
    """
    if not 0.0 <= held_out < 1.0:
        raise ValueError(f"held_out: expected a fraction in [0, 1), got {held_out!r}")
    order = sorted(range(len(sentences)), key=lambda i: sentences[i].name)
    rng = np.random.default_rng(seed)
    order = [order[i] for i in rng.permutation(len(order))]
    n_test = round(held_out * len(order))
    if held_out > 0 and len(order) >= 2:
        n_test = min(max(n_test, 1), len(order) - 1)
    test = sorted(order[:n_test])
    train = sorted(order[n_test:])
    return [sentences[i] for i in train], [sentences[i] for i in test]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["times", "observed", "mask", "segments", "offset"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class Batch:
    """Sentences padded to common lengths, as arrays with a leading sentence axis.

    **Fields:**

    - `times`: (N, T) frame times (padding repeats the last time).
    - `observed`: (N, T, k) tracked PC coordinates (0 where masked).
    - `mask`: (N, T) bool, True for tracked real frames.
    - `segments`: `jaxtalk.coarticulation.Segments` with fields of shape (N, M).
    - `offset`: (N, k) the rest-pose offset removed from each sentence's PCs (0 where none was).
    """

    times: jax.Array
    observed: jax.Array
    mask: jax.Array
    segments: coarticulation.Segments
    offset: jax.Array

    @property
    def n_frames(self) -> int:
        return int(np.sum(np.asarray(self.mask)))


def make_batch(
    sentences: Sequence[Sentence],
    model,
    *,
    pad_frames: int | None = None,
    pad_segments: int | None = None,
    rest: np.ndarray | None = None,
    dtype=jnp.float64,
) -> Batch:
    """Project every sentence's points onto the shape model and pad them into one `Batch`.

    **Rest-pose offset.** Recordings differ from sentence to sentence in ways no phone explains:
    the jaw's rest position, the head's pitch, what the stabilisation leaves (on GRID s1, 60–85 % of
    each PC's spread is a per-sentence offset). With `rest` given (the head's silence shape), each
    sentence is shifted in PC space so that its rest frames — tracked frames in the leading and
    trailing silence, more than 50 ms from speech — average to the rest shape. Only those frames are
    used, never the speech being modelled.

    **Arguments:**

    - `sentences`: the tracks.
    - `model`: the head's `jaxtalk.ShapeModel`.
    - `rest`: (n, 2) points of the rest shape, or None for no offset.
    - `pad_frames`, `pad_segments`: lengths to pad to (default: the longest sentence), so that
      batches of different sentences share one compiled program.
    """
    if not sentences:
        raise ValueError("sentences: expected at least one sentence")
    t_max = max(len(s.times) for s in sentences)
    m_max = max(len(s.phones) for s in sentences)
    t_pad = t_max if pad_frames is None else int(pad_frames)
    m_pad = m_max if pad_segments is None else int(pad_segments)
    if t_pad < t_max or m_pad < m_max:
        raise ValueError(f"pad_frames, pad_segments: expected at least {t_max} and {m_max}")
    k = model.n_components
    times = np.zeros((len(sentences), t_pad))
    observed = np.zeros((len(sentences), t_pad, k))
    mask = np.zeros((len(sentences), t_pad), bool)
    offset = np.zeros((len(sentences), k))
    rest_pc = None if rest is None else np.asarray(model.project(np.asarray(rest, np.float64)), np.float64)
    segs = []
    for i, s in enumerate(sentences):
        n = len(s.times)
        times[i, :n] = s.times
        times[i, n:] = s.times[-1]
        pts = np.where(s.tracked[:, None, None], s.points, 0.0)
        observed[i, :n] = np.asarray(model.project(pts.reshape(n, -1)), np.float64)
        if rest is not None:
            frames = rest_frames(s)
            if frames.any():
                offset[i] = observed[i, :n][frames].mean(axis=0) - rest_pc
                observed[i, :n] -= offset[i]
        observed[i, :n][~s.tracked] = 0.0
        mask[i, :n] = s.tracked
        segs.append(coarticulation.Segments.create(s.visemes, s.start, s.end, pad_to=m_pad, dtype=dtype))
    segments = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *segs)
    return Batch(jnp.asarray(times, dtype), jnp.asarray(observed, dtype), jnp.asarray(mask), segments,
                 jnp.asarray(offset, dtype))  # fmt: skip


def rest_frames(s: Sentence, margin: float = 0.05) -> np.ndarray:
    """(T,) tracked frames of the leading and trailing silence, more than `margin` s from speech."""
    spoken = [j for j, p in enumerate(s.phones) if p != _phones.SILENCE]
    if not spoken:
        return s.tracked.copy()
    a, b = s.start[spoken[0]], s.end[spoken[-1]]
    return s.tracked & ((s.times < a - margin) | (s.times > b + margin))


def viseme_counts(sentences: Sequence[Sentence]) -> np.ndarray:
    """(n_visemes,) how many times each viseme's phone is said in `sentences`."""
    counts = np.zeros(len(_phones.VISEMES), np.int64)
    for s in sentences:
        np.add.at(counts, s.visemes, 1)
    return counts
