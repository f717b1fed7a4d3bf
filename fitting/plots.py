"""Figures of a fit (matplotlib, an optional dependency: ``pip install jaxtalk[plot]``).

- `plot_dominance`: the fitted dominance functions of a few visemes for one PC (paper fig. 3, with
  fitted rather than hand-set parameters).
- `plot_sentence`: a held-out sentence's tracked trajectories against the fitted model, the default
  parameters and linear interpolation, with the phones along the time axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from fitting.data import Sentence, make_batch
from fitting.evaluate import predictions
from jaxtalk import _io, coarticulation, features
from jaxtalk import phones as _phones


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("plots need matplotlib: pip install 'jaxtalk[plot]'") from None
    return plt


def _save(fig, path: str | Path) -> None:
    path = Path(path)
    with _io.atomic_path(path, overwrite=True) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")


def plot_dominance(
    fit, path: str | Path, *, pc: int = 0, visemes: Sequence[str] = ("M", "AA", "UW", "S", "IY")
) -> None:
    """Dominance D(τ) = α exp(−θ|τ|^c) of `visemes` for PC `pc`, τ from −0.3 to 0.3 s (eq. 11)."""
    plt = _pyplot()
    tau = np.linspace(-0.3, 0.3, 601)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for name in visemes:
        v = _phones.VISEME_INDEX[name]
        d = np.asarray(coarticulation.dominance(fit.params, jnp.full(tau.shape, v), jnp.asarray(tau)))[:, pc]
        ax.plot(-tau, d, label=name)  # plotted against t − t_centre: anticipation on the left
    ax.axvline(0, color="0.7", lw=0.8)
    ax.set_xlabel("t − segment centre (s)")
    ax.set_ylabel(f"dominance (PC {pc})")
    ax.set_title("Fitted dominance functions (paper eq. 11, fig. 3)")
    ax.legend(ncol=len(visemes), fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_sentence(fit, sentence: Sentence, head, path: str | Path, *, rest_offset: bool = True) -> None:
    """Tracked versus synthetic PC 0, PC 1 and lip opening for one (held-out) sentence."""
    plt = _pyplot()
    model = head.shape_model
    rest = head.shape(_phones.SILENCE) if rest_offset else None
    batch = make_batch([sentence], model, rest=rest)
    preds = predictions(fit, batch)
    n = len(sentence.times)
    t = sentence.times
    obs = np.asarray(batch.observed)[0, :n]
    mask = np.asarray(batch.mask)[0, :n]
    comps, mean = np.asarray(model.components), np.asarray(model.mean)

    def gap(pcs):
        return features.inner_gap((pcs @ comps + mean).reshape(n, -1, 2))

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    series = [("PC 0", lambda x: x[:, 0]), ("PC 1", lambda x: x[:, 1]), ("lip opening (px)", gap)]
    for ax, (label, f) in zip(axes, series, strict=True):
        ax.plot(t[mask], f(obs)[mask], "k.-", lw=1.2, ms=3, label="tracked")
        for name, style in (("fitted", "C3-"), ("default", "C0--"), ("linear", "C2:")):
            ax.plot(t, f(preds[name][0, :n]), style, lw=1.2, label=name)
        ax.set_ylabel(label)
    for s, e, p in zip(sentence.start, sentence.end, sentence.phones, strict=True):
        axes[-1].axvline(s, color="0.85", lw=0.6)
        axes[-1].text(0.5 * (s + e), axes[-1].get_ylim()[0], p, ha="center", va="bottom", fontsize=7)
    axes[0].legend(ncol=4, fontsize=8)
    axes[0].set_title(f"{sentence.name}: tracked lips against synthetic trajectories (held out)")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
