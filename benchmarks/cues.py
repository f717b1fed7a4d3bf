"""Mouth cues against the tracked lips: which drives Rhubarb's shapes better on GRID s1, the phone
labels or the coarticulated lip shapes?

For each sentence held out from the shipped fit (its list is in the fitted parameters' ``info``),
with its own GRID alignment: make the cues from the phone labels (`jaxtalk.cues.from_phones`) and
from the coarticulated shapes (`jaxtalk.render.mouth_cues`); give every cue the inner-lip opening of
its reference shape (`jaxtalk.cues.references` of the head's samples: the same for both),
and compare that opening, frame by frame over the speech frames (first spoken phone to last,
tracked), with the speaker's tracked opening: Pearson's r (pooled over all frames, and the mean
of the per-sentence r), the RMS difference, and how often a bilabial's lips are shown closed (a
cue A during the phone). The continuous coarticulated opening, before it is cut into cues, is
the first row, for scale.

    python benchmarks/cues.py --tracks TRACKS [--sentences 32] [--shapes GHX]

TRACKS: the track files of ``python -m jaxtalk.capture build --grid … --tracks TRACKS``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from jaxtalk import cues, features, render
from jaxtalk import phones as _phones
from jaxtalk.head import load_default
from jaxtalk.speech import Interval, Utterance

RATE = 16000


def utterance_of(track) -> Utterance:
    """The track's alignment as an Utterance (silent audio of the alignment's length: the cues and
    the plan need only the timing)."""
    phones = tuple(
        Interval(p, float(s), float(e)) for p, s, e in zip(track.phones, track.start, track.end, strict=True)
    )
    n = round(phones[-1].end * RATE)
    return Utterance(np.zeros(n, np.float32), RATE, phones, source=track.name)


def cue_at(cue_list, times) -> np.ndarray:
    starts = np.array([c.start for c in cue_list])
    i = np.clip(np.searchsorted(starts, times + 1e-9, side="right") - 1, 0, len(cue_list) - 1)
    return np.array([cue_list[k].value for k in i])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tracks", required=True, help="folder of track files (.npz) of GRID s1")
    ap.add_argument("--sentences", type=int, default=None, help="the first N held-out sentences")
    ap.add_argument("--shapes", default="GHX", help="extended shapes, as Rhubarb's --extendedShapes")
    args = ap.parse_args()

    from fitting.data import read_track

    head = load_default()
    names = head.fitted.info["held_out"][: args.sentences]
    table = cues.load_cue_map()
    vis = cues.sample_shapes(head)
    refs = cues.references(vis, cue_map=table, extended_shapes=args.shapes)
    if "X" in cues.check_extended(args.shapes):
        refs["X"] = vis[_phones.VISEME_INDEX[_phones.SILENCE]]
    opening = {k: float(features.inner_gap(v)) for k, v in refs.items()}

    rows = {
        "coarticulated shapes (continuous)": [],
        "cues from the phone labels": [],
        "cues from the lip shapes": [],
    }
    real_all, closed = [], {"cues from the phone labels": [0, 0], "cues from the lip shapes": [0, 0]}
    t0 = time.perf_counter()
    for name in names:
        path = Path(args.tracks) / f"{name}.npz"
        if not path.exists():
            print(f"skipped {name}: no track file {path}")
            continue
        track = read_track(path)
        utt = utterance_of(track)
        spoken = [p for p in utt.phones if p.label != _phones.SILENCE]
        if not spoken:
            continue
        keep = track.tracked & (track.times >= spoken[0].start) & (track.times <= spoken[-1].end)
        times = track.times[keep]
        real = features.inner_gap(track.points[keep])
        p = render.plan(utt, head, fps=100)
        k = np.clip(np.round(times * 100).astype(int), 0, len(p.targets) - 1)
        made = {
            "cues from the phone labels": cues.from_phones(
                utt.phones, utt.duration, cue_map=table, extended_shapes=args.shapes
            ),
            "cues from the lip shapes": render.mouth_cues(
                utt, head, cue_map=table, extended_shapes=args.shapes
            ),
        }
        rows["coarticulated shapes (continuous)"].append(features.inner_gap(p.targets[k]))
        for row, made_cues in made.items():
            shown = cue_at(made_cues, times)
            rows[row].append(np.array([opening[v] for v in shown]))
            for ph in spoken:
                if ph.label in ("B", "M", "P"):
                    inside = [c for c in made_cues if c.start < ph.end and c.end > ph.start]
                    closed[row][0] += any(c.value == "A" for c in inside)
                    closed[row][1] += 1
        real_all.append(real)
    elapsed = time.perf_counter() - t0

    real = np.concatenate(real_all)
    print(f"{len(real_all)} held-out sentences, {len(real)} speech frames, {elapsed:.1f} s")
    print(f"{'':38} {'r (pooled)':>10} {'r (mean)':>9} {'RMS px':>7} {'bilabials closed':>17}")
    for row, parts in rows.items():
        x = np.concatenate(parts)
        r = np.corrcoef(x, real)[0, 1]
        per = np.mean([np.corrcoef(a, b)[0, 1] for a, b in zip(parts, real_all, strict=True) if a.std() > 0])
        rms = np.sqrt(np.mean((x - real) ** 2))
        c = closed.get(row)
        shut = f"{c[0]}/{c[1]} ({100 * c[0] / max(c[1], 1):.0f} %)" if c else "—"
        print(f"{row:38} {r:10.3f} {per:9.3f} {rms:7.2f} {shut:>17}")


if __name__ == "__main__":
    main()
