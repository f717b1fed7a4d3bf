"""One-take capture: find the sentences of a reading script in one long recording.

A speaker reads the script (`jaxtalk.capture.prompts`) in one take, pausing between sentences,
now and then re-reading one after a slip or skipping one. The take's audio is cut at its pauses
(`speech_spans`: frame energy against the recording's own noise floor), and each stretch of
speech is matched to the script in reading order (`find_prompts`): the sentences around the one
expected next are forced onto it with pocketsphinx and the best fit (`forced.fit_score`) is
kept when its alignment looks like speech (`forced.misfit`). So:

- a sentence read twice is matched twice, and the reading that fits better is kept (the later
  one where they fit alike: a speaker re-reads after a slip); so is speech off the script that
  resembles a sentence of it, since the sentence's own reading fits it better;
- a false start (a stretch that fits no sentence, followed by one that fits) is left out;
- a sentence split by a long pause is found as its stretches joined;
- a skipped sentence is never matched: the build warns, naming its line;
- a speaker who loses their place is found again by trying every sentence of the script.

Each sentence found becomes a `jaxtalk.capture.build.Segment` of the take, with its alignment:
the builder treats it as one clip.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Silence that separates two stretches of speech, and the shortest stretch kept (seconds).
MIN_PAUSE = 0.35
MIN_SPEECH = 0.25
#: Pauses longer than this never fall inside one sentence: stretches further apart are not joined.
MAX_JOIN = 2.0
#: Silence kept around each sentence's speech for its clip (seconds, at most half the pause).
MARGIN = 0.5
#: Where between the quiet frames' level and the loud ones' (in dB) speech begins.
LEVEL = 0.5
#: How far from the sentence expected next a stretch is first looked for: back (re-reads) and on.
BACK, AHEAD = 2, 3


@dataclasses.dataclass(frozen=True)
class Prompt:
    """One sentence of a script: its line in the file and its text."""

    line: int
    text: str


def read_script(path: str | Path) -> list[Prompt]:
    """The sentences of a script file, one a line (``#`` lines and blank lines skipped).

    A missing or empty file, or a line with no word to align, is a `ValueError` that names the
    file (and line).
    """
    from jaxtalk import _io
    from jaxtalk.speech.forced import normalise_transcript

    p = Path(path)
    text = _io.read_text(p, "script")
    out = []
    for no, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            normalise_transcript(line)
        except ValueError:
            raise ValueError(f"{p}, line {no}: expected a sentence to read, got {line!r}") from None
        out.append(Prompt(no, line))
    if not out:
        raise ValueError(f"{p}: the script has no sentences")
    return out


def speech_spans(audio: np.ndarray, rate: int, *, min_pause: float = MIN_PAUSE,
                 min_speech: float = MIN_SPEECH) -> list[tuple[float, float]]:  # fmt: skip
    """(start, end) seconds of the stretches of speech in `audio`, cut at pauses of `min_pause`.

    A 10 ms frame is speech when its energy is over the quiet frames' (the 10th percentile, the
    room's noise) by `LEVEL` of the way, in decibels, to the loud frames' (the 95th): a threshold
    that follows the recording's level and its noise rather than a fixed one.
    """
    x = np.asarray(audio, np.float64)
    if x.ndim > 1:
        x = x.mean(axis=1)
    hop = max(1, int(rate * 0.01))
    n = len(x) // hop
    if n == 0:
        return []
    frames = x[: n * hop].reshape(n, hop)
    db = 10 * np.log10(np.mean(frames**2, axis=1) + 1e-12)
    quiet, loud = np.percentile(db, 10), np.percentile(db, 95)
    if loud - quiet < 10:  # no speech stands out of the noise
        return []
    db = np.convolve(db, np.ones(5) / 5, mode="same")  # 50 ms: a click or a breath is not speech
    on = db > quiet + LEVEL * (loud - quiet)
    spans = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if spans and (a - spans[-1][1]) * 0.01 < min_pause:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    return [(a * 0.01, b * 0.01) for a, b in spans if (b - a) * 0.01 >= min_speech]


@dataclasses.dataclass(frozen=True)
class Found:
    """A script sentence found in a take: where its speech is (seconds in the take) and the clip
    around it, its alignment (an `Utterance`, times from the clip's start) and how well the text
    fits (`forced.fit_score`)."""

    prompt: Prompt
    speech: tuple[float, float]
    clip: tuple[float, float]
    utterance: object
    score: float


@dataclasses.dataclass
class Search:
    """What `find_prompts` found in a take: the sentences (reading order of the take), the stretches
    of speech that fit none, and the readings left out for a better one of the same sentence."""

    found: list[Found]
    unmatched: list[tuple[float, float]]
    replaced: list[Found]
    next: int  # the script index expected after the take


def _fit(audio, rate, span, prompts: Sequence[Prompt], indices):
    """The best-fitting of `prompts[indices]` for audio[span]: (index, score), or None."""
    from jaxtalk.speech import forced

    a, b = int(span[0] * rate), int(span[1] * rate)
    piece = audio[a:b]
    scores = []
    for i in indices:
        s = forced.fit_score(piece, rate, prompts[i].text)
        if s is not None:
            scores.append((s, i))
    if not scores:
        return None
    score, i = max(scores)
    return i, score


def _aligned(audio, rate, clip, prompt: Prompt, source: str):
    """The alignment of `prompt` on audio[clip], or None where it looks forced (`forced.misfit`)."""
    from jaxtalk.speech import forced

    a, b = int(clip[0] * rate), int(clip[1] * rate)
    try:
        return forced.align(audio[a:b], rate, prompt.text, source=source, misfit_error=True)
    except ValueError:
        return None


def find_prompts(audio: np.ndarray, rate: int, prompts: Sequence[Prompt], *, start: int = 0,
                 source: str = "take") -> Search:  # fmt: skip
    """Find `prompts` (a script, in reading order) in one take's `audio`; see the module's text.

    `start`: the script index the take is expected to begin at (the next one after an earlier
    take of the same script).
    """
    from jaxtalk.speech import forced

    audio = np.asarray(audio, np.float32)
    if audio.ndim > 1:
        audio = audio.mean(axis=1)
    # once at the recogniser's rate, rather than once for every sentence tried
    audio, rate = forced.to_model_rate(audio, rate), forced.MODEL_RATE
    duration = len(audio) / rate
    spans = speech_spans(audio, rate)
    found: list[Found] = []
    unmatched: list[tuple[float, float]] = []
    replaced: list[Found] = []
    expected = start
    i = 0
    n = len(prompts)

    def around(k: int) -> tuple[int, ...]:
        return tuple(range(max(0, k - BACK), min(n, k + AHEAD + 1)))

    def clip_of(first: int, last: int) -> tuple[float, float]:
        lo = spans[first - 1][1] if first > 0 else 0.0
        hi = spans[last + 1][0] if last + 1 < len(spans) else duration
        a, b = spans[first][0], spans[last][1]
        return max(0.0, a - min(MARGIN, (a - lo) / 2)), min(duration, b + min(MARGIN, (hi - b) / 2))

    @functools.cache
    def attempt(first: int, last: int, candidates: tuple[int, ...]):
        clip = clip_of(first, last)
        best = _fit(audio, rate, clip, prompts, candidates)
        if best is None:
            return None
        utt = _aligned(audio, rate, clip, prompts[best[0]], f"{source} at {clip[0]:.1f} s")
        return None if utt is None else (best[0], best[1], clip, utt, last)

    while i < len(spans):
        hit = None
        for candidates in (around(expected), tuple(range(n))):
            # the stretch alone; else, when the next stretch alone fits, this one was a false start;
            # else the stretch joined with the next ones (a sentence with long pauses inside)
            hit = attempt(i, i, candidates)
            if hit is not None:
                break
            if i + 1 < len(spans) and attempt(i + 1, i + 1, candidates) is not None:
                break
            last = i
            while hit is None and last + 1 < len(spans) and spans[last + 1][0] - spans[last][1] <= MAX_JOIN:
                last += 1
                if last - i > 2:
                    break
                hit = attempt(i, last, candidates)
            if hit is not None:
                break
        if hit is None:
            unmatched.append(spans[i])
            i += 1
            continue
        k, score, clip, utt, last = hit
        new = Found(prompts[k], (spans[i][0], spans[last][1]), clip, utt, score)
        old = next((f for f in found if f.prompt == prompts[k]), None)
        if old is None or score >= old.score:
            if old is not None:
                replaced.append(old)
                found.remove(old)
            found.append(new)
        else:
            replaced.append(new)
        expected = max(expected, k + 1)
        i = last + 1
    return Search(found, unmatched, replaced, expected)
