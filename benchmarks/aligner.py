"""Forced-alignment accuracy on GRID s1: ``python benchmarks/aligner.py [--limit N]``.

Aligns every sentence of ``../shared/data/grid_s1`` (audio from the .mpg, transcript from the
corpus grammar) with jaxtalk's pocketsphinx aligner and compares the word boundaries (starts and
ends) with the corpus' own .align files. The corpus README warns that a few official alignments
are off by several hundred ms at the first word; such boundaries are reported apart, not dropped:
the speech onset is measured from the audio itself (the first 10 ms step where the 30 ms energy
rises 15 dB above the leading silence) and a first-word start that disagrees with ours by more
than 150 ms is judged against it: the official start is *suspect* when it is over 150 ms from the
onset while ours is within 100 ms of it; the other way round, it counts as an aligner error.

``--espeak`` measures the phones instead, on speech whose phone boundaries are known: espeak-ng
says 20 Harvard sentences (IEEE 1969, phonetically balanced) in several voices and rates, its
phone events give the true boundaries, and the aligner gets only the audio and the text. Phones
are paired by label along the two sequences (espeak-ng's pronunciations and CMUdict's differ in
places), and each paired boundary's error is reported, for all phones and for the stops, for the
aligner as shipped and for pocketsphinx alone (without the closure and release-burst rules of
`jaxtalk.speech.forced`); also how many sentences needed wider beams.
"""

from __future__ import annotations

import argparse
import difflib
import sys
import time
from pathlib import Path

import numpy as np

from jaxtalk.speech import files, forced

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "grid_s1"


def energy_db(audio, rate, t, width=0.03):
    a, b = int(max(t - width / 2, 0) * rate), int((t + width / 2) * rate)
    seg = audio[a:b]
    return 10 * np.log10(np.mean(seg**2) + 1e-12) if seg.size else -120.0


def speech_onset(audio, rate):
    floor = energy_db(audio, rate, 0.075, 0.15)
    for k in range(10, int(len(audio) / rate * 100) - 3):
        if energy_db(audio, rate, k / 100) > floor + 15:
            return k / 100
    return None


HARVARD = (
    "The birch canoe slid on the smooth planks.",
    "Glue the sheet to the dark blue background.",
    "It's easy to tell the depth of a well.",
    "These days a chicken leg is a rare dish.",
    "Rice is often served in round bowls.",
    "The juice of lemons makes fine punch.",
    "The box was thrown beside the parked truck.",
    "The hogs were fed chopped corn and garbage.",
    "Four hours of steady work faced us.",
    "A large size in stockings is hard to sell.",
    "The boy was there when the sun rose.",
    "A rod is used to catch pink salmon.",
    "The source of the huge river is the clear spring.",
    "Kick the ball straight and follow through.",
    "Help the woman get back to her feet.",
    "A pot of tea helps to pass the evening.",
    "Smoky fires lack flame and heat.",
    "The soft cushion broke the man's fall.",
    "The salt breeze came across from the sea.",
    "The girl at the booth sold fifty bonds.",
)
VOICES = (("en-us", 175), ("en-us", 140), ("en-us", 220), ("en", 175), ("en-us+f3", 175))
STOPS = {"B", "P", "T", "D", "K", "G"}


def paired_errors(truth, found) -> tuple[list[float], list[float]]:
    """Signed start-time errors (found − true) of the phones paired by label, all and stops; and
    the end-time errors of the stops (where the release sits)."""
    a, b = [p.label for p in truth], [p.label for p in found]
    starts, stop_ends = [], []
    for block in difflib.SequenceMatcher(a=a, b=b, autojunk=False).get_matching_blocks():
        for k in range(block.size):
            t, f = truth[block.a + k], found[block.b + k]
            if t.label == "SIL":
                continue
            starts.append((f.start - t.start, t.label in STOPS))
            if t.label in STOPS:
                stop_ends.append(f.end - t.end)
    return starts, stop_ends


def summary(label: str, starts, stop_ends) -> None:
    every = np.array([abs(e) for e, _ in starts]) * 1000
    stops = np.array([abs(e) for e, s in starts if s]) * 1000
    ends = np.abs(np.array(stop_ends)) * 1000
    print(
        f"  {label:24s} {len(every):5d} phones: median {np.median(every):4.0f} ms, within 20 ms "
        f"{np.mean(every <= 20) * 100:3.0f} %, 40 ms {np.mean(every <= 40) * 100:3.0f} % | stops "
        f"({len(stops)}) start median {np.median(stops):3.0f} ms, end median {np.median(ends):3.0f} ms, "
        f"end within 20 ms {np.mean(ends <= 20) * 100:3.0f} %"
    )


def judged(audio, rate, transcript, **options) -> tuple[str, object]:
    """("error" | "warning" | "silent", the utterance or None) for one alignment."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            utt = forced.align(audio, rate, transcript, **options)
        except ValueError:
            return "error", None
    misfit = any("may not fit" in str(w.message) for w in caught)
    return ("warning" if misfit else "silent"), utt


def verdicts(label: str, kinds: list[str]) -> None:
    n = len(kinds)
    shares = ", ".join(
        f"{k} {kinds.count(k)} ({kinds.count(k) / n * 100:.0f} %)" for k in ("error", "warning", "silent")
    )
    print(f"  {label}: {shares}")


def espeak_benchmark() -> None:
    from jaxtalk import speech

    shipped, alone = ([], []), ([], [])
    retried, failed, n = [], [], 0
    right, wrong = [], []
    t0 = time.perf_counter()
    for voice, rate in VOICES:
        for text in HARVARD:
            n += 1
            utt = speech.say_text(text, voice=voice, rate=rate)
            kind, found = judged(utt.audio, utt.sample_rate, text)
            right.append(kind)
            wrong.append(
                judged(utt.audio, utt.sample_rate, HARVARD[(HARVARD.index(text) + 5) % len(HARVARD)])[0]
            )
            if found is None:
                failed.append((voice, rate, text))
                continue
            if judged(utt.audio, utt.sample_rate, text, beams=(None,))[1] is None:
                retried.append((voice, rate, text))
            for acc, res in zip(shipped, paired_errors(utt.phones, found.phones), strict=True):
                acc.extend(res)
            raw = forced.align(utt.audio, utt.sample_rate, text, refine=False)
            for acc, res in zip(alone, paired_errors(utt.phones, raw.phones), strict=True):
                acc.extend(res)
    wall = time.perf_counter() - t0
    voices = ", ".join(f"{v} at {r} wpm" for v, r in VOICES)
    print(f"espeak-ng speech, {n} sentences ({len(HARVARD)} Harvard sentences × {voices}), {wall:.0f} s")
    print(f"  aligned {n - len(failed)}, failed {len(failed)}; needed wider beams: {len(retried)}")
    verdicts("the right transcript", right)
    verdicts("another sentence's transcript", wrong)
    summary("jaxtalk aligner", *shipped)
    summary("pocketsphinx alone", *alone)
    for voice, rate, text in retried:
        print(f"  needed a wider beam than pocketsphinx's default: {voice} {rate} wpm {text!r}")
    for voice, rate, text in failed:
        print(f"  failed: {voice} {rate} wpm {text!r}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--espeak", action="store_true", help="phone boundaries on espeak-ng speech instead")
    args = parser.parse_args()
    if args.espeak:
        espeak_benchmark()
        return
    videos = sorted((args.data / "video").glob("*.mpg"))[: args.limit]
    if not videos:
        sys.exit(f"no GRID videos under {args.data}")
    errors, every, first_starts, suspects, failures, aligner_errors = [], [], [], [], [], []
    wrong = []
    t0 = time.perf_counter()
    for k, video in enumerate(videos):
        ref = files.read_grid_align(args.data / "align" / f"{video.stem}.align")
        try:
            utt = forced.align_file(video, files.grid_transcript(video.stem))
        except ValueError as err:
            failures.append((video.stem, str(err)))
            continue
        other = videos[(k + 7) % len(videos)].stem
        if files.grid_transcript(other) != files.grid_transcript(video.stem):
            t_wrong = time.perf_counter()
            wrong.append(judged(utt.audio, utt.sample_rate, files.grid_transcript(other))[0])
            t0 += time.perf_counter() - t_wrong  # the timing is of the right transcripts' alignments
        ours = list(utt.words)
        if [w.label for w in ours] != [w.label for w in ref]:
            failures.append((video.stem, f"word mismatch {[w.label for w in ours]}"))
            continue
        onset = speech_onset(utt.audio, utt.sample_rate)
        for i, (a, b) in enumerate(zip(ours, ref, strict=True)):
            start_err, end_err = abs(a.start - b.start), abs(a.end - b.end)
            every.extend([start_err, end_err])
            if i == 0:
                first_starts.append(start_err)
                if start_err > 0.15 and onset is not None:
                    if abs(b.start - onset) > 0.15 and abs(a.start - onset) <= 0.10:
                        suspects.append((video.stem, b.start, a.start, onset))
                        errors.append(end_err)
                        continue
                    aligner_errors.append((video.stem, b.start, a.start, onset))
            errors.extend([start_err, end_err])
    wall = time.perf_counter() - t0
    ms = np.array(errors) * 1000
    print(
        f"{len(videos)} sentences, {len(failures)} failed, {wall:.1f} s "
        f"({wall / len(videos):.2f} s per sentence)"
    )
    print(
        f"word boundaries compared: {len(ms)} (suspect official first-word starts set apart: {len(suspects)})"
    )
    print(
        f"median absolute word-boundary error: {np.median(ms):.1f} ms; mean {ms.mean():.1f} ms; "
        f"90th percentile {np.percentile(ms, 90):.1f} ms; within 50 ms: {np.mean(ms <= 50) * 100:.1f} %"
    )
    print(f"median over every boundary, nothing set apart: {np.median(np.array(every) * 1000):.1f} ms")
    verdicts("another sentence's transcript (7 on)", wrong)
    fs = np.array(first_starts) * 1000
    print(f"first-word starts, all: median {np.median(fs):.1f} ms, {np.sum(fs > 150)} over 150 ms")
    for stem, official, ours, onset in suspects:
        print(
            f"  suspect official start {stem}: corpus {official:.3f} s, aligner {ours:.3f} s, "
            f"onset {onset:.2f} s"
        )
    print(f"first-word starts over 150 ms off where the official one is not suspect: {len(aligner_errors)}")
    for stem, official, ours, onset in aligner_errors:
        print(f"  {stem}: corpus {official:.3f} s, aligner {ours:.3f} s, onset {onset:.2f} s")
    for stem, why in failures:
        print(f"  failed {stem}: {why}")


if __name__ == "__main__":
    main()
