"""The Utterance: what every speech front end produces and the animation consumes.

Times are in seconds. `phones` are ARPAbet labels of `jaxtalk.phones.VISEMES` (silence is
``"SIL"``), sorted, not overlapping, and tiling the audio from 0 to its duration; `words` are the
words with their times where known.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxtalk import phones as _phones

#: How far the phones may fall short of (or run past) the end of the audio, in seconds.
TILING_TOLERANCE = 0.010
#: The silence that synthetic speech ends with at least, in seconds: time for the mouth to close
#: to the head's rest shape after the last phone (TTS engines stop within a few ms of it).
REST_TAIL = 0.2


@dataclasses.dataclass(frozen=True)
class Interval:
    """A labelled interval of time: a phone or a word."""

    label: str
    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def centre(self) -> float:
        return 0.5 * (self.start + self.end)


@dataclasses.dataclass(frozen=True)
class Utterance:
    """Audio with its phone (and word) timing.

    **Fields:**

    - `audio`: (n,) float32 mono samples in [−1, 1].
    - `sample_rate`: samples per second.
    - `phones`: `Interval`s of ARPAbet phones tiling [0, duration].
    - `words`: `Interval`s of words, possibly empty.
    - `source`: where the timing came from (engine and voice, or file names).
    """

    audio: np.ndarray
    sample_rate: int
    phones: tuple[Interval, ...]
    words: tuple[Interval, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        if self.sample_rate <= 0:
            raise ValueError(f"sample_rate: expected a positive rate, got {self.sample_rate}")
        if not self.phones:
            raise ValueError("phones: expected at least one phone")
        for i, p in enumerate(self.phones):
            if p.label not in _phones.VISEME_INDEX:
                raise ValueError(f"phones[{i}]: unknown phone {p.label!r}")
            if not p.end > p.start:
                raise ValueError(
                    f"phones[{i}] ({p.label}): ends at {p.end} s, not after its start {p.start} s"
                )
            if i and p.start < self.phones[i - 1].end - 1e-6:
                raise ValueError(f"phones[{i}] ({p.label}): starts before phones[{i - 1}] ends")
        if (
            abs(self.phones[0].start) > TILING_TOLERANCE
            or abs(self.phones[-1].end - self.duration) > TILING_TOLERANCE
        ):
            raise ValueError(
                f"phones: expected to cover the audio, 0 … {self.duration:.3f} s, "
                f"got {self.phones[0].start:.3f} … {self.phones[-1].end:.3f} s"
            )

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(p.label for p in self.phones)

    def visemes(self) -> tuple[int, ...]:
        """Indices of the phones in `jaxtalk.phones.VISEMES`."""
        return tuple(_phones.VISEME_INDEX[p.label] for p in self.phones)


def ending_at_rest(utterance: Utterance, tail: float = REST_TAIL) -> Utterance:
    """`utterance` ending with at least `tail` seconds of silence: the audio padded with zeros and
    its final silence lengthened, or one added after the last phone. An utterance that ends with
    that much silence already is returned as it is."""
    last = utterance.phones[-1]
    rate = utterance.sample_rate
    have = utterance.duration - (last.start if last.label == _phones.SILENCE else last.end)
    missing = round((tail - have) * rate)
    if missing <= 0:
        return utterance
    audio = np.concatenate([utterance.audio, np.zeros(missing, utterance.audio.dtype)])
    end = len(audio) / rate
    if last.label == _phones.SILENCE:
        phones = (*utterance.phones[:-1], Interval(_phones.SILENCE, last.start, end))
    else:
        phones = (*utterance.phones, Interval(_phones.SILENCE, last.end, end))
    return dataclasses.replace(utterance, audio=audio, phones=phones)


def tile(intervals: list[Interval], duration: float) -> tuple[Interval, ...]:
    """Phones that cover [0, duration]: gaps filled with silence, neighbouring silences merged.

    The last phone is cut (or stretched by at most `TILING_TOLERANCE`) to end at `duration`;
    phones that start after the end of the audio are dropped.
    """
    out: list[Interval] = []

    def push(label: str, start: float, end: float) -> None:
        if end - start <= 1e-9:
            return
        if out and label == _phones.SILENCE and out[-1].label == _phones.SILENCE:
            out[-1] = Interval(label, out[-1].start, end)
        else:
            out.append(Interval(label, start, end))

    t = 0.0
    for iv in intervals:
        start, end = max(iv.start, t), min(iv.end, duration)
        if start >= duration:
            break
        push(_phones.SILENCE, t, start)
        push(iv.label, start, end)
        t = max(t, end)
    push(_phones.SILENCE, t, duration)
    if out and out[-1].end < duration:
        out[-1] = Interval(out[-1].label, out[-1].start, duration)
    return tuple(out)


def split_interval(labels: tuple[str, ...], start: float, end: float) -> list[Interval]:
    """Share one interval among several phones (a vowel + R split, a word's phones): vowels get
    twice the share of consonants, silence and R once."""
    if len(labels) == 1:
        return [Interval(labels[0], start, end)]
    weights = np.array([2.0 if p in _phones.VOWELS else 1.0 for p in labels])
    edges = start + (end - start) * np.concatenate([[0.0], np.cumsum(weights) / weights.sum()])
    return [Interval(p, float(a), float(b)) for p, a, b in zip(labels, edges[:-1], edges[1:], strict=True)]
