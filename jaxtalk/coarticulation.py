"""Cohen–Massaro coarticulation: dominance functions (paper eq. 11) and their blend (eq. 12).

Conventions: times are in seconds; a *segment* is one spoken phone, with the index of its viseme
(a row of the targets and parameter tables), its start and end; its centre is their midpoint.
Targets and parameters are per viseme × principal component: arrays of shape (n_visemes, n_pcs).

With τ = t_centre − t, the dominance of segment s over PC p at time t is

    D_sp(τ) = α_sp · exp(−θ_sp |τ|^c_sp),   θ = θ← (anticipation) if τ ≥ 0, θ→ (carry-over) if τ < 0.

The paper's eq. 11 prints the same condition twice; this is Cohen & Massaro's convention: before
the centre (τ ≥ 0) the segment is anticipated, after it (τ < 0) it carries over. θ has units of
s^−c.

The blend (eq. 12) is the dominance-weighted mean of the targets. Written as a ratio of sums of
exponentials it underflows to 0/0 far from every segment, so it is computed in log space: the
weights are a softmax over segments of log α − θ|τ|^c. Only the `window` segments nearest each
time enter its softmax, so the cost is linear in the length of the utterance.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import _checks

#: Segments on each side of a time that enter its blend (the window is twice this). At ordinary
#: speaking rates (~10 phones/s) 16 segments span 1.6 s, where a decay as slow as θ = 15 s⁻¹
#: with c = 0.8 has fallen by e⁻¹⁸: the truncation is below float32 resolution. Much slower
#: decays need a larger window (or `half_window=None`, every segment, quadratic cost).
DEFAULT_HALF_WINDOW = 16

# Logit of padded segments: very negative but finite, so a softmax over padding stays finite.
_MASKED = -1e30


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["alpha", "theta_anticipation", "theta_carryover", "c"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class DominanceParams:
    """Parameters of the dominance functions, each of shape (n_visemes, n_pcs); all > 0.

    **Fields:**

    - `alpha`: magnitude α of each dominance function.
    - `theta_anticipation`: θ←, the rate of decay before the centre (τ ≥ 0), in s^−c.
    - `theta_carryover`: θ→, the rate of decay after the centre (τ < 0), in s^−c.
    - `c`: the exponent c of |τ|, the shape of the decay.
    """

    alpha: jax.Array
    theta_anticipation: jax.Array
    theta_carryover: jax.Array
    c: jax.Array

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.alpha.shape)


def default_params(
    n_visemes: int,
    n_pcs: int,
    *,
    alpha: float = 1.0,
    theta: float = 30.0,
    c: float = 1.0,
    dtype=jnp.float32,
) -> DominanceParams:
    """Uniform parameters: every viseme and PC with the same α, θ← = θ→ = `theta`, and `c`.

    With θ = 30 s⁻¹ and c = 1, a neighbour 100 ms away has e⁻³ ≈ 5 % of a segment's dominance at
    its centre, so targets are nearly reached at ordinary speaking rates.
    """
    for name, n in (("n_visemes", n_visemes), ("n_pcs", n_pcs)):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"{name}: expected a positive integer, got {n!r}")
    for name, v in (("alpha", alpha), ("theta", theta), ("c", c)):
        if not (isinstance(v, int | float | np.number) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a finite value > 0, got {v!r}")
    full = functools.partial(jnp.full, (n_visemes, n_pcs), dtype=dtype)
    return DominanceParams(full(alpha), full(theta), full(theta), full(c))


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["viseme", "start", "end", "mask"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class Segments:
    """A phone sequence as arrays, padded to a fixed length with `mask` False on padding.

    **Fields:**

    - `viseme`: (m,) int32 viseme index of each segment (row of targets and parameters).
    - `start`, `end`: (m,) times in seconds; segments are sorted and do not overlap.
    - `mask`: (m,) bool, True for real segments; padding comes after all real segments.
    """

    viseme: jax.Array
    start: jax.Array
    end: jax.Array
    mask: jax.Array

    @property
    def centre(self) -> jax.Array:
        return 0.5 * (self.start + self.end)

    @classmethod
    def create(
        cls,
        viseme,
        start,
        end,
        *,
        n_visemes: int | None = None,
        pad_to: int | None = None,
        dtype=None,
    ) -> Segments:
        """Validate a phone sequence and build `Segments`, optionally padded to `pad_to`.

        **Arguments:**

        - `viseme`: (m,) viseme indices, each in [0, n_visemes) when `n_visemes` is given.
        - `start`, `end`: (m,) times in seconds with start < end, sorted, not overlapping.
        - `pad_to`: total length after padding (≥ m), for batching sentences of different lengths.
        - `dtype`: float dtype of the times; default JAX's default float (float64 with x64 on).
        """
        v = np.asarray(viseme)
        s = np.asarray(start, dtype=np.float64)
        e = np.asarray(end, dtype=np.float64)
        if v.ndim != 1 or s.shape != v.shape or e.shape != v.shape:
            raise ValueError(
                f"viseme, start, end: expected three 1-D arrays of one length, got shapes "
                f"{v.shape}, {s.shape}, {e.shape}"
            )
        if v.size == 0:
            raise ValueError("viseme: expected at least one segment, got none")
        if not np.issubdtype(v.dtype, np.integer):
            raise ValueError(f"viseme: expected integer viseme indices, got dtype {v.dtype}")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(e))):
            raise ValueError("start, end: expected finite times")
        bad = np.flatnonzero(e <= s)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"end: segment {i} ends at {e[i]} s, not after its start {s[i]} s")
        bad = np.flatnonzero(s[1:] < e[:-1] - 1e-9)
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(
                f"start: segment {i} starts at {s[i]} s, before segment {i - 1} ends at {e[i - 1]} s "
                "(segments must be sorted and not overlap)"
            )
        if np.any(v < 0) or (n_visemes is not None and np.any(v >= n_visemes)):
            i = int(np.flatnonzero((v < 0) | (v >= (n_visemes or np.inf)))[0])
            raise ValueError(f"viseme: segment {i} has index {v[i]}, expected 0 … {(n_visemes or 0) - 1}")
        m = v.size
        pad = m if pad_to is None else int(pad_to)
        if pad < m:
            raise ValueError(f"pad_to: expected at least the {m} segments, got {pad}")
        last = e[-1]
        vis = np.zeros(pad, np.int32)
        vis[:m] = v
        st = np.full(pad, last, np.float64)
        en = np.full(pad, last + 1.0, np.float64)
        st[:m], en[:m] = s, e
        mask = np.arange(pad) < m
        if dtype is None:
            dtype = jnp.asarray(0.0).dtype
        return cls(jnp.asarray(vis), jnp.asarray(st, dtype), jnp.asarray(en, dtype), jnp.asarray(mask))


def _abs_pow(tau: jax.Array, c: jax.Array, log_abs_tau: jax.Array | None = None) -> jax.Array:
    """|τ|^c with finite values and gradients everywhere, τ = 0 included (`log_abs_tau`: log|τ|
    where τ ≠ 0, computed once when the same τ meet many parameters)."""
    a = jnp.abs(tau)
    pos = a > 0
    if log_abs_tau is None:
        log_abs_tau = _log_abs(tau)
    return jnp.where(pos, jnp.exp(c * log_abs_tau), 0.0)


def _log_abs(tau: jax.Array) -> jax.Array:
    a = jnp.abs(tau)
    return jnp.log(jnp.where(a > 0, a, 1.0))


def log_dominance(
    params: DominanceParams, viseme: jax.Array, tau: jax.Array, log_abs_tau: jax.Array | None = None
) -> jax.Array:
    """log D(τ) = log α − θ|τ|^c (eq. 11), θ = θ← for τ ≥ 0 and θ→ for τ < 0.

    **Arguments:**

    - `params`: the parameter tables.
    - `viseme`: int array (…) of viseme indices.
    - `tau`: float array (…) of τ = t_centre − t, in seconds, broadcastable with `viseme`.
    - `log_abs_tau`: optionally log|τ| (any value where τ = 0), as `window` gives it.

    **Returns:** (…, n_pcs) log-dominance.
    """
    log_alpha, theta, power = dominance_terms(params, viseme, tau, log_abs_tau)
    return log_alpha - theta * power


def dominance_terms(
    params: DominanceParams, viseme: jax.Array, tau: jax.Array, log_abs_tau: jax.Array | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The parts of eq. 11's log-dominance log α − θ|τ|^c: `(log α, θ, |τ|^c)`, each (…, n_pcs),
    θ = θ← for τ ≥ 0 and θ→ for τ < 0; arguments as in `log_dominance`. What a fit differentiates
    (`fitting.model.data_jacobian`) without computing |τ|^c twice."""
    la = None if log_abs_tau is None else log_abs_tau[..., None]
    tau = tau[..., None]
    theta = jnp.where(tau >= 0, params.theta_anticipation[viseme], params.theta_carryover[viseme])
    return jnp.log(params.alpha[viseme]), theta, _abs_pow(tau, params.c[viseme], la)


def dominance(params: DominanceParams, viseme: jax.Array, tau: jax.Array) -> jax.Array:
    """D(τ) = α exp(−θ|τ|^c) (paper eq. 11); arguments as in `log_dominance`."""
    return jnp.exp(log_dominance(params, viseme, tau))


def _window(segments: Segments, times: jax.Array, half_window: int):
    """Indices (T, K) of the K = 2·half_window segments around each time, and their validity."""
    m = segments.viseme.shape[0]
    k = m if half_window is None else min(2 * half_window, m)
    centre = jnp.where(segments.mask, segments.centre, jnp.inf)
    n_real = jnp.sum(segments.mask, dtype=jnp.int32)
    idx = jnp.searchsorted(centre, times).astype(jnp.int32)
    first = jnp.clip(idx - k // 2, 0, jnp.maximum(n_real - k, 0))
    j = first[:, None] + jnp.arange(k, dtype=jnp.int32)[None, :]
    return j, segments.mask[j]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["index", "viseme", "tau", "log_abs_tau", "valid"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class BlendWindow:
    """The segments that enter the blend at each time (`window`), all (…, K): their `index`,
    `viseme`, τ = t_centre − t (`tau`), log|τ| (`log_abs_tau`, 0 where τ = 0) and whether the slot
    holds a real segment (`valid`)."""

    index: jax.Array
    viseme: jax.Array
    tau: jax.Array
    log_abs_tau: jax.Array
    valid: jax.Array


def window(
    segments: Segments, times: jax.Array, *, half_window: int | None = DEFAULT_HALF_WINDOW
) -> BlendWindow:
    """The segments that enter the blend at each of the (T,) `times`: what depends on the timing
    alone. The parameters do not move it, so a fit computes it once (`fitting`) and
    `window_weights` then gives the blend's weights for any parameters."""
    times = _checks.float_array(times, "times")
    if times.ndim != 1:
        raise ValueError(f"times: expected a 1-D array of seconds, got shape {tuple(times.shape)}")
    _checks.check_finite(times, "times")
    dtype = np.result_type(times.dtype, segments.start.dtype)  # the wider, as `blend` does
    start, end = segments.start.astype(dtype), segments.end.astype(dtype)
    segments = dataclasses.replace(segments, start=start, end=end)
    times = times.astype(dtype)
    j, valid = _window(segments, times, half_window)
    tau = segments.centre[j] - times[:, None]
    return BlendWindow(j, segments.viseme[j], tau, _log_abs(tau), valid)


def window_weights(params: DominanceParams, win: BlendWindow) -> jax.Array:
    """Eq. 12's normalised weights over the last axis of a `BlendWindow`: a softmax of the
    log-dominances, padding excluded; (…, K) → (…, K, n_pcs)."""
    return window_softmax(log_dominance(params, win.viseme, win.tau, win.log_abs_tau), win.valid)


def window_softmax(logits: jax.Array, valid: jax.Array) -> jax.Array:
    """Softmax of (…, K, n_pcs) log-dominances over the window axis K, the (…, K) invalid slots
    (padding) excluded: eq. 12's normalised weights.

    With one PC the trailing axis is dropped for the softmax: XLA's CPU backend reduces over a
    (…, K, 1) axis an order of magnitude slower than over a trailing K (4.0 against 0.5 ms for a
    fit's 128 × 75 × 23 window, most of a Levenberg–Marquardt step's blend)."""
    masked = jnp.where(valid[..., None], logits, _MASKED)
    if logits.shape[-1] == 1:
        return jax.nn.softmax(masked[..., 0], axis=-1)[..., None]
    return jax.nn.softmax(masked, axis=-2)


def _blend_weights(segments: Segments, params: DominanceParams, times: jax.Array, half_window):
    win = window(segments, times, half_window=half_window)
    return win.index, window_weights(params, win)


def blend_weights(
    segments: Segments,
    params: DominanceParams,
    times: jax.Array,
    *,
    half_window: int | None = DEFAULT_HALF_WINDOW,
) -> tuple[jax.Array, jax.Array]:
    """The normalised weights of eq. 12: D_sp / Σ_s D_sp, computed as a softmax in log space.

    **Returns:** `(index, weights)`: (T, K) segment indices and (T, K, n_pcs) weights that sum to 1
    over K for every time and PC.
    """
    segments, _, params, times = _check_tables(segments, jnp.zeros(params.alpha.shape), params, times)
    return _blend_weights(segments, params, times, half_window)


def _blend(segments, targets, params, times, half_window):
    j, w = _blend_weights(segments, params, times, half_window)
    return jnp.sum(w * targets[segments.viseme[j]], axis=1)


_blend_jit = jax.jit(_blend, static_argnums=(4,))


def _check_tables(segments: Segments, targets, params: DominanceParams | None, times):
    targets = _checks.float_array(targets, "targets")
    if targets.ndim != 2:
        raise ValueError(f"targets: expected shape (n_visemes, n_pcs), got {tuple(targets.shape)}")
    _checks.check_finite(targets, "targets")
    if params is not None:
        for name in ("alpha", "theta_anticipation", "theta_carryover", "c"):
            value = getattr(params, name)
            if tuple(value.shape) != tuple(targets.shape):
                raise ValueError(
                    f"params.{name}: expected shape {tuple(targets.shape)} like targets, "
                    f"got {tuple(value.shape)}"
                )
            _checks.positive(value, f"params.{name}")
    times = _checks.float_array(times, "times")
    if times.ndim != 1:
        raise ValueError(f"times: expected a 1-D array of seconds, got shape {tuple(times.shape)}")
    _checks.check_finite(times, "times")
    # one float dtype for everything: the widest of the inputs (NumPy's promotion rules)
    dtype = np.result_type(targets.dtype, times.dtype, segments.start.dtype)
    if params is not None:
        dtype = np.result_type(dtype, params.alpha.dtype)
        params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)
    segments = dataclasses.replace(
        segments, start=segments.start.astype(dtype), end=segments.end.astype(dtype)
    )
    if _checks.is_concrete(segments.viseme, segments.mask):
        v = np.asarray(segments.viseme)[np.asarray(segments.mask)]
        if v.size == 0:
            raise ValueError("segments: expected at least one real (unmasked) segment")
        if v.min() < 0 or v.max() >= targets.shape[0]:
            raise ValueError(
                f"segments.viseme: indices must lie in 0 … {targets.shape[0] - 1} (rows of targets), "
                f"got {int(v.min())} … {int(v.max())}"
            )
    return segments, targets.astype(dtype), params, times.astype(dtype)


def blend(
    segments: Segments,
    targets: jax.Array,
    params: DominanceParams,
    times: jax.Array,
    *,
    half_window: int | None = DEFAULT_HALF_WINDOW,
) -> jax.Array:
    """The coarticulated trajectory of every PC (paper eq. 12).

    **Arguments:**

    - `segments`: the phone sequence (`Segments`).
    - `targets`: (n_visemes, n_pcs) viseme target values of each PC.
    - `params`: `DominanceParams` of the same shape.
    - `times`: (T,) times in seconds.
    - `half_window`: segments on each side of a time that enter its blend (see
      `DEFAULT_HALF_WINDOW`); ``None`` uses every segment.

    **Returns:** (T, n_pcs) trajectories.
    """
    segments, targets, params, times = _check_tables(segments, targets, params, times)
    return _blend_jit(segments, targets, params, times, half_window)


def _segment_index(edges: jax.Array, segments: Segments, times: jax.Array, side: str) -> jax.Array:
    n_real = jnp.sum(segments.mask, dtype=jnp.int32)
    edges = jnp.where(segments.mask, edges, jnp.inf)
    return jnp.clip(jnp.searchsorted(edges, times, side=side).astype(jnp.int32) - 1, 0, n_real - 1)


def _linear(segments, targets, times):
    n_real = jnp.sum(segments.mask, dtype=jnp.int32)
    centre = segments.centre
    i = _segment_index(centre, segments, times, "right")
    i1 = jnp.minimum(i + 1, n_real - 1)
    span = jnp.where(i1 > i, centre[i1] - centre[i], 1.0)
    frac = jnp.clip((times - centre[i]) / span, 0.0, 1.0)[:, None]
    return (1 - frac) * targets[segments.viseme[i]] + frac * targets[segments.viseme[i1]]


_linear_jit = jax.jit(_linear)


def linear(segments: Segments, targets: jax.Array, times: jax.Array) -> jax.Array:
    """The linear-interpolation baseline: targets joined by straight lines between segment centres.

    Before the first centre and after the last, the first and last targets are held.

    **Returns:** (T, n_pcs) trajectories.
    """
    segments, targets, _, times = _check_tables(segments, targets, None, times)
    return _linear_jit(segments, targets, times)


def _step(segments, targets, times):
    return targets[segments.viseme[_segment_index(segments.start, segments, times, "right")]]


_step_jit = jax.jit(_step)


def step(segments: Segments, targets: jax.Array, times: jax.Array) -> jax.Array:
    """The nearest-viseme baseline: each time takes the target of the segment it falls in.

    **Returns:** (T, n_pcs) piecewise-constant trajectories.
    """
    segments, targets, _, times = _check_tables(segments, targets, None, times)
    return _step_jit(segments, targets, times)


# ------------------------------------------------------------------------------ parameter files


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

    def apply(self, pcs, weight=1.0, *, scale: float = 1.0, posture: bool = True) -> np.ndarray:
        """`pcs` (…, k) compensated, by `weight` (…,) in [0, 1] (1: fully); `scale`: the ratio
        of the head's size to the one the parameters were fitted on; `posture`: with the speaking
        posture (False: in the fit's rest-aligned frame, as its evaluation compares)."""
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

    def correction(self, pcs, times, starts, ends, visemes, *, scale: float = 1.0) -> np.ndarray:
        """(T, k) Δ at `times` (T,) for the blend `pcs` (T, k) of the phones `starts`, `ends`,
        `visemes` (M,); `scale`: the ratio of the head's size to the one it was fitted on."""
        pcs = np.asarray(pcs, np.float64)
        times = np.asarray(times, np.float64)
        v = viseme_at(times[:, None] + self.offsets[None, :], starts, ends, visemes)  # (T, W)
        rows = self.table[np.arange(len(self.offsets))[None, :], v]  # (T, W, k)
        return scale * (rows.sum(axis=1) + self.bias) + pcs @ self.pcs

    def apply(self, pcs, times, starts, ends, visemes, weight=1.0, *, scale: float = 1.0) -> np.ndarray:
        """`pcs` (T, k) corrected, by `weight` (T,) in [0, 1] (1: fully); as `correction`."""
        delta = self.correction(pcs, times, starts, ends, visemes, scale=scale)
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

    def pull(self, times, starts, ends, visemes, *, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The unit trajectory (T, k) at `times` (T,) of the phones `starts`, `ends`, `visemes`
        (M,), and its strength (T,) in [0, 1] (0 where no unit applies); `scale`: the ratio of the
        head's size to the one it was fitted on."""
        from jaxtalk import phones as _phones

        times = np.asarray(times, np.float64)
        starts, ends = np.asarray(starts, np.float64), np.asarray(ends, np.float64)
        visemes = np.asarray(visemes, np.int64)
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

    def apply(self, pcs, times, starts, ends, visemes, weight=1.0, *, scale: float = 1.0) -> np.ndarray:
        """`pcs` (T, k) drawn toward the units, by `weight` (T,) in [0, 1] (1: fully); as `pull`."""
        pcs = np.asarray(pcs)
        target, strength = self.pull(times, starts, ends, visemes, scale=scale)
        w = (np.asarray(weight, np.float64) * strength)[:, None]
        return (pcs + w * (target - pcs)).astype(pcs.dtype)


#: Version of the parameter file format written by `FittedParams.save`.
PARAMS_FORMAT = 1


@dataclasses.dataclass(frozen=True)
class FittedParams:
    """Coarticulation parameters fitted for one head's shape model, as read and written on disk.

    The file (``.npz``, written by ``python -m fitting``, read by ``python -m jaxtalk.render
    --params``) holds the four tables of `DominanceParams` as float64 arrays ``alpha``,
    ``theta_anticipation``, ``theta_carryover``, ``c`` of shape (n_visemes, n_pcs), rows in
    `jaxtalk.phones.VISEMES` order (listed in ``visemes``); optionally ``targets`` (n_visemes, n_pcs),
    the fitted viseme targets in PC coordinates (tracked speech rarely reaches the static targets of
    the viseme images); ``shape_mean`` (2n,) and ``shape_components`` (n_pcs, 2n), the shape model the
    PCs refer to; ``image_size`` (height, width) of the head they were fitted on; ``info``, a JSON
    string (head, tracks, solver, held-out figures); optionally ``articulation_model_mean``,
    ``articulation_real_mean``, ``articulation_gain`` and ``articulation_posture`` (k,), the
    `Articulation` the renderer restores (files without them render without it); optionally
    ``context_offsets`` (W,), ``context_table`` (W, n_visemes, n_pcs), ``context_pcs`` (n_pcs, n_pcs)
    and ``context_bias`` (n_pcs,), the `Context` correction it adds to the blend (files without
    them render the blend alone); optionally ``units_keys`` (K, 3), ``units_counts`` (K,),
    ``units_means`` (K, positions, n_pcs) and ``units_settings`` (weight, kappa), the `Units` the
    blend draws on (files without them render without).

    **Fields:** as in the file; `targets` is None where only the dominance was fitted,
    `articulation` where it was not measured, `context` where no correction was fitted and
    `units` where no units were kept.
    """

    params: DominanceParams
    shape_mean: np.ndarray
    shape_components: np.ndarray
    image_size: tuple[int, int]
    targets: np.ndarray | None = None
    info: dict = dataclasses.field(default_factory=dict)
    articulation: Articulation | None = None
    context: Context | None = None
    units: Units | None = None

    def save(self, path) -> None:
        """Write the file atomically (a temporary file renamed into place)."""
        import json

        from jaxtalk import _io
        from jaxtalk import phones as _phones

        arrays = {name: np.asarray(getattr(self.params, name), np.float64) for name in _PARAM_FIELDS}
        if self.targets is not None:
            arrays["targets"] = np.asarray(self.targets, np.float64)
        if self.articulation is not None:
            for name in _ARTICULATION_FIELDS:
                arrays[f"articulation_{name}"] = np.asarray(getattr(self.articulation, name), np.float64)
            if self.articulation.posture is not None:
                arrays["articulation_posture"] = np.asarray(self.articulation.posture, np.float64)
        if self.context is not None:
            for name in _CONTEXT_FIELDS:
                arrays[f"context_{name}"] = np.asarray(getattr(self.context, name), np.float64)
        if self.units is not None:
            arrays["units_keys"] = np.asarray(self.units.keys, np.int64).reshape(-1, 3)
            arrays["units_counts"] = np.asarray(self.units.counts, np.float64)
            # float32 is ample for PC coordinates in pixels, and halves the largest array of the file
            arrays["units_means"] = np.asarray(self.units.means, np.float32)
            arrays["units_settings"] = np.array([self.units.weight, self.units.kappa], np.float64)
        with _io.atomic_path(path, overwrite=True) as tmp:
            with open(tmp, "wb") as f:
                np.savez(
                    f,
                    format=np.array(PARAMS_FORMAT),
                    visemes=np.array(_phones.VISEMES),
                    shape_mean=np.asarray(self.shape_mean, np.float64),
                    shape_components=np.asarray(self.shape_components, np.float64),
                    image_size=np.asarray(self.image_size, np.int64),
                    info=np.array(json.dumps(self.info)),
                    **arrays,
                )

    @classmethod
    def load(cls, path) -> FittedParams:
        """Read and validate a parameter file; a `ValueError` names the file and what is wrong."""
        import json

        from jaxtalk import _io
        from jaxtalk import phones as _phones

        required = (*_PARAM_FIELDS, "visemes", "shape_mean", "shape_components", "image_size")
        numeric = (*_PARAM_FIELDS, "shape_mean", "shape_components", "image_size", "targets",
                   *(f"articulation_{n}" for n in (*_ARTICULATION_FIELDS, "posture")),
                   *(f"context_{n}" for n in _CONTEXT_FIELDS),
                   *(f"units_{n}" for n in _UNIT_FIELDS))  # fmt: skip
        data = _io.read_npz(path, "coarticulation parameter file", required, numeric=numeric)
        visemes = tuple(str(v) for v in np.atleast_1d(data["visemes"]))
        if visemes != _phones.VISEMES:
            raise ValueError(f"{path}: rows are for visemes {visemes}, expected {_phones.VISEMES}")
        tables = {k: np.asarray(data[k], np.float64) for k in _PARAM_FIELDS}
        comps = np.asarray(data["shape_components"], np.float64)
        mean = np.asarray(data["shape_mean"], np.float64)
        size = np.asarray(data["image_size"], np.float64)
        if (
            comps.ndim != 2
            or mean.shape != (comps.shape[1],)
            or not np.all(np.isfinite(comps) & np.isfinite(mean))
        ):
            raise ValueError(
                f"{path}: shape_components (k, 2n) and shape_mean (2n,) must be finite and agree"
            )
        if size.shape != (2,) or not np.all(np.isfinite(size) & (size >= 1) & (size <= 1e5)):
            raise ValueError(f"{path}: image_size must be [width, height] in pixels, got {size.tolist()}")
        shape = (len(visemes), comps.shape[0])
        for k, v in tables.items():
            if v.shape != shape:
                raise ValueError(f"{path}: {k} has shape {v.shape}, expected {shape} (visemes × PCs)")
            if not np.all(np.isfinite(v) & (v > 0)):
                raise ValueError(f"{path}: {k} has values that are not finite and > 0")
        targets = None
        if "targets" in data:
            targets = np.asarray(data["targets"], np.float64)
            if targets.shape != shape or not np.all(np.isfinite(targets)):
                raise ValueError(f"{path}: targets must be finite, of shape {shape}")
        try:
            info = json.loads(str(data["info"])) if "info" in data else {}
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: info is not JSON ({err.msg})") from None
        if not isinstance(info, dict):
            raise ValueError(f"{path}: info must be a JSON object")
        articulation = None
        if any(f"articulation_{n}" in data for n in _ARTICULATION_FIELDS):
            try:
                parts = [np.asarray(data[f"articulation_{n}"], np.float64) for n in _ARTICULATION_FIELDS]
            except KeyError as err:
                raise ValueError(f"{path}: incomplete articulation ({err.args[0]} missing)") from None
            if any(a.shape != (shape[1],) or not np.all(np.isfinite(a)) for a in parts) or np.any(
                parts[2] <= 0
            ):
                raise ValueError(
                    f"{path}: articulation must be finite arrays of shape ({shape[1]},), gains > 0"
                )
            posture = None
            if "articulation_posture" in data:
                posture = np.asarray(data["articulation_posture"], np.float64)
                if posture.shape != (shape[1],) or not np.all(np.isfinite(posture)):
                    raise ValueError(f"{path}: articulation_posture must be finite, of shape ({shape[1]},)")
            articulation = Articulation(*parts, posture)
        context = None
        if any(f"context_{n}" in data for n in _CONTEXT_FIELDS):
            context = _load_context(path, data, shape)
        units = None
        if any(f"units_{n}" in data for n in _UNIT_FIELDS):
            units = _load_units(path, data, shape)
        return cls(
            DominanceParams(*(jnp.asarray(tables[k]) for k in _PARAM_FIELDS)),
            mean,
            comps,
            tuple(int(v) for v in size),
            targets,
            info,
            articulation,
            context,
            units,
        )

    def for_shape_model(
        self, model, image_size, *, where="params"
    ) -> tuple[DominanceParams, np.ndarray | None]:
        """The parameters and targets for a head whose shape model is `model` at `image_size`.

        The PCs of a head scaled by s are those of the original head times s (the components are
        the same directions), so targets are rescaled; a head with another shape model is refused,
        since its PCs mean other movements.
        """
        comps = np.asarray(model.components, np.float64)
        if comps.shape != self.shape_components.shape or not np.allclose(
            np.abs(np.sum(comps * self.shape_components, axis=1)), 1.0, atol=1e-3
        ):
            raise ValueError(
                f"{where}: fitted for another shape model ({self.shape_components.shape[0]} PCs of the head "
                f"{self.info.get('head', '?')!r}); this head has {comps.shape[0]} PCs with other directions"
            )
        targets = None
        if self.targets is not None:
            targets = self.targets * (float(image_size[0]) / float(self.image_size[0]))
        return self.params, targets


_PARAM_FIELDS = ("alpha", "theta_anticipation", "theta_carryover", "c")
_ARTICULATION_FIELDS = ("model_mean", "real_mean", "gain")
_CONTEXT_FIELDS = ("offsets", "table", "pcs", "bias")
_UNIT_FIELDS = ("keys", "counts", "means", "settings")


def _load_units(path, data, shape: tuple[int, int]) -> Units:
    """The `Units` of a parameter file's ``units_*`` arrays, checked against its (n_visemes,
    n_pcs) `shape`; a `ValueError` names the file and the array."""
    try:
        parts = {n: np.asarray(data[f"units_{n}"], np.float64) for n in _UNIT_FIELDS}
    except KeyError as err:
        raise ValueError(f"{path}: incomplete units ({err.args[0]} missing)") from None
    n_vis, k = shape
    keys, counts, means, settings = (parts[n] for n in _UNIT_FIELDS)
    n = keys.shape[0] if keys.ndim == 2 else -1
    if n < 0 or keys.shape != (n, 3) or not np.all((keys == np.round(keys)) & (keys >= 0) & (keys < n_vis)):
        raise ValueError(
            f"{path}: units_keys must be (K, 3) viseme rows in 0…{n_vis - 1}, got shape {keys.shape}"
        )
    if counts.shape != (n,) or not np.all(np.isfinite(counts) & (counts >= 1)):
        raise ValueError(f"{path}: units_counts must be ({n},) occurrences, each at least 1")
    if means.ndim != 3 or means.shape[0] != n or means.shape[1] < 1 or means.shape[2] != k:
        raise ValueError(f"{path}: units_means must be of shape ({n}, positions, {k}), got {means.shape}")
    if not np.all(np.isfinite(means)):
        raise ValueError(f"{path}: units_means must be finite")
    if settings.shape != (2,) or not (0.0 <= settings[0] <= 1.0 and 0.0 <= settings[1] < np.inf):
        got = settings.tolist()
        raise ValueError(f"{path}: units_settings must be [weight in 0…1, kappa ≥ 0], got {got}")
    return Units(keys.astype(np.int64), counts, means, float(settings[0]), float(settings[1]))


def _load_context(path, data, shape: tuple[int, int]) -> Context:
    """The `Context` of a parameter file's ``context_*`` arrays, checked against its
    (n_visemes, n_pcs) `shape`; a `ValueError` names the file and the array."""
    try:
        parts = {n: np.asarray(data[f"context_{n}"], np.float64) for n in _CONTEXT_FIELDS}
    except KeyError as err:
        raise ValueError(f"{path}: incomplete context correction ({err.args[0]} missing)") from None
    n_vis, k = shape
    width = parts["offsets"].shape[0] if parts["offsets"].ndim == 1 else -1
    expected = {"offsets": (width,), "table": (width, n_vis, k), "pcs": (k, k), "bias": (k,)}
    for name, a in parts.items():
        if width < 1 or a.shape != expected[name] or not np.all(np.isfinite(a)):
            raise ValueError(
                f"{path}: context_{name} must be finite, of shape {expected[name]} "
                f"(W offsets × visemes × PCs), got {a.shape}"
            )
    if np.any(np.abs(parts["offsets"]) > 5.0):
        got = parts["offsets"].tolist()
        raise ValueError(f"{path}: context_offsets must be seconds within ±5, got {got}")
    return Context(**parts)
