"""Processed clips, read again: the `Clip` that tracking makes of a video, its frames and audio
(read from the video on demand), and the eye aspect ratio of its landmarks. The head builder
(`jaxtalk.capture.build`) makes clips; it and the living face's measurement
(`jaxtalk.capture.living`) read them.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from jaxtalk._io import SEEK_BEFORE as SEEK_BEFORE
from jaxtalk._io import read_frames as read_frames


@dataclasses.dataclass
class Clip:
    """One tracked, aligned video."""

    name: str
    path: Path
    times: np.ndarray  # (T,)
    points: np.ndarray  # (T, 22, 2) crop coordinates, NaN where lost
    tracked: np.ndarray  # (T,) bool
    eyes_open: np.ndarray  # (T,) bool, False during blinks
    eye_ratio: np.ndarray  # (T,) eye aspect ratio (NaN where the face was lost)
    outline: np.ndarray  # (T, 6, 2) the outline by the ears (`OUTLINE`) in the crop, NaN where lost
    colour: np.ndarray  # (3,) mean RGB of the clip's frames: recording sessions differ in white balance
    matrices: np.ndarray  # (T, 3, 3) frame → crop
    phones: tuple  # Interval tuple
    words: tuple
    fps: float
    landmarks: np.ndarray | None = None  # (T, 68, 2) dlib's, in the frame (NaN where lost)
    descriptor: np.ndarray | None = None  # (128,) dlib's face descriptor of the first tracked frame
    first_frame: int = 0  # where the clip starts in its video (a `Segment` of a longer take)
    refined: np.ndarray | None = None  # (T,) bool: lips refined (`jaxtalk.capture.refine`), else dlib's


@functools.lru_cache(maxsize=1)
def video_audio(path: str, mtime: float) -> tuple[np.ndarray, int]:
    """A video's whole audio, read once for all of its segments (`mtime`: a changed file is read again)."""
    from jaxtalk.speech import read_audio

    return read_audio(path)


def clip_frames(clip: Clip) -> list[np.ndarray]:
    """The frames of a processed clip, read again from its video (its stretch only)."""
    frames, _ = read_frames(clip.path, clip.first_frame, len(clip.times))
    return frames


def clip_audio(clip: Clip) -> tuple[np.ndarray, int]:
    """The audio of a processed clip, read again from its video (its stretch only)."""
    audio, rate = video_audio(str(clip.path), Path(clip.path).stat().st_mtime)
    return audio_stretch(audio, rate, clip.first_frame, len(clip.times), clip.fps), rate


def audio_stretch(audio: np.ndarray, rate: int, first: int, count: int, fps: float) -> np.ndarray:
    """The audio of `count` video frames from frame `first` on."""
    a = round(first / fps * rate)
    return audio[a : a + round(count / fps * rate)]


def eye_aspect_ratio(landmarks: np.ndarray) -> np.ndarray:
    """Mean eye aspect ratio (height / width of both eyes, dlib 36–41 and 42–47); (T, 68, 2) → (T,)."""

    def one(e):
        h = np.linalg.norm(e[:, 1] - e[:, 5], axis=-1) + np.linalg.norm(e[:, 2] - e[:, 4], axis=-1)
        return h / (2 * np.linalg.norm(e[:, 0] - e[:, 3], axis=-1))

    return 0.5 * (one(landmarks[:, 36:42]) + one(landmarks[:, 42:48]))
