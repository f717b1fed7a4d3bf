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
