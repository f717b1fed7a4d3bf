"""How much does a held-out figure depend on which sentences are held out? Cross-validation.

`python -m fitting` and `benchmarks/fidelity.py` measure on one split: the 32 sentences of GRID
s1 that the shipped parameters were not fitted on. This script splits the tracks into `--folds`
disjoint folds (by sentence, shuffled with `--seed` as `fitting.split` shuffles), fits the whole
pipeline on all folds but one (the dominance functions and targets, the phone-context correction,
the triphone units, the restored articulation: what `python -m fitting` fits, with the settings
of `configs/fit.toml`) and renders the held-out fold with `jaxtalk.render.plan`, as the renderer
shows it. Each sentence is held out once. On the speech frames (the tracked frames from the first
spoken phone's start to the last's end, as `benchmarks/fidelity.py` counts them) and against the
tracked points as they are (no offset removed), it prints for each fold and for all sentences
pooled: the RMS distance of the 22 points in pixels (per frame, averaged over frames), the
inner-lip opening's correlation, the articulation gain (the standard deviation of the rendered
opening over the speaker's) and the mean-opening ratio.

    python benchmarks/fit_folds.py --tracks TRACKS/ [--folds 5] [--seed 0] [--head HEAD] [--config FILE]
        [--against OTHER_TRACKS/]

``--against`` scores the same held-out renderings against another tracker's tracks of the same
sentences too (for example dlib's, when TRACKS are refined ones: ``capture build --refine``), on
the frames both tracked, so that a gain is not only the fit agreeing with its own tracker.

TRACKS from ``python -m jaxtalk.capture build --grid ../shared/data/grid_s1 --out H --tracks TRACKS``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from fitting.__main__ import (  # noqa: E402
    context_options,
    fit_corrections,
    params_file,
    read_config,
    solver_options,
    unit_options,
)
from fitting.data import load_tracks, make_batch  # noqa: E402
from fitting.solve import fit_coarticulation  # noqa: E402
from jaxtalk import features, render  # noqa: E402
from jaxtalk import phones as P  # noqa: E402
from jaxtalk.coarticulation import FittedParams  # noqa: E402
from jaxtalk.head import Head, load_default  # noqa: E402
from jaxtalk.speech import Interval, Utterance  # noqa: E402


def folds_of(sentences, n_folds: int, seed: int) -> list[list]:
    """`n_folds` disjoint lists of `sentences`, shuffled reproducibly for `seed`."""
    order = sorted(range(len(sentences)), key=lambda i: sentences[i].name)
    order = [order[i] for i in np.random.default_rng(seed).permutation(len(order))]
    return [[sentences[i] for i in sorted(order[k::n_folds])] for k in range(n_folds)]


def fit_pipeline(train, head, config: str | None = None) -> FittedParams:
    """What `python -m fitting` fits on `train`, with the settings of `config` (configs/fit.toml
    by default)."""
    cfg = read_config(config)
    options, priors = solver_options(cfg)
    rest_offset = bool(cfg.get("rest_offset", True))
    rest = head.shape(P.SILENCE) if rest_offset else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = fit_coarticulation(
            make_batch(train, head.shape_model, rest=rest), head, priors=priors, options=options
        )
    corrections = fit_corrections(fit, train, head, context_options(cfg, False), unit_options(cfg, False),
                                  rest_offset=rest_offset)  # fmt: skip
    return params_file(fit, head, priors, {"fitted_on": [s.name for s in train]}, corrections)


def rendered_points(sentence, head, fps: float) -> np.ndarray:
    """(T, 22, 2) the lip points the renderer shows for `sentence`'s phones (its own timing)."""
    phones = tuple(
        Interval(p, float(a), float(b))
        for p, a, b in zip(sentence.phones, sentence.start, sentence.end, strict=True)
    )
    rate = 16000
    # silent audio as long as the phones (the plan needs only the timing)
    utt = Utterance(np.zeros(round(phones[-1].end * rate), np.float32), rate, phones)
    return render.plan(utt, head, fps=fps).targets


def speech_frames(sentence) -> np.ndarray:
    spoken = [i for i, p in enumerate(sentence.phones) if p != P.SILENCE]
    t = sentence.times
    return (t >= sentence.start[spoken[0]]) & (t <= sentence.end[spoken[-1]]) & sentence.tracked


def scores(pairs) -> dict:
    shown = np.concatenate([s for s, _ in pairs])
    real = np.concatenate([r for _, r in pairs])
    gap, gap_real = features.inner_gap(shown), features.inner_gap(real)
    return {
        "frames": len(shown),
        # each frame's RMS distance over its 22 points, averaged over frames (as fidelity.py)
        "rmse": float(np.mean(np.sqrt(np.mean(np.sum((shown - real) ** 2, axis=-1), axis=-1)))),
        "r": float(np.corrcoef(gap, gap_real)[0, 1]),
        "gain": float(gap.std() / gap_real.std()),
        "mean": float(gap.mean() / gap_real.mean()),
    }


def row(name: str, n: int, f: dict) -> str:
    return (f"| {name} | {n} | {f['frames']} | {f['rmse']:.2f} | {f['r']:.3f} | {f['gain']:.2f} "
            f"| {f['mean']:.2f} |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", type=Path, required=True)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--head", type=Path, help="a head folder (default: the shipped head)")
    ap.add_argument("--config", help="the fit's settings (default: configs/fit.toml)")
    ap.add_argument(
        "--against", type=Path, help="another tracker's tracks of the same sentences to score against"
    )
    args = ap.parse_args()
    if args.folds < 2:
        ap.error(f"--folds: expected at least 2, got {args.folds}")
    head = Head.load(args.head, fitted=False) if args.head else load_default(fitted=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sentences = load_tracks(args.tracks, n_points=head.shape_model.n_points)
        other = (
            {s.name: s for s in load_tracks(args.against, n_points=head.shape_model.n_points)}
            if args.against
            else {}
        )
    lacking = sorted({s.name for s in sentences} - set(other)) if args.against else []
    if lacking:
        ap.error(
            f"--against: {args.against} lacks tracks of {', '.join(lacking[:3])} and {len(lacking)} in all"
        )
    fps = 1.0 / float(np.median(np.diff(sentences[0].times)))
    folds = folds_of(sentences, args.folds, args.seed)
    t0 = time.perf_counter()
    print(
        f"{len(sentences)} sentences in {args.folds} folds (seed {args.seed}); held out one fold at a time\n"
    )
    print("| held out | sentences | speech frames | RMSE px | opening r | gain | mean opening |")
    print("|---|---|---|---|---|---|---|")
    every, every_other = [], []
    for k, test in enumerate(folds):
        train = [s for j, f in enumerate(folds) if j != k for s in f]
        fitted = dataclasses.replace(head, fitted=fit_pipeline(train, head, args.config))
        pairs = []
        for s in test:
            use = speech_frames(s)
            shown = rendered_points(s, fitted, fps)[: len(s.times)]
            n = len(shown)
            pairs.append((shown[use[:n]], s.points[:n][use[:n]]))
            if other:
                o = other[s.name]
                m = min(n, len(o.times))
                both = use[:m] & o.tracked[:m]
                every_other.append((shown[:m][both], o.points[:m][both]))
        every += pairs
        print(row(f"fold {k + 1}", len(test), scores(pairs)))
    print(row("**all, pooled**", len(sentences), scores(every)))
    if other:
        print(row(f"all, against {args.against.name}", len(sentences), scores(every_other)))
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
