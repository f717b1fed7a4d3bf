"""How far could any per-sentence correction take the shipped fit? Oracle ceilings, held out.

The fit's residual on GRID s1 is mostly a posture that differs from sentence to sentence (issue 6's
targets: ≤ 0.6× linear interpolation's RMSE, lip-opening correlation ≥ 0.85). This script takes
the shipped fitted parameters and the held-out sentences they were not fitted on, and corrects
each sentence with what only the recording can tell (an oracle), to bound what a posture or
amplitude model could reach:

- *offset*: the sentence's mean residual during speech removed, per PC (a perfect posture
  estimate);
- *offset + gain* (lip opening only): the predicted inner-lip gap mapped onto the real one by the
  best line per sentence (a perfect posture and articulation-strength estimate).

Figures on the speech frames, as `python -m fitting` reports them: RMSE of the 22 points in
pixels, its ratio to linear interpolation, and the correlation of the inner-lip gap.

    python benchmarks/fit_ceiling.py --tracks TRACKS/ [--head HEAD]

TRACKS from ``python -m jaxtalk.capture build --grid ../shared/data/grid_s1 --out H --tracks TRACKS``.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fitting import model as M  # noqa: E402
from fitting.context import apply_context  # noqa: E402
from fitting.data import load_tracks, make_batch  # noqa: E402
from fitting.evaluate import speech_mask  # noqa: E402
from fitting.units import apply_units  # noqa: E402
from jaxtalk import features  # noqa: E402
from jaxtalk import phones as P  # noqa: E402
from jaxtalk.head import Head, load_default  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", type=Path, required=True)
    ap.add_argument("--head", type=Path, help="a head folder with fitted parameters (default: shipped)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    head = Head.load(args.head) if args.head else load_default()
    if head.fitted is None:
        ap.error(f"--head: {args.head} has no fitted parameters (coarticulation.npz)")
    held = set(head.fitted.info["held_out"])
    test = [s for s in load_tracks(args.tracks, n_points=22) if s.name in held]
    model = head.shape_model
    batch = make_batch(test, model, rest=head.shape(P.SILENCE))
    params = jax.tree_util.tree_map(jnp.asarray, head.fitted.params)
    static = np.asarray(model.project(head.stack_points().reshape(len(P.VISEMES), -1)))
    blend = np.asarray(M.predict(params, jnp.asarray(head.fitted.targets), batch))
    # what the renderer shows before it restores the articulation: the blend with its phone-context
    # correction, where the parameters have one
    context = head.fitted.context
    fitted = blend if context is None else apply_context(context, test, blend)
    if head.fitted.units is not None:  # and the triphone units it draws on
        fitted = apply_units(head.fitted.units, test, fitted)
    linear = np.asarray(M.baseline("linear", jnp.asarray(static), batch))
    observed = np.asarray(batch.observed)
    mask = speech_mask(test, batch)

    def points(pcs):
        return np.asarray(model.reconstruct(jnp.asarray(pcs)))

    def rmse_px(pred):
        d = points(np.concatenate([pred[i][mask[i]] for i in range(len(test))]))
        r = points(np.concatenate([observed[i][mask[i]] for i in range(len(test))]))
        return float(np.sqrt(np.mean(np.sum((d - r) ** 2, axis=-1))))

    def gaps(pred):
        return [features.inner_gap(points(pred[i][mask[i]])) for i in range(len(test))]

    def pooled_r(pred_gaps, real_gaps):
        return float(np.corrcoef(np.concatenate(pred_gaps), np.concatenate(real_gaps))[0, 1])

    offset = fitted.copy()
    for i in range(len(test)):
        offset[i] += (observed[i][mask[i]] - fitted[i][mask[i]]).mean(axis=0)
    real = gaps(observed)
    gained = []
    for g, r in zip(gaps(fitted), real, strict=True):
        a = np.c_[np.ones_like(g), g]
        gained.append(a @ np.linalg.lstsq(a, r, rcond=None)[0])
    base = rmse_px(linear)
    print(f"{len(test)} held-out sentences, {int(mask.sum())} speech frames, head {head.name!r}")
    print("(the real points are the tracks projected on the shape model, as the fit sees them)")
    print("| model | RMSE px | × linear | lip-opening r |")
    print("|---|---|---|---|")
    print(f"| linear interpolation | {base:.2f} | 1.00 | {pooled_r(gaps(linear), real):.3f} |")
    models = [("fitted dominance", blend)] if context is not None else []
    models += [("fitted (shipped)", fitted), ("fitted + oracle offset", offset)]
    for name, pred in models:
        e = rmse_px(pred)
        print(f"| {name} | {e:.2f} | {e / base:.2f} | {pooled_r(gaps(pred), real):.3f} |")
    print(f"| fitted + oracle offset and gain (gap only) | – | – | {pooled_r(gained, real):.3f} |")
    within = np.mean([np.corrcoef(g, r)[0, 1] for g, r in zip(gaps(fitted), real, strict=True)])
    print(f"\nmean correlation within a sentence (no posture in it): {within:.3f}")


if __name__ == "__main__":
    main()
