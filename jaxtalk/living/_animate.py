"""The living face at render time: blinks placed and composited, head motion generated and applied
to the frames."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk.living._file import CLOSURES, INTERVAL_SHAPE, Blinks, Idle
from jaxtalk.living._motion import motion_path, pose_matrix
from jaxtalk.warp import sample_bilinear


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


def _said(phones) -> int:
    """A number of the utterance, part of every seed: with one seed, every sentence of a batch
    blinks, moves and sits its own way, and the same sentence the same way each time."""
    import zlib

    return zlib.crc32(repr([(p.label, round(p.start, 4), round(p.end, 4)) for p in phones]).encode())


def posture(idle: Idle | None, phones, *, seed: int = 0) -> np.ndarray | None:
    """The posture of one take: (n, 2) offsets of the feature points, one of the head's recorded
    takes' (`Idle.posture`) drawn by `seed` and the utterance; None for a head without them.

    A speaker never holds the mouth quite the same way in two recordings: the jaw's rest, the lips'
    set and the head's pitch (which the stabilisation, a similarity, cannot take out) move every
    point of a take by a few pixels against the eyes and nose, the same through the take. The
    fitted coarticulation gives every take the mean; `posed` gives a take one of the recorded ones.
    """
    if idle is None or idle.posture is None:
        return None
    rng = np.random.default_rng([seed, _said(phones), 4])
    return idle.posture[int(rng.integers(len(idle.posture)))]


def posed(plan, idle: Idle | None, phones, *, seed: int = 0):
    """`plan` (a `jaxtalk.plan.Plan`) with every frame's target moved by the take's `posture`; the
    plan itself where the head has none. The renderer does not apply it by default: a random
    take cannot sit as a given recording did, so it costs the lip RMSE against the recordings
    what it gains in looking like one (docs/benchmarks.md)."""
    offset = posture(idle, phones, seed=seed)
    if offset is None:
        return plan
    return dataclasses.replace(plan, targets=(plan.targets + offset).astype(plan.targets.dtype))


def animate(idle: Idle | None, phones, times: np.ndarray, fps: float, *, motion: bool = True,
            blinks: bool = True, seed: int = 0) -> Animation:  # fmt: skip
    """The blinks and head motion of one utterance (its `phones` and frame `times`), from `seed`
    and the utterance itself: the same seed and utterance, the same animation. Without `idle`
    data, or with both off, nothing moves."""
    said = _said(phones)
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
