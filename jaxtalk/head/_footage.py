"""A head's footage: every tracked frame of the videos it was built from, by reference.

Video Rewrite (Bregler, Covell & Slaney 1997) and MMM (Ezzat, Geiger & Poggio 2002) kept their
speaker's footage and showed it in runs, so that each frame of the mouth is a real frame whose
camera noise is new and whose neighbours follow it as they did in the recording. The ``footage``
mode does the same with a head's own takes: the head keeps, for every tracked frame, where it is
(the video and the frame), how it maps into the head's layout (the stabilising matrix) and its
22 points there; the videos stay where they are and are decoded as the renderer needs them.

``footage.npz`` in the head folder:

- ``videos`` (C,) str: each take's video, relative to the head folder where it lies below it,
  else absolute; ``first`` (C,) int: the frame where the take starts in its video (a stretch of a
  longer take); ``fps`` (): the videos' frame rate.
- ``clip`` (N,) int, ``frame`` (N,) int: each footage frame's take and its frame within the take
  (from ``first``), takes in order and frames ascending.
- ``matrices`` (N, 3, 3) float32: video frame → head layout; ``points`` (N, n, 2) float32: the
  frame's points in the head's layout; ``outline`` (N, 6, 2) float32: its face outline by the
  ears there (the jaw's hinge, `jaxtalk.capture.build.OUTLINE`), and ``outline_target`` (6, 2)
  the takes' usual one, where the head's images have theirs: the warp takes each frame's outline
  there too, so that its jaw line meets the still face's where the mask fades.
- ``posture`` (C, n, 2) float32: each take's posture, its rest shape (the mean of its frames
  before and after the speech) less the takes' mean: the ``footage`` mode shows a take behind the
  mouth, and the mouth must sit as that take does (`jaxtalk.living.posture` explains postures).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

FOOTAGE = "footage.npz"
#: Takes whose decoded frames the renderer keeps at once (a GRID take of 75 frames at 360 × 288
#: is 23 MB).
DECODED = 24
#: Takes decoded at once ahead of the renderer (`Footage.prefetch`): each is an ffmpeg process
#: that spends most of its ~0.1 s starting and probing the file, not decoding.
DECODERS = 4

_decoders: tuple[int, ThreadPoolExecutor] | None = None
_decoders_lock = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    """The decoding threads of this process (a forked child has none of its parent's)."""
    global _decoders
    with _decoders_lock:
        if _decoders is None or _decoders[0] != os.getpid():
            _decoders = (os.getpid(), ThreadPoolExecutor(DECODERS, thread_name_prefix="jaxtalk-footage"))
        return _decoders[1]


class FootageError(ValueError):
    """A footage file or a video it refers to that cannot be used; the message names it."""


@dataclasses.dataclass(frozen=True, eq=False)
class Footage:
    """Every tracked frame of a head's takes (module docstring). `videos` are resolved paths."""

    videos: tuple[Path, ...]
    first: np.ndarray
    fps: float
    clip: np.ndarray
    frame: np.ndarray
    matrices: np.ndarray
    points: np.ndarray
    outline: np.ndarray
    outline_target: np.ndarray
    posture: np.ndarray
    _decoded: OrderedDict = dataclasses.field(default_factory=OrderedDict, init=False, repr=False)
    # takes being decoded now, each by one thread: the others wait for its frames
    _decoding: dict = dataclasses.field(default_factory=dict, init=False, repr=False)
    # the server renders on several threads at once, all from one head's footage
    _lock: threading.Lock = dataclasses.field(default_factory=threading.Lock, init=False, repr=False)

    def __len__(self) -> int:
        return len(self.clip)

    @functools.cached_property
    def inverses(self) -> np.ndarray:
        """(N, 3, 3) float32: each footage frame's head layout → video frame (`matrices`
        inverted, in float64), made once."""
        return np.linalg.inv(self.matrices.astype(np.float64)).astype(np.float32)

    def successors(self) -> np.ndarray:
        """(N,) the footage frame that follows each one in its take, or −1 (the take's last
        tracked frame, or the next frame lost)."""
        nxt = np.full(len(self), -1, np.int64)
        follows = (self.clip[1:] == self.clip[:-1]) & (self.frame[1:] == self.frame[:-1] + 1)
        nxt[:-1][follows] = np.flatnonzero(follows) + 1
        return nxt

    def take(self, clip: int) -> np.ndarray:
        """(T, H, W, 3) uint8: the decoded frames of take `clip` (the last `DECODED` kept; safe to
        call from several threads at once, and a take is decoded once however many ask for it)."""
        with self._lock:
            if clip in self._decoded:
                self._decoded.move_to_end(clip)
                return self._decoded[clip]
            # a decode under way in this process (one in the parent of a forked child never ends)
            owner, pending = self._decoding.get(clip, (None, None))
            mine = owner != os.getpid()
            if mine:
                pending = Future()
                self._decoding[clip] = (os.getpid(), pending)
        if not mine:
            return pending.result()
        try:
            out = self._decode(clip)
            with self._lock:
                self._decoded[clip] = out
                self._decoded.move_to_end(clip)
                while len(self._decoded) > DECODED:
                    self._decoded.popitem(last=False)
        except BaseException as err:
            pending.set_exception(err)  # every thread waiting for the take gets the error
            raise
        else:
            pending.set_result(out)
        finally:
            with self._lock:
                if self._decoding.get(clip, (None, None))[1] is pending:
                    del self._decoding[clip]
        return out

    def prefetch(self, clips) -> None:
        """Start decoding takes `clips` on `DECODERS` threads, so that `take` finds them decoded
        or under way; what fails is raised by `take` when it is asked for."""
        with self._lock:
            asked = dict.fromkeys(int(c) for c in clips)
            here = os.getpid()
            wanted = [c for c in asked if c not in self._decoded and self._decoding.get(c, (0,))[0] != here]
        for clip in wanted:
            _pool().submit(self._quiet_take, clip)

    def _quiet_take(self, clip: int) -> None:
        try:
            self.take(clip)
        except Exception:  # take raises it again, with its message, when the renderer asks
            pass

    def _decode(self, clip: int) -> np.ndarray:
        from jaxtalk._io import decode_frames

        path = self.videos[clip]
        if not path.is_file():
            raise FootageError(f"{path}: the head's footage video is missing (take {clip} of {FOOTAGE})")
        last = int(self.frame[self.clip == clip].max()) + 1
        try:
            out = decode_frames(path, int(self.first[clip]), last, self.fps)
        except ValueError as err:
            raise FootageError(str(err)) from None
        if len(out) < last:
            raise FootageError(
                f"{path}: {len(out)} frames from frame {self.first[clip]}, the footage needs {last}"
            )
        out.flags.writeable = False  # shared by every rendering that shows the take
        return out

    def frames(self, index: np.ndarray) -> np.ndarray:
        """(K, H, W, 3) uint8: the video frames of footage frames `index`."""
        return np.stack([self.take(int(self.clip[i]))[int(self.frame[i])] for i in index])

    def resized(self, scale: float) -> Footage:
        """The footage for the head scaled by `scale` (`Head.resized`)."""
        s = np.diag([scale, scale, 1.0]).astype(np.float32)
        scaled = {k: (getattr(self, k) * scale).astype(np.float32) for k in _SCALED}
        # a copy decodes afresh: its decoded takes, like its lock, are its own (fields not in init)
        return dataclasses.replace(self, matrices=(s @ self.matrices).astype(np.float32), **scaled)

    def save(self, path: str | Path) -> None:
        """Write ``footage.npz`` at `path` (the video paths relative to its folder where they lie
        below it)."""
        path = Path(path)
        here = path.parent.resolve()
        names = []
        for v in self.videos:
            v = Path(v).resolve()
            names.append(os.path.relpath(v, here) if v.is_relative_to(here) else str(v))
        floats = {k: getattr(self, k).astype(np.float32) for k in _FLOATS}
        np.savez(path, videos=np.array(names), first=self.first.astype(np.int64), fps=np.float64(self.fps),
                 clip=self.clip.astype(np.int32), frame=self.frame.astype(np.int32), **floats)  # fmt: skip


#: The footage's float fields, and those that scale with the head.
_FLOATS = ("matrices", "points", "outline", "outline_target", "posture")
_SCALED = ("points", "outline", "outline_target", "posture")


def load(path: str | Path, points: int) -> Footage:
    """A head's ``footage.npz``, checked: `points` is the head's number of feature points.
    Raises `FootageError` naming the file and the field that is wrong."""
    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
        data = {k: z[k] for k in z.files}
    except Exception as err:
        raise FootageError(f"{path}: not a footage file ({type(err).__name__}: {err})") from None
    missing = [k for k in ("videos", "first", "fps", "clip", "frame", *_FLOATS) if k not in data]
    if missing:
        raise FootageError(f"{path}: missing {', '.join(missing)}")
    c, n = len(data["videos"]), len(data["clip"])
    shapes = {"first": (c,), "frame": (n,), "matrices": (n, 3, 3), "points": (n, points, 2),
              "outline": (n, 6, 2), "outline_target": (6, 2), "posture": (c, points, 2)}  # fmt: skip
    for key, shape in shapes.items():
        if data[key].shape != shape:
            raise FootageError(f"{path}: {key} has shape {data[key].shape}, expected {shape}")
    clip, frame = data["clip"].astype(np.int64), data["frame"].astype(np.int64)
    if n and (clip.min() < 0 or clip.max() >= c or frame.min() < 0):
        raise FootageError(f"{path}: clip and frame must index its {c} videos' frames")
    order = np.lexsort((frame, clip))
    if not np.array_equal(order, np.arange(n)):
        raise FootageError(f"{path}: frames must be in order of take, then frame")
    if not all(np.isfinite(data[k]).all() for k in _FLOATS):
        raise FootageError(f"{path}: {', '.join(_FLOATS)} must be finite")
    videos = tuple(
        Path(str(v)) if Path(str(v)).is_absolute() else path.parent / str(v) for v in data["videos"]
    )
    floats = {k: data[k].astype(np.float32) for k in _FLOATS}
    return Footage(videos, data["first"].astype(np.int64), float(data["fps"]), clip, frame, **floats)
