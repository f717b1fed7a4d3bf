"""Fitting the phone-context correction of the blend (`jaxtalk.coarticulation.Context`).

The dominance fit leaves residuals that depend on the phones around each frame. Their linear
part is fitted here in closed form: ridge regression of the residual (tracked PCs minus the
fitted blend) on the visemes spoken at fixed offsets around the frame (one-hot) and on the
blend itself, over the training tracks' tracked frames, each weighted as the renderer applies
the correction (`jaxtalk.coarticulation.speech_weight`). The intercept is not shrunk.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from fitting import model as _model
from fitting.data import Sentence, make_batch
from jaxtalk import coarticulation
from jaxtalk import phones as _phones


@dataclasses.dataclass(frozen=True)
class ContextOptions:
    """The correction's window and shrinkage (``[context]`` in ``configs/fit.toml``).

    **Fields:** `reach`: offsets on each side of the frame (the window has 2·reach + 1); `step`:
    seconds between offsets; `ridge`: the ridge penalty (in frames: the weight of a squared
    coefficient against one frame's squared residual); `enabled`: False fits none.
    """

    reach: int = 6
    step: float = 0.04
    ridge: float = 30.0
    enabled: bool = True

    def __post_init__(self):
        whole = isinstance(self.reach, int) and not isinstance(self.reach, bool)
        for name, ok, want in (
            ("reach", whole and 0 <= self.reach <= 50, "an integer from 0 to 50"),
            ("step", isinstance(self.step, int | float) and 0 < self.step <= 1, "seconds in (0, 1]"),
            ("ridge", isinstance(self.ridge, int | float) and self.ridge >= 0, "a number ≥ 0"),
            ("enabled", isinstance(self.enabled, bool), "true or false"),
        ):  # fmt: skip
            if not ok:
                raise ValueError(f"context.{name}: expected {want}, got {getattr(self, name)!r}")

    @property
    def offsets(self) -> np.ndarray:
        return np.arange(-self.reach, self.reach + 1) * float(self.step)


def design(pcs, times, track: coarticulation.PhoneTrack, offsets) -> np.ndarray:
    """(T, W·n_visemes + k + 1) the regressors of every frame at `times` of the phones `track`:
    the one-hot viseme at each offset, the blend `pcs` (T, k), and 1."""
    times = np.asarray(times, np.float64)
    n_vis = len(_phones.VISEMES)
    v = track.viseme_at(times[:, None] + offsets[None, :])
    onehot = np.zeros((len(times), len(offsets), n_vis))
    onehot[np.arange(len(times))[:, None], np.arange(len(offsets))[None, :], v] = 1.0
    return np.hstack([onehot.reshape(len(times), -1), np.asarray(pcs, np.float64), np.ones((len(times), 1))])


def fitted_blend(fit, sentences: Sequence[Sentence], head, *, rest_offset: bool = True):
    """The batch of `sentences` (rest offsets removed as the fit did) and the fit's blend on it,
    (N, T, k)."""
    rest = head.shape(_phones.SILENCE) if rest_offset else None
    batch = make_batch(sentences, head.shape_model, rest=rest)
    return batch, np.asarray(_model.predict(fit.params, jnp.asarray(fit.targets), batch))


def speech_weight_of(s: Sentence) -> np.ndarray:
    """(T,) the weight the renderer gives the correction at each frame of `s`."""
    return s.track.speech_weight(s.times)


def apply_context(context, sentences: Sequence[Sentence], blend: np.ndarray) -> np.ndarray:
    """`blend` (N, T, k) with `context` added to each sentence as the renderer adds it."""
    out = np.array(blend, np.float64)
    for i, s in enumerate(sentences):
        n = len(s.times)
        out[i, :n] = context.apply(out[i, :n], s.times, s.track, speech_weight_of(s))
    return out


def fit_context(
    fit,
    sentences: Sequence[Sentence],
    head,
    *,
    options: ContextOptions | None = None,
    rest_offset: bool = True,
) -> coarticulation.Context:
    """The `Context` correction of `fit`'s blend, by ridge regression on `sentences` (its
    training tracks)."""
    options = options or ContextOptions()
    offsets = options.offsets
    batch, blend = fitted_blend(fit, sentences, head, rest_offset=rest_offset)
    observed = np.asarray(batch.observed)
    k = blend.shape[-1]
    n_cols = len(offsets) * len(_phones.VISEMES) + k + 1
    gram = np.zeros((n_cols, n_cols))
    cross = np.zeros((n_cols, k))
    for i, s in enumerate(sentences):
        n = len(s.times)
        weight = speech_weight_of(s)
        use = s.tracked & (weight > 0)
        if not np.any(use):
            continue
        x = design(blend[i, :n], s.times, s.track, offsets)[use] * weight[use, None]
        gram += x.T @ x
        cross += x.T @ (observed[i, :n] - blend[i, :n])[use]
    penalty = np.full(n_cols, float(options.ridge))
    penalty[-1] = 0.0
    coef = np.linalg.lstsq(gram + np.diag(penalty), cross, rcond=None)[0]
    n_onehot = len(offsets) * len(_phones.VISEMES)
    return coarticulation.Context(
        offsets,
        coef[:n_onehot].reshape(len(offsets), len(_phones.VISEMES), k),
        coef[n_onehot : n_onehot + k],
        coef[-1],
    )
