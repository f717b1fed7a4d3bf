"""Forced-alignment accuracy on GRID s1: ``python benchmarks/aligner.py [--limit N]``.

Aligns every sentence of ``../shared/data/grid_s1`` (audio from the .mpg, transcript from the
corpus grammar) with jaxtalk's pocketsphinx aligner and compares the word boundaries (starts and
ends) with the corpus' own .align files. The corpus README warns that a few official alignments
are off by several hundred ms at the first word; such boundaries are reported apart, not dropped:
the speech onset is measured from the audio itself (the first 10 ms step where the 30 ms energy
rises 15 dB above the leading silence) and a first-word start that disagrees with ours by more
than 150 ms is judged against it: the official start is *suspect* when it is over 150 ms from the
onset while ours is within 100 ms of it; the other way round, it counts as an aligner error.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from jaxtalk.speech import aligner, alignment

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--limit", type=int, default=None)
    args = parser.parse_args()
    videos = sorted((args.data / "video").glob("*.mpg"))[: args.limit]
    if not videos:
        sys.exit(f"no GRID videos under {args.data}")
    errors, every, first_starts, suspects, failures, aligner_errors = [], [], [], [], [], []
    t0 = time.perf_counter()
    for video in videos:
        ref = alignment.read_grid_align(args.data / "align" / f"{video.stem}.align")
        try:
            utt = aligner.align_file(video, alignment.grid_transcript(video.stem))
        except ValueError as err:
            failures.append((video.stem, str(err)))
            continue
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
