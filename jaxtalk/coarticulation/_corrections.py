"""The corrections the renderer applies to the dominance blend during speech, each fitted in
closed form by ``python -m fitting`` and stored in the parameter file (`jaxtalk.coarticulation`'s
`FittedParams`):

- `Context`: the phone-context correction, a ridge regression of the blend's residuals on the
  visemes around each frame;
- `Units`: triphone units (Video Rewrite's, averaged), which the corrected blend moves toward;
- `Articulation`: the articulation strength restored (global-variance compensation).

They share one interface (`Correction`) and read the phones as one type, `PhoneTrack`, which also
says where speech is (`speech_weight`: the corrections fade in and out with it) and which viseme
each time falls in (`viseme_at`).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class Articulation:
    """Articulation strength restored at synthesis: global-variance compensation.

    A least-squares fit averages over the occurrences of every viseme, so its trajectories move
    less than the speaker's lips: the over-smoothing that statistical speech synthesis meets too
    (Toda & Tokuda, IEICE Trans. 2007). Its compensation here matches the first two moments over
    the speech frames of the training tracks: p ↦ μ_real + g·(p − μ_model) per PC, with g the
    ratio of the tracks' spread to the model's (of each PC, or of one feature such as the lip
    opening, `measure`), applied during speech and faded out in the silences around it
    (`speech_weight`), so that the rest pose stays the head's.

    The fit works on tracks shifted so that every sentence's rest frames match the head's rest
    shape (`fitting.data.make_batch`); `posture` puts back, during speech, the mean of what that
    removed: the speaker's average posture while speaking, which the head's closed-mouth rest
    frame does not show (on GRID s1 a slightly more open mouth).

    **Fields:** `model_mean`, `real_mean`, `gain`, `posture`: (k,) per PC, PC units of the head the
    parameters were fitted on (the means and the posture scale with the image, the gains do not).
    """

    model_mean: np.ndarray
    real_mean: np.ndarray
    gain: np.ndarray
    posture: np.ndarray | None = None

    @classmethod
    def measure(cls, model: np.ndarray, real: np.ndarray, feature=None) -> Articulation:
        """From (F, k) model predictions and the tracked PCs at the same speech frames.

        `feature`: a function of (F, k) PCs giving (F,) values, the articulation to restore (the
        renderer's: the lip opening). Then one gain serves every PC, the one that gives the
        feature the tracks' spread: the whole movement is scaled, in the direction the model
        predicts. Without it, each PC gets its own variance back, which inflates the PCs the model
        predicts poorly along with the others.
        """
        model, real = np.asarray(model, np.float64), np.asarray(real, np.float64)
        if feature is None:
            gain = real.std(axis=0) / np.maximum(model.std(axis=0), 1e-9)
        else:
            ratio = np.std(feature(real)) / max(float(np.std(feature(model))), 1e-9)
            gain = np.full(model.shape[1], ratio)
        return cls(model.mean(axis=0), real.mean(axis=0), np.maximum(gain, 1e-3))

    def apply(self, pcs, times=None, track: PhoneTrack | None = None, weight=1.0, *, scale: float = 1.0,
              posture: bool = True) -> np.ndarray:  # fmt: skip
        """`pcs` (…, k) compensated, by `weight` (…,) in [0, 1] (1: fully); `scale`: the ratio
        of the head's size to the one the parameters were fitted on; `posture`: with the speaking
        posture (False: in the fit's rest-aligned frame, as its evaluation compares). The strength
        is the same at every frame: `times` and `track` (the `Correction` interface's) are not
        read."""
        pcs = np.asarray(pcs)
        moved = scale * self.real_mean + self.gain * (pcs - scale * self.model_mean)
        if posture and self.posture is not None:
            moved = moved + scale * self.posture
        w = np.asarray(weight, pcs.dtype)[..., None]
        return (pcs + w * (moved - pcs)).astype(pcs.dtype)


def speech_weight(times, phones, *, fade: float = 0.1) -> np.ndarray:
    """(T,) 1 on the frames at `times` within a spoken (non-silence) phone, falling linearly to 0
    over `fade` seconds away from the nearest one; `phones` are (label, start, end) intervals."""
    from jaxtalk import phones as _phones

    times = np.asarray(times, np.float64)
    spoken = [(s, e) for label, s, e in phones if label != _phones.SILENCE]
    if not spoken:
        return np.zeros(len(times))
    starts, ends = np.array([s for s, _ in spoken]), np.array([e for _, e in spoken])
    gap = np.maximum(starts[None, :] - times[:, None], times[:, None] - ends[None, :]).clip(min=0.0)
    return np.clip(1.0 - gap.min(axis=1) / fade, 0.0, 1.0)


def viseme_at(times, starts, ends, visemes) -> np.ndarray:
    """(…) the viseme (`jaxtalk.phones.VISEMES` row) of the phone whose interval holds each of
    `times`; silence before the first phone and from the end of the last. `starts`, `ends`,
    `visemes` (M,): the phones in order."""
    from jaxtalk import phones as _phones

    times = np.asarray(times, np.float64)
    visemes = np.asarray(visemes)
    silence = _phones.VISEME_INDEX[_phones.SILENCE]
    if len(visemes) == 0:
        return np.full(times.shape, silence, np.int32)
    i = np.clip(np.searchsorted(np.asarray(ends, np.float64), times, side="right"), 0, len(visemes) - 1)
    outside = (times < starts[0]) | (times >= ends[-1])
    return np.where(outside, silence, visemes[i]).astype(np.int32)


@dataclasses.dataclass(frozen=True)
class PhoneTrack:
    """The phones of an utterance as the corrections read them: `starts`, `ends` (M,) seconds and
    `visemes` (M,) rows of `jaxtalk.phones.VISEMES`, in order, and their `labels`. Made from the
    phones of an utterance (`create`); the blend's own padded form is
    `jaxtalk.coarticulation.Segments`."""

    starts: np.ndarray
    ends: np.ndarray
    visemes: np.ndarray
    labels: tuple[str, ...]

    @classmethod
    def create(cls, phones) -> PhoneTrack:
        """The track of `phones`: `jaxtalk.speech.Interval`s (or anything with ``label``,
        ``start`` and ``end``), or (label, start, end) tuples."""
        from jaxtalk import phones as _phones

        triples = [(p.label, p.start, p.end) if hasattr(p, "label") else tuple(p) for p in phones]
        labels = tuple(str(label) for label, _, _ in triples)
        return cls(
            np.array([float(s) for _, s, _ in triples]),
            np.array([float(e) for _, _, e in triples]),
            np.array([_phones.VISEME_INDEX[label] for label in labels], np.int32),
            labels,
        )

    def spans(self) -> list[tuple[str, float, float]]:
        """The phones as (label, start, end)."""
        return list(zip(self.labels, self.starts.tolist(), self.ends.tolist(), strict=True))

    def speech_weight(self, times, *, fade: float = 0.1) -> np.ndarray:
        """`speech_weight` of the frames at `times`: 1 in speech, 0 a `fade` away from it."""
        return speech_weight(times, self.spans(), fade=fade)

    def viseme_at(self, times) -> np.ndarray:
        """`viseme_at` of `times`: the viseme of the phone that holds each time."""
        return viseme_at(times, self.starts, self.ends, self.visemes)


class Correction(Protocol):
    """What the renderer adds to the blend during speech, in order: `Context`, then `Units`, then
    `Articulation`. Each takes the blend `pcs` (T, k) at `times` (T,) of the phones `track`, the
    speech weight (T,) in [0, 1] (`PhoneTrack.speech_weight`), and `scale`, the ratio of the
    head's size to the one it was fitted on; and returns the corrected (T, k)."""

    def apply(self, pcs, times, track: PhoneTrack, weight=1.0, *, scale: float = 1.0) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class Context:
    """A correction of the blend from the phones around each frame: a sliding window over the
    phone sequence, as in Taylor et al.'s speech animation (SIGGRAPH 2017), here linear.

    The dominance blend gives each viseme one target and one shape of influence, whatever its
    neighbours; what it misses depends on them (a vowel after a bilabial opens later, a stop
    before a rounded vowel rounds). The correction of frame t is

        Δ(t) = Σ_d table[d, v(t + offset_d)] + blend(t) · pcs + bias

    with v(τ) the viseme spoken at τ (`viseme_at`): a learnt function of the visemes at the
    `offsets` around the frame and of the blend there. It is fitted by ridge regression on the
    blend's residuals over the training tracks (``python -m fitting``) and added during speech,
    faded out in the silences around it (`speech_weight`), before the articulation is restored.

    **Fields:** `offsets` (W,) seconds; `table` (W, n_visemes, k); `pcs` (k, k); `bias` (k,): PC
    units of the head the parameters were fitted on (`table` and `bias` scale with the image).
    """

    offsets: np.ndarray
    table: np.ndarray
    pcs: np.ndarray
    bias: np.ndarray

    def correction(self, pcs, times, track: PhoneTrack, *, scale: float = 1.0) -> np.ndarray:
        """(T, k) Δ at `times` (T,) for the blend `pcs` (T, k) of the phones `track`; `scale`: the
        ratio of the head's size to the one it was fitted on."""
        pcs = np.asarray(pcs, np.float64)
        times = np.asarray(times, np.float64)
        v = track.viseme_at(times[:, None] + self.offsets[None, :])  # (T, W)
        rows = self.table[np.arange(len(self.offsets))[None, :], v]  # (T, W, k)
        return scale * (rows.sum(axis=1) + self.bias) + pcs @ self.pcs

    def apply(self, pcs, times, track: PhoneTrack, weight=1.0, *, scale: float = 1.0) -> np.ndarray:
        """`pcs` (T, k) corrected, by `weight` (T,) in [0, 1] (1: fully); as `correction`."""
        delta = self.correction(pcs, times, track, scale=scale)
        w = np.asarray(weight, np.float64)
        w = w[..., None] if w.ndim else w
        return (np.asarray(pcs) + w * delta).astype(np.asarray(pcs).dtype)


@dataclasses.dataclass(frozen=True)
class Units:
    """Real lip trajectories of each phone in its context, drawn on by the blend: the triphone
    units of Video Rewrite (Bregler, Covell & Slaney, SIGGRAPH 1997), averaged.

    A unit is every tracked occurrence of a phone between the same two neighbours, its PC
    trajectory resampled at `positions` evenly spaced points from the phone's start to its end
    and averaged. A frame at the fraction u of phone j's interval, where (phone j − 1, phone j,
    phone j + 1) has a unit of `counts` N occurrences, moves toward the unit's trajectory at u:

        pcs(t) ← pcs(t) + weight · N / (N + kappa) · (unit(u) − pcs(t))

    so that a context seen once pulls less than one seen often. Silence has no units (the rest
    pose stays the head's); a phone at either end of the utterance has silence for its neighbour.
    What the dominance blend and the phone-context correction cannot say, how this speaker
    moves through a particular sequence of phones, the units carry from the recordings. Applied
    during speech, faded out into the silences (`speech_weight`), after the context correction
    and before the articulation is restored.

    **Fields:** `keys` (K, 3) viseme rows (previous, phone, next); `counts` (K,) occurrences;
    `means` (K, positions, k) PC trajectories of the head the parameters were fitted on (they
    scale with the image); `weight` in [0, 1] and `kappa` ≥ 0.
    """

    keys: np.ndarray
    counts: np.ndarray
    means: np.ndarray
    weight: float
    kappa: float

    def pull(self, times, track: PhoneTrack, *, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The unit trajectory (T, k) at `times` (T,) of the phones `track`, and its strength (T,)
        in [0, 1] (0 where no unit applies); `scale`: the ratio of the head's size to the one it
        was fitted on."""
        from jaxtalk import phones as _phones

        times = np.asarray(times, np.float64)
        starts, ends = np.asarray(track.starts, np.float64), np.asarray(track.ends, np.float64)
        visemes = np.asarray(track.visemes, np.int64)
        n_pos, k = self.means.shape[1:]
        target = np.zeros((len(times), k))
        strength = np.zeros(len(times))
        if len(visemes) == 0 or len(self.keys) == 0:
            return target, strength
        silence = _phones.VISEME_INDEX[_phones.SILENCE]
        index = {tuple(int(v) for v in key): row for row, key in enumerate(self.keys)}
        padded = np.concatenate([[silence], visemes, [silence]])
        # each phone's unit row: its (previous, phone, next), silence beyond the ends; −1 for none
        context = [tuple(int(v) for v in padded[m : m + 3]) for m in range(len(visemes))]
        unit = np.array([-1 if key[1] == silence else index.get(key, -1) for key in context])
        j = np.searchsorted(ends, times, side="right")
        inside = (times >= starts[0]) & (j < len(visemes))
        j = np.clip(j, 0, len(visemes) - 1)
        row = np.where(inside, unit[j], -1)
        use = row >= 0
        if not np.any(use):
            return target, strength
        r, m = row[use], j[use]
        u = np.clip((times[use] - starts[m]) / np.maximum(ends[m] - starts[m], 1e-9), 0.0, 1.0)
        x = u * (n_pos - 1)
        i0 = np.minimum(np.floor(x).astype(np.int64), n_pos - 2) if n_pos > 1 else np.zeros(len(x), np.int64)
        frac = (x - i0)[:, None] if n_pos > 1 else np.zeros((len(x), 1))
        i1 = np.minimum(i0 + 1, n_pos - 1)
        target[use] = scale * ((1.0 - frac) * self.means[r, i0] + frac * self.means[r, i1])
        n = np.asarray(self.counts, np.float64)[r]
        strength[use] = self.weight * n / (n + self.kappa)
        return target, strength

    def apply(self, pcs, times, track: PhoneTrack, weight=1.0, *, scale: float = 1.0) -> np.ndarray:
        """`pcs` (T, k) drawn toward the units, by `weight` (T,) in [0, 1] (1: fully); as `pull`."""
        pcs = np.asarray(pcs)
        target, strength = self.pull(times, track, scale=scale)
        w = (np.asarray(weight, np.float64) * strength)[:, None]
        return (pcs + w * (target - pcs)).astype(pcs.dtype)
