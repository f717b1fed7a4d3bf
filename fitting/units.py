"""Triphone units from the training tracks (`jaxtalk.coarticulation.Units`).

Every occurrence of a spoken phone in the training tracks, with its two neighbours (silence beyond
the ends of a sentence), is resampled at `UnitOptions.positions` evenly spaced points from the
phone's start to its end, in the fit's frame (the tracked PCs, rest offsets removed as the fit
removed them). Occurrences of the same (previous, phone, next) are averaged into one unit. An
occurrence counts only where every frame within one frame of the phone is tracked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from fitting.context import speech_weight_of
from fitting.data import Sentence, make_batch
from jaxtalk import coarticulation
from jaxtalk import phones as _phones


@dataclasses.dataclass(frozen=True)
class UnitOptions:
    """Settings of the units (`[units]` in configs/fit.toml).

    `weight`: how far a frame moves toward a unit seen many times (0–1); `kappa`: occurrences at
    which a unit pulls half as far as that; `positions`: points a phone's trajectory is resampled
    at; `enabled`: False keeps no units.
    """

    enabled: bool = True
    weight: float = 0.5
    kappa: float = 2.0
    positions: int = 9

    def __post_init__(self):
        def number(v):
            return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))

        whole = isinstance(self.positions, int) and not isinstance(self.positions, bool)
        for name, ok, want in (
            ("enabled", isinstance(self.enabled, bool), "true or false"),
            ("weight", number(self.weight) and 0 <= self.weight <= 1, "a number from 0 to 1"),
            ("kappa", number(self.kappa) and self.kappa >= 0, "a number ≥ 0"),
            ("positions", whole and 2 <= self.positions <= 100, "an integer from 2 to 100"),
        ):  # fmt: skip
            if not ok:
                raise ValueError(f"units.{name}: expected {want}, got {getattr(self, name)!r}")


def occurrences(sentences: Sequence[Sentence], observed: np.ndarray, positions: int):
    """Every usable occurrence: (sentence index, (previous, phone, next) viseme rows, (positions, k)
    trajectory), from the tracks' PCs `observed` (N, T, k)."""
    silence = _phones.VISEME_INDEX[_phones.SILENCE]
    grid = np.linspace(0.0, 1.0, positions)
    out = []
    for i, s in enumerate(sentences):
        n = len(s.times)
        frame = float(np.median(np.diff(s.times))) if n > 1 else 0.04
        vis = s.visemes
        padded = np.concatenate([[silence], vis, [silence]])
        pcs = observed[i, :n]
        for m in range(len(vis)):
            if vis[m] == silence:
                continue
            near = (s.times >= s.start[m] - frame) & (s.times <= s.end[m] + frame)
            if not near.any() or not s.tracked[near].all():
                continue
            at = s.start[m] + grid * (s.end[m] - s.start[m])
            traj = np.stack([np.interp(at, s.times, pcs[:, c]) for c in range(pcs.shape[1])], axis=-1)
            out.append((i, tuple(int(v) for v in padded[m : m + 3]), traj))
    return out


def units_from(occ, options: UnitOptions, *, leave_out: int | None = None) -> coarticulation.Units:
    """The `Units` of `occurrences` (`occurrences`), without those of sentence `leave_out`."""
    sums: dict[tuple, np.ndarray] = {}
    counts: dict[tuple, int] = {}
    for i, key, traj in occ:
        if i == leave_out:
            continue
        sums[key] = sums.get(key, 0.0) + traj
        counts[key] = counts.get(key, 0) + 1
    keys = sorted(sums)
    k = occ[0][2].shape[1] if occ else 0
    return coarticulation.Units(
        np.array(keys, np.int64).reshape(-1, 3),
        np.array([counts[key] for key in keys], np.float64),
        np.array([sums[key] / counts[key] for key in keys]).reshape(len(keys), options.positions, k),
        float(options.weight),
        float(options.kappa),
    )


def fit_units(sentences: Sequence[Sentence], head, *, options: UnitOptions | None = None,
              rest_offset: bool = True) -> coarticulation.Units:  # fmt: skip
    """The `Units` of `sentences` (the training tracks) for `head`."""
    options = options or UnitOptions()
    rest = head.shape(_phones.SILENCE) if rest_offset else None
    batch = make_batch(sentences, head.shape_model, rest=rest)
    return units_from(occurrences(sentences, np.asarray(batch.observed), options.positions), options)


def apply_units(units, sentences: Sequence[Sentence], pcs: np.ndarray, *, occ=None) -> np.ndarray:
    """`pcs` (N, T, k) drawn toward `units` as the renderer draws them. With `occ` (the
    `occurrences` the units were made of), each sentence is drawn toward units without its own
    occurrences: what the units do to a sentence they were not made from."""
    out = np.array(pcs, np.float64)
    options = UnitOptions(weight=units.weight, kappa=units.kappa, positions=units.means.shape[1])
    for i, s in enumerate(sentences):
        n = len(s.times)
        use = units if occ is None else units_from(occ, options, leave_out=i)
        out[i, :n] = use.apply(out[i, :n], s.times, s.track, speech_weight_of(s))
    return out
