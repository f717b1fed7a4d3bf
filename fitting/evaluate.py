"""Held-out evaluation: the fitted model against default parameters, linear interpolation and the
nearest viseme, per PC and in pixels at the 22 points, and the lip opening's correlation.

Figures are computed on the *speech frames* of each sentence (from the start of its first spoken
phone to the end of its last, tracked frames only): in the silences around a sentence every model
shows the silence viseme, and counting those frames would flatter all of them alike.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from fitting import model as _model
from fitting.context import apply_context, fitted_blend
from fitting.data import Batch, Sentence, make_batch
from fitting.units import apply_units, occurrences
from jaxtalk import coarticulation, features
from jaxtalk import phones as _phones

ROWS = (
    "fitted, context, units, articulation restored",
    "fitted, context, units",
    "fitted, context, articulation restored",
    "fitted, context",
    "fitted",
    "fitted, articulation restored",
    "fitted dominance, static targets",
    "default",
    "linear",
    "linear, fitted targets",
    "nearest",
)


@dataclasses.dataclass(frozen=True)
class Row:
    """One model's figures on the held-out sentences."""

    name: str
    rmse_pc: np.ndarray  # (k,) RMSE per PC, in PC units (pixels along the component)
    rmse_px: float  # RMS over frames of the RMS distance over the 22 points, pixels
    gap_correlation: float  # Pearson correlation of the inner-lip gap with the recording's
    gap_rmse_px: float
    gain: float  # articulation gain: std of the inner-lip gap / the recording's
    mean_opening: float  # mean inner-lip gap / the recording's


@dataclasses.dataclass(frozen=True)
class Evaluation:
    rows: tuple[Row, ...]
    n_sentences: int
    n_frames: int
    floor_px: float  # the shape model's own error: tracked points vs their projection

    def row(self, name: str) -> Row:
        return next(r for r in self.rows if r.name == name)

    def table(self) -> str:
        """A plain-text table (Markdown)."""
        k = len(self.rows[0].rmse_pc)
        shown = min(k, 4)
        head = ["model", "px RMSE", "× linear", "gap r", "gap RMSE px", "gain", "mean opening",
                *[f"PC{p}" for p in range(shown)]]  # fmt: skip
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lin = self.row("linear").rmse_px
        for r in self.rows:
            cells = [r.name, f"{r.rmse_px:.2f}", f"{r.rmse_px / lin:.2f}", f"{r.gap_correlation:.3f}",
                     f"{r.gap_rmse_px:.2f}", f"{r.gain:.2f}", f"{r.mean_opening:.2f}",
                     *[f"{v:.2f}" for v in r.rmse_pc[:shown]]]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        lines.append(
            f"\n{self.n_sentences} held-out sentences, {self.n_frames} speech frames; the shape model's own "
            f"error (tracked points vs their projection on its {k} PCs) is {self.floor_px:.2f} px."
        )
        return "\n".join(lines)


def speech_mask(sentences: Sequence[Sentence], batch: Batch) -> np.ndarray:
    """(N, T) True on tracked frames between the first and the last spoken (non-silence) phone."""
    mask = np.zeros(np.shape(batch.mask), bool)
    for i, s in enumerate(sentences):
        spoken = [j for j, p in enumerate(s.phones) if p != _phones.SILENCE]
        if not spoken:
            continue
        a, b = s.start[spoken[0]], s.end[spoken[-1]]
        mask[i, : len(s.times)] = (s.times >= a) & (s.times <= b) & s.tracked
    return mask


def predictions(fit, batch: Batch, articulation=None, *, context=None, sentences=None,
                plain_articulation=None, units=None,
                units_articulation=None) -> dict[str, np.ndarray]:  # fmt: skip
    """(N, T, k) trajectories of the models of `ROWS`: the rows with a context correction where
    `context` (a `jaxtalk.coarticulation.Context`, with the batch's `sentences`) is given, and
    those restoring the articulation where `articulation` (a `jaxtalk.coarticulation.Articulation`
    of the model it follows: the corrected one where there is a context) is given;
    `plain_articulation`: the one measured on the uncorrected blend, for its own row; `units` (a
    `jaxtalk.coarticulation.Units`, with a `context`): the rows of the corrected blend drawn
    toward them, restored with `units_articulation`."""
    static = jnp.asarray(fit.static_targets)
    fitted_t = jnp.asarray(fit.targets)
    k = static.shape[1]
    default = coarticulation.default_params(len(_phones.VISEMES), k, dtype=static.dtype)
    fitted = np.asarray(_model.predict(fit.params, fitted_t, batch))
    extra, restored = {}, {}
    plain = articulation if context is None else plain_articulation
    if context is not None:
        corrected = apply_context(context, sentences, fitted)
        if units is not None:
            drawn = apply_units(units, sentences, corrected)
            if units_articulation is not None:
                extra["fitted, context, units, articulation restored"] = units_articulation.apply(
                    drawn, posture=False
                )
            extra["fitted, context, units"] = drawn
        if articulation is not None:
            extra["fitted, context, articulation restored"] = articulation.apply(corrected, posture=False)
        extra["fitted, context"] = corrected
    if plain is not None:
        restored["fitted, articulation restored"] = plain.apply(fitted, posture=False)
    return {
        **extra,
        "fitted": fitted,
        **restored,
        "fitted dominance, static targets": np.asarray(_model.predict(fit.params, static, batch)),
        "default": np.asarray(_model.predict(default, static, batch)),
        "linear": np.asarray(_model.baseline("linear", static, batch)),
        "linear, fitted targets": np.asarray(_model.baseline("linear", fitted_t, batch)),
        "nearest": np.asarray(_model.baseline("step", static, batch)),
    }


def articulation(fit, sentences: Sequence[Sentence], head, *, rest_offset: bool = True, context=None,
                 units=None):  # fmt: skip
    """The `jaxtalk.coarticulation.Articulation` of a fit, measured on the speech frames of
    `sentences` (its training tracks): one gain for the whole movement, the one that gives the
    fitted inner-lip opening the spread of the tracks' (and the tracks' mean), and the mean of the
    rest offsets the fit removed from those tracks (the speaking posture). With `context` (a
    `jaxtalk.coarticulation.Context`), of the blend that it corrects, as the renderer shows it;
    with `units` too (`jaxtalk.coarticulation.Units` made of these `sentences`, `fitting.units`),
    of the blend drawn toward them, each sentence toward units without its own occurrences (as
    the units draw a sentence they were not made from)."""
    model = head.shape_model
    batch, fitted = fitted_blend(fit, sentences, head, rest_offset=rest_offset)
    mask = speech_mask(sentences, batch)
    observed = np.asarray(batch.observed)
    if context is not None:
        fitted = apply_context(context, sentences, fitted)
    if units is not None:
        occ = occurrences(sentences, observed, units.means.shape[1])
        fitted = apply_units(units, sentences, fitted, occ=occ)
    comps, mean = np.asarray(model.components), np.asarray(model.mean)

    def opening(pcs):
        return features.inner_gap((pcs @ comps + mean).reshape(len(pcs), model.n_points, 2))

    art = coarticulation.Articulation.measure(fitted[mask], observed[mask], opening)
    offsets = np.asarray(batch.offset)  # (N, k), zero without rest_offset
    frames = mask.sum(axis=1)
    posture = (offsets * frames[:, None]).sum(axis=0) / max(int(frames.sum()), 1)
    return dataclasses.replace(art, posture=posture)


def evaluate(fit, sentences: Sequence[Sentence], head, *, rest_offset: bool = True,
             articulation=None, context=None, plain_articulation=None, units=None,
             units_articulation=None) -> Evaluation:  # fmt: skip
    """Figures of every model of `ROWS` on `sentences` (held out from the fit).

    **Arguments:**

    - `fit`: a `fitting.Fit`.
    - `sentences`: the held-out tracks.
    - `head`: the head the fit was made for.
    - `rest_offset`: remove each sentence's rest-pose offset as the fit did (`make_batch`).
    - `articulation`: the fit's `Articulation` (`articulation`), for the row that restores it.
    - `context`: the fit's `Context` correction (`fitting.context.fit_context`), for its rows;
      `articulation` is then the one measured with it, and `plain_articulation` the one without.
    - `units`: the fit's `Units` (`fitting.units.fit_units`), for the rows that add them to the
      corrected blend, `units_articulation` the articulation measured with them.
    """
    model = head.shape_model
    batch = make_batch(sentences, model, rest=head.shape(_phones.SILENCE) if rest_offset else None)
    mask = speech_mask(sentences, batch)
    observed = np.asarray(batch.observed)
    # the tracked points in the same (offset-removed) frame as the PCs, for the pixel figures
    offsets = np.asarray(batch.offset)
    comps = np.asarray(model.components)
    mean = np.asarray(model.mean)
    n_points = model.n_points
    tracked = np.zeros((*mask.shape, n_points, 2))
    for i, s in enumerate(sentences):
        pts = s.points.reshape(len(s.times), -1) - offsets[i] @ comps
        tracked[i, : len(s.times)] = pts.reshape(-1, n_points, 2)
    tracked_m = tracked[mask]
    proj = (observed[mask] @ comps + mean).reshape(-1, n_points, 2)
    floor = float(np.sqrt(np.mean(np.sum((proj - tracked_m) ** 2, axis=-1))))
    gap_real = features.inner_gap(tracked_m)
    rows = []
    preds = predictions(fit, batch, articulation, context=context, sentences=sentences,
                        plain_articulation=plain_articulation, units=units,
                        units_articulation=units_articulation)  # fmt: skip
    for name, pred in preds.items():
        pcs = pred[mask]
        err = pcs - observed[mask]
        pts = (pcs @ comps + mean).reshape(-1, n_points, 2)
        px = float(np.sqrt(np.mean(np.sum((pts - tracked_m) ** 2, axis=-1))))
        gap = features.inner_gap(pts)
        rows.append(
            Row(
                name,
                np.sqrt(np.mean(err**2, axis=0)),
                px,
                float(np.corrcoef(gap, gap_real)[0, 1]),
                float(np.sqrt(np.mean((gap - gap_real) ** 2))),
                float(np.std(gap) / np.std(gap_real)),
                float(np.mean(gap) / np.mean(gap_real)),
            )
        )
    return Evaluation(tuple(rows), len(sentences), int(mask.sum()), floor)
