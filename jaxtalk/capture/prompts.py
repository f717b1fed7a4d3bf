"""A reading script for recording a head: sentences that cover every viseme enough times.

``python -m jaxtalk.capture prompts [--minutes N] --out prompts.txt`` picks sentences from the list
shipped with the package (`SENTENCES`: written for jaxtalk, under its MIT licence) by greedy set
multicover: each step takes the sentence that fills most of what is still missing per second of
reading, until every phone of the inventory is said at least `need` times — more for the
bilabials and the open vowels, whose samples the renderer leans on most (a closed or wide mouth
shows every flaw of a warp). The builder keeps up to 8 samples a phone (``--samples``), so the
default asks for 5 of each phone and 8 of the bilabials (B, M, P) and the open vowels (AA, AE,
AH, AW, AY).

Reading time is estimated at `WORDS_PER_SECOND` plus `PAUSE` after each sentence: an even,
careful reading pace, as a speaker reads prompts for a recording.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path

from jaxtalk import phones as _phones

#: The shipped sentence list (one a line; ``#`` lines are comments).
SENTENCES = resources.files("jaxtalk") / "data" / "prompts" / "sentences.txt"
LICENCE = "MIT (the jaxtalk prompt sentences, written for the package)"
#: Each phone at least this often in a script by default ...
AT_LEAST = 5
#: ... and these more often: the bilabial closure and the open vowels.
MORE = {p: 8 for p in (*_phones.VISEME_CLASSES["bilabial"], *_phones.VISEME_CLASSES["open vowel"])}
#: Reading pace for the time estimate: words a second, and the pause after each sentence (s).
WORDS_PER_SECOND = 2.5
PAUSE = 1.0


@dataclasses.dataclass(frozen=True)
class Sentence:
    """One candidate sentence: its text, its phones (dictionary pronunciations) and its words."""

    text: str
    phones: Counter
    words: int

    @property
    def seconds(self) -> float:
        return self.words / WORDS_PER_SECOND + PAUSE


def sentence(text: str) -> Sentence:
    """The phones of `text` from the aligner's dictionary (CMUdict, else espeak-ng)."""
    from jaxtalk.speech.files import dictionary_phones
    from jaxtalk.speech.forced import normalise_transcript

    words = normalise_transcript(text)
    counts: Counter = Counter()
    for w in words:
        counts.update(p for p in dictionary_phones(w) if p != _phones.SILENCE)
    return Sentence(text, counts, len(words))


def read_sentences(path: str | Path | None = None) -> list[str]:
    """The sentences of a list file (default the shipped `SENTENCES`), one a line, ``#`` lines and
    blank lines skipped; duplicates are a `ValueError` naming the line."""
    from jaxtalk import _io

    text = SENTENCES.read_text() if path is None else _io.read_text(path, "sentence list")
    name = "the shipped sentence list" if path is None else str(path)
    out, seen = [], {}
    for no, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key = " ".join(line.lower().split())
        if key in seen:
            raise ValueError(f"{name}, line {no}: the sentence of line {seen[key]} again")
        seen[key] = no
        out.append(line)
    if not out:
        raise ValueError(f"{name}: no sentences")
    return out


def needs(at_least: int = AT_LEAST, more: Mapping[str, int] | None = None) -> dict[str, int]:
    """How often a script must say each spoken phone of the inventory."""
    more = MORE if more is None else more
    return {p: max(at_least, more.get(p, 0)) for p in _phones.VISEMES if p != _phones.SILENCE}


@dataclasses.dataclass(frozen=True)
class Script:
    """A chosen reading script: its sentences in reading order, what it asked for and says."""

    sentences: tuple[Sentence, ...]
    need: dict[str, int]

    @property
    def counts(self) -> Counter:
        total: Counter = Counter()
        for s in self.sentences:
            total.update(s.phones)
        return total

    @property
    def seconds(self) -> float:
        return sum(s.seconds for s in self.sentences)

    @property
    def short(self) -> dict[str, int]:
        """Phones said fewer times than asked: phone -> how many times."""
        c = self.counts
        return {p: c[p] for p, n in self.need.items() if c[p] < n}

    def text(self) -> str:
        """The script file: a header of ``#`` comments, then one sentence a line."""
        c = self.counts
        more = sorted({n for n in self.need.values()} - {min(self.need.values())})
        extra = "".join(
            f"; {', '.join(p for p, n in self.need.items() if n == k)} at least {k}" for k in more
        )
        lines = [
            f"# jaxtalk reading script: {len(self.sentences)} sentences, about "
            f"{self.seconds / 60:.1f} minutes read aloud.",
            "# Film it in one take: face the camera, read each line at an even pace and pause for a",
            "# breath after it. After a slip, pause and read the whole sentence again.",
            f"# Every phone at least {min(self.need.values())} times{extra}.",
            "# Phones said: " + " ".join(f"{p} {c[p]}" for p in self.need),
            f"# Sentences: {LICENCE}.",
        ]
        return "\n".join(lines + [s.text for s in self.sentences]) + "\n"


def _worth(s: Sentence, weight: Mapping[str, float]) -> float:
    return sum(k * weight.get(p, 0.0) for p, k in s.phones.items()) / s.seconds


def choose(sentences: Sequence[Sentence], need: Mapping[str, int], *, minutes: float | None = None) -> Script:
    """Greedy set multicover: the sentences, in the list's order, that say every phone at least
    `need[p]` times, each step taking the most still-missing phones per second of reading; then,
    with `minutes`, more sentences (those that add most to the rarest phones) until the script
    reads that long.

    A phone the list cannot supply enough of stays short (`Script.short`); a cover longer than
    `minutes` is a `ValueError` that says how long it is.
    """
    need = dict(need)
    left = dict(need)
    chosen: list[int] = []
    free = set(range(len(sentences)))

    def gain(i: int, want: Mapping[str, int]) -> float:
        s = sentences[i]
        return sum(min(s.phones[p], n) for p, n in want.items() if n > 0) / s.seconds

    while any(n > 0 for n in left.values()) and free:
        best = max(sorted(free), key=lambda i: gain(i, left))
        if gain(best, left) <= 0:
            break
        chosen.append(best)
        free.discard(best)
        for p in left:
            left[p] = max(0, left[p] - sentences[best].phones[p])
    seconds = sum(sentences[i].seconds for i in chosen)
    if minutes is not None:
        if seconds > minutes * 60:
            raise ValueError(
                f"--minutes: covering every phone as asked takes {seconds / 60:.1f} minutes of reading, "
                f"more than {minutes:g}; give --minutes {seconds / 60:.1f} or more, or a lower --at-least"
            )
        while free:
            have: Counter = Counter()
            for i in chosen:
                have.update(sentences[i].phones)
            # each phone weighed by how short of plenty it is: the rarest, against what was asked, first
            weight = {p: n / max(have[p], 1) for p, n in need.items()}
            fits = [i for i in sorted(free) if seconds + sentences[i].seconds <= minutes * 60]
            if not fits:
                break

            best = max(fits, key=lambda i, w=weight: _worth(sentences[i], w))
            chosen.append(best)
            free.discard(best)
            seconds += sentences[best].seconds
    return Script(tuple(sentences[i] for i in sorted(chosen)), need)
