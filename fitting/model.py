"""The model that is fitted: Cohen–Massaro dominance blends of the viseme targets, per PC.

**Parametrisation.** Every parameter P ∈ {α, θ←, θ→, c} of viseme v and PC p is positive, so it
is fitted through its logarithm: log P[v, p] = log P₀ + u[v, p], P₀ the starting value (`Priors`).
Shrinkage is a hierarchical penalty on the offsets u: with ū_c the mean of u over the members of
viseme class c that the tracks say (`jaxtalk.phones.VISEME_CLASSES`) and ū the mean of the ū_c,

    λ · Σ_v (u_v − ū_class(v))²  +  λ_class · Σ_c (ū_c − ū)²  +  λ_global · ū²,

so visemes with few occurrences are pulled towards their class and classes towards the global
value. A viseme never said has no data term: it takes exactly its class's value ū_c (the global ū
if no member of its class is said). Optionally the viseme targets move too,
t[v, p] = t₀[v, p] + s_p·d[v, p] (t₀ the head's static targets, s_p the spread of PC p in the
tracks), with a penalty λ_target·d².

**Residuals.** For every sentence and frame, the blend (`jaxtalk.coarticulation.blend`, the
renderer's own function) minus the tracked PC value, divided by s_p, zero on masked frames; the
penalties are appended as further residuals. λ is in units of frames: an offset of 1 (a factor of
e) costs as much as λ frames each off by one spread.

The PCs do not interact (the blend of each PC has its own parameters, and the components are
orthonormal, so the residual in pixels is the sum over PCs), so each PC is its own least-squares
problem: `residuals` is written for one PC, and the solver maps it over all of them.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jax.flatten_util import ravel_pytree

from fitting.data import Batch
from jaxtalk import coarticulation
from jaxtalk import phones as _phones

FIELDS = ("alpha", "theta_anticipation", "theta_carryover", "c")

#: Class index of every viseme row.
CLASS_NAMES: tuple[str, ...] = tuple(_phones.VISEME_CLASSES)
CLASS_INDEX = np.array([CLASS_NAMES.index(_phones.CLASS_OF[p]) for p in _phones.VISEMES], np.int32)


@dataclasses.dataclass(frozen=True)
class Priors:
    """Starting values and penalty strengths (see the module docstring); all static."""

    alpha: float = 1.0
    theta: float = 30.0
    c: float = 1.0
    shrink_viseme: float = 5.0
    shrink_class: float = 5.0
    shrink_global: float = 1.0
    shrink_target: float = 2.0
    fit_targets: bool = True
    half_window: int = coarticulation.DEFAULT_HALF_WINDOW

    def log_start(self) -> jax.Array:
        return jnp.log(jnp.array([self.alpha, self.theta, self.theta, self.c]))


class Free(eqx.Module):
    """Unconstrained parameters of one PC (or, stacked, of all: a trailing PC axis).

    **Fields:** `u` (4, n_visemes) log-offsets of α, θ←, θ→, c; `d` (n_visemes,) target offsets
    in spreads.
    """

    u: jax.Array
    d: jax.Array

    @classmethod
    def zeros(cls, dtype=jnp.float64) -> Free:
        n_v = len(_phones.VISEMES)
        return cls(jnp.zeros((4, n_v), dtype), jnp.zeros(n_v, dtype))


def class_weights(seen: np.ndarray) -> np.ndarray:
    """(n_classes, n_visemes) averaging weights of the said members of each class (rows of zeros
    for classes none of whose members is said)."""
    w = np.zeros((len(CLASS_NAMES), len(_phones.VISEMES)))
    for v, c in enumerate(CLASS_INDEX):
        if seen[v]:
            w[c, v] = 1.0
    n = w.sum(axis=1, keepdims=True)
    return np.divide(w, n, out=np.zeros_like(w), where=n > 0)


def tables(free: Free, priors: Priors, static_targets: jax.Array, spread: jax.Array):
    """(4, n_visemes) positive parameters and (n_visemes,) targets of one PC."""
    log_p = priors.log_start().astype(free.u.dtype)[:, None] + free.u
    targets = static_targets + (spread * free.d if priors.fit_targets else 0.0)
    return jnp.exp(log_p), targets


class Windows(eqx.Module):
    """What the blend of every frame of a `Batch` needs besides the parameters: the
    `jaxtalk.coarticulation.BlendWindow` of every sentence, (N, T, K), and the (N, T) mask of
    tracked frames. The parameters never move it, so a fit computes it once for every PC and step."""

    blend: coarticulation.BlendWindow
    mask: jax.Array


def windows(batch, half_window: int | None = coarticulation.DEFAULT_HALF_WINDOW) -> Windows:
    """The `Windows` of a `Batch` (a `Windows` is returned as it is)."""
    if isinstance(batch, Windows):
        return batch
    one = functools.partial(coarticulation.window, half_window=half_window)
    return Windows(jax.vmap(one)(batch.segments, batch.times), batch.mask)


class Problem(eqx.Module):
    """One PC's least-squares problem: everything its residuals need besides the parameters.

    **Fields:** `priors` (static); `static_targets` (n_visemes,) the head's targets of this PC;
    `spread` () its standard deviation in the tracks (the residuals' unit); `observed` (N, T) its
    tracked trajectory; `batch` the `Batch` of the tracks or (cheaper: computed once for every PC
    and step) its `Windows`; `weights` the `class_weights`.
    """

    priors: Priors = eqx.field(static=True)
    static_targets: jax.Array
    spread: jax.Array
    observed: jax.Array
    batch: Batch | Windows
    weights: jax.Array


def _window_terms(free: Free, problem: Problem):
    """Per frame and windowed segment: weights, targets and the logits' derivatives.

    Returns the prediction (N, T), the weights w (N, T, K),
    the segments' viseme rows (N, T, K), the targets t_v of those rows (N, T, K), and
    ∂logit/∂log P for P = α, θ←, θ→, c (4, N, T, K).
    """
    win = windows(problem.batch, problem.priors.half_window).blend
    p, targets = tables(free, problem.priors, problem.static_targets, problem.spread)
    params = coarticulation.DominanceParams(*(p[i][:, None] for i in range(4)))
    rows, tau, log_a = win.viseme, win.tau, win.log_abs_tau
    # eq. 11's logit log α − θ|τ|^c (θ = θ← for τ ≥ 0, θ→ for τ < 0) from its parts, which the
    # derivatives below reuse: the renderer's `log_dominance` is log_alpha − theta · power
    log_alpha, theta, power = (x[..., 0] for x in coarticulation.dominance_terms(params, rows, tau, log_a))
    w = coarticulation.window_softmax((log_alpha - theta * power)[..., None], win.valid)[..., 0]
    t_rows = targets[rows]
    pred = jnp.sum(w * t_rows, axis=-1)
    c = p[3][rows]
    before = tau >= 0
    d_theta = -theta * power
    dlogit = jnp.stack([
        jnp.ones_like(w),
        jnp.where(before, d_theta, 0.0),
        jnp.where(before, 0.0, d_theta),
        d_theta * c * log_a,
    ])  # fmt: skip
    return pred, w, rows, t_rows, dlogit


def predict_one(free: Free, problem: Problem) -> jax.Array:
    """(N, T) blended trajectory of the problem's PC for every sentence, eq. 12."""
    return _window_terms(free, problem)[0]


def _with_windows(problem: Problem) -> Problem:
    return dataclasses.replace(problem, batch=windows(problem.batch, problem.priors.half_window))


def _jacobian_values(free: Free, problem: Problem):
    """The data residuals (N, T) and their derivatives per windowed segment: (5, N, T, K) ∂r/∂log P
    for P = α, θ←, θ→, c and ∂r/∂d, each belonging to the viseme of its slot (`rows`, (N, T, K))."""
    problem = _with_windows(problem)
    win, spread, priors = problem.batch, problem.spread, problem.priors
    pred, w, rows, t_rows, dlogit = _window_terms(free, problem)
    r = jnp.where(win.mask, (pred - problem.observed) / spread, 0.0)
    w = jnp.where(win.mask[..., None], w, 0.0)  # masked frames have no residual to move
    g = w * (t_rows - pred[..., None]) / spread  # ∂r/∂logit
    d_target = w if priors.fit_targets else jnp.zeros_like(w)
    return r, jnp.concatenate([g[None] * dlogit, d_target[None]]), rows


def data_jacobian(free: Free, problem: Problem):
    """The data residuals (N·T,) of one PC and their Jacobian, computed from the blend's structure.

    Forward-mode differentiation through the blend costs one pass per parameter (≈250 per PC),
    although each frame depends on only the ≈32 segments of its window; here the Jacobian is
    assembled directly: ∂r/∂logit_j = w_j (t_j − r̂)/s (softmax), scattered onto the viseme of each
    windowed segment, all five parameters of a slot in one scatter. Tested against `jax.jacfwd`
    of the plain residuals.

    **Returns:** `(r, Jᵀ)`: r (N·T,) and the transposed Jacobian (5·n_visemes, N·T), whose rows are
    in the order of `jax.flatten_util.ravel_pytree` of a `Free`: ∂r/∂log P for α, θ←, θ→, c
    (n_visemes each), then ∂r/∂d. Transposed, because the solver's products (`Jᵀ·Jᵀᵀ`, `Jᵀ·r`, one
    Jacobian row per basis vector) then run over contiguous rows, twice as fast on a CPU.
    """
    r, values, rows = _jacobian_values(free, problem)
    r, values = r.reshape(-1), values.reshape(5, -1).T  # (N·T,), (N·T·K, 5)
    n_rows, k = r.shape[0], rows.shape[-1]
    n_v = len(_phones.VISEMES)
    index = (jnp.arange(n_rows, dtype=jnp.int32)[:, None] * n_v + rows.reshape(n_rows, k)).reshape(-1)
    jac = jnp.zeros((n_rows * n_v, 5), r.dtype).at[index].add(values, indices_are_sorted=False)
    return r, jac.reshape(n_rows, n_v, 5).transpose(2, 1, 0).reshape(5 * n_v, n_rows)


class Layout(eqx.Module):
    """Which visemes each sentence says, for the normal equations (`normal_equations`).

    **Fields:** `members` (N, V): the distinct visemes of every sentence's window slots, padded
    with n_visemes (V the most any sentence has, ≈ 18 on GRID against 40 in all); `slot`
    (N, T, K): where each windowed segment's viseme sits in its sentence's `members` (V for
    padding slots); `rows` (N, 5·V): the row of JᵀJ (order of a raveled `Free`) of each
    parameter of each member (5·n_visemes, a dropped row, for padding); `pairs` (N, (5·V)²): the
    flat index in the (5·n_visemes + 1)² normal matrix of each pair of them.
    """

    slot: jax.Array
    members: jax.Array
    rows: jax.Array
    pairs: jax.Array


def layout(win: Windows) -> Layout:
    """The `Layout` of concrete `Windows` (computed once, outside any trace, like the windows)."""
    rows, valid = np.asarray(win.blend.viseme), np.asarray(win.blend.valid)
    n_v = len(_phones.VISEMES)
    lists = [np.unique(r[ok]) for r, ok in zip(rows, valid, strict=True)]
    width = max([1, *(len(m) for m in lists)])
    members = np.full((len(lists), width), n_v, np.int32)
    slot = np.full(rows.shape, width, np.int32)
    for i, m in enumerate(lists):
        if len(m):
            members[i, : len(m)] = m
            pos = np.searchsorted(m, rows[i]).clip(max=len(m) - 1)
            slot[i] = np.where(valid[i] & (m[pos] == rows[i]), pos, width)
    m = 5 * n_v
    param_rows = np.arange(5)[None, :, None] * n_v + members[:, None, :]
    param_rows = np.where(members[:, None, :] < n_v, param_rows, m).reshape(len(lists), 5 * width)
    pairs = (param_rows[:, :, None] * (m + 1) + param_rows[:, None, :]).reshape(len(lists), -1)
    return Layout(*(jnp.asarray(a.astype(np.int32)) for a in (slot, members, param_rows, pairs)))


def penalty_gram(priors: Priors, weights) -> jax.Array:
    """PᵀP of the penalties (`penalties`), which are linear in the parameters, p = P·x with no
    constant term: their whole share of the normal equations is PᵀP and PᵀP·x."""
    zero, unravel = ravel_pytree(Free.zeros(weights.dtype))
    p = jax.jacfwd(lambda x: penalties(unravel(x), priors, weights))(zero)
    return p.T @ p


def normal_equations(free: Free, problem: Problem, lay: Layout, pen_gram: jax.Array | None = None,
                     ) -> tuple[jax.Array, jax.Array]:  # fmt: skip
    """JᵀJ and Jᵀr of one PC's `residuals` (data and penalties), without forming J.

    Each sentence's frames depend on the few visemes it says (`Layout`), so its part of J is a
    (T, 5·V) block: the derivatives of every windowed segment summed onto its sentence's viseme
    (one scatter), a small Gram matrix per sentence, then the sum of those onto the (5·n_visemes)²
    normal matrix (a second scatter). On GRID s1 that is 128 Gram matrices of 90 × 90 over 75
    frames against one of 200 × 200 over 9,600. The penalties' part is `penalty_gram`'s PᵀP (pass
    it as `pen_gram` to compute it once per solve rather than on every call) and PᵀP·x.

    **Returns:** `(JᵀJ, Jᵀr)`, (5·n_v, 5·n_v) and (5·n_v,), in the order of
    `jax.flatten_util.ravel_pytree` of a `Free`. Tested against `jax.jacfwd` of `residuals`.
    """
    r, values, _ = _jacobian_values(free, problem)
    n, t = r.shape
    width = lay.members.shape[1]
    n_v = len(_phones.VISEMES)
    index = (jnp.arange(n * t, dtype=jnp.int32).reshape(n, t, 1) * (width + 1) + lay.slot).reshape(-1)
    block = jnp.zeros((n * t * (width + 1), 5), r.dtype)
    block = block.at[index].add(values.reshape(5, -1).T, mode="promise_in_bounds")
    # (N, 5·V, T): rows parameter-major like a `Free`, frames contiguous for the products
    block = block.reshape(n, t, width + 1, 5)[:, :, :width].transpose(0, 3, 2, 1).reshape(n, 5 * width, t)
    gram = jnp.einsum("nat,nbt->nab", block, block)
    grad = jnp.einsum("nat,nt->na", block, r)
    m = 5 * n_v  # padding goes to row and column m, dropped
    jtj = (
        jnp.zeros((m + 1) ** 2, r.dtype)
        .at[lay.pairs.reshape(-1)]
        .add(gram.reshape(-1), mode="promise_in_bounds")
    )
    jtj = jtj.reshape(m + 1, m + 1)[:m, :m]
    jtr = (
        jnp.zeros(m + 1, r.dtype).at[lay.rows.reshape(-1)].add(grad.reshape(-1), mode="promise_in_bounds")[:m]
    )
    pen = penalty_gram(problem.priors, problem.weights) if pen_gram is None else pen_gram
    return jtj + pen, jtr + pen @ ravel_pytree(free)[0]


def data_residuals(free: Free, problem: Problem) -> jax.Array:
    """The data residuals (N·T,) of one PC: the blend minus the tracks, in spreads, zero on masked
    frames."""
    pred = predict_one(free, problem)
    return jnp.where(problem.batch.mask, (pred - problem.observed) / problem.spread, 0.0).reshape(-1)


def penalties(free: Free, priors: Priors, weights: jax.Array) -> jax.Array:
    """The hierarchical shrinkage of the module docstring, as residuals."""
    has = jnp.sum(weights, axis=1) > 0  # classes with a said member
    n_has = jnp.maximum(jnp.sum(has), 1).astype(free.u.dtype)
    class_mean = free.u @ weights.T  # (4, n_classes)
    overall = jnp.sum(jnp.where(has, class_mean, 0.0), axis=1) / n_has  # (4,)
    class_mean = jnp.where(has, class_mean, overall[:, None])
    pen = [
        jnp.sqrt(priors.shrink_global) * overall,
        jnp.sqrt(priors.shrink_class) * jnp.where(has, class_mean - overall[:, None], 0.0).reshape(-1),
        jnp.sqrt(priors.shrink_viseme) * (free.u - class_mean[:, CLASS_INDEX]).reshape(-1),
    ]
    if priors.fit_targets:
        pen.append(jnp.sqrt(priors.shrink_target) * free.d)
    return jnp.concatenate(pen)


def residuals(free: Free, problem: Problem) -> jax.Array:
    """Residual vector of one PC: data (N·T,) then penalties.

    Differentiating it in `free` (as optimistix does) uses the Jacobian of `data_jacobian`: a
    matrix product per direction instead of a pass through the blend.
    """
    pen = penalties(free, problem.priors, problem.weights)
    return jnp.concatenate([_structured_data(free, problem), pen])


def _instantiate(t, like):
    return jnp.zeros(jnp.shape(like), jnp.result_type(like)) if isinstance(t, SymbolicZero) else t


def _no_data_tangents(tangent: Problem, who: str) -> None:
    leaves = jax.tree_util.tree_leaves(tangent, is_leaf=lambda x: isinstance(x, SymbolicZero))
    if any(not isinstance(t, SymbolicZero) for t in leaves):
        raise NotImplementedError(f"{who}: derivatives in the data are not supported")


# the data residuals with the dense structured Jacobian as derivative (below)
_structured_data = jax.custom_jvp(data_residuals)


def _structured_data_jvp(primals, tangents):
    free, problem = primals
    _no_data_tangents(tangents[1], "residuals")
    r, jac_t = data_jacobian(free, problem)
    d_free = jax.tree_util.tree_map(_instantiate, tangents[0], free)
    return r, jnp.concatenate([d_free.u.reshape(-1), d_free.d]) @ jac_t


_structured_data.defjvp(_structured_data_jvp, symbolic_zeros=True)


def residuals_gathered(free: Free, problem: Problem) -> jax.Array:
    """`residuals` again, with a derivative that is cheap to linearise and to apply once.

    Its Jacobian–vector product gathers each windowed segment's derivatives at its viseme
    (`_jacobian_values`): what `jax.linearize` keeps is those values, one pass over the window, not
    the dense Jacobian of `residuals`' derivative. Materialising J through it costs a pass per
    parameter, so it is for solvers that only apply J: `fitting.solve.StructuredNormalDescent`
    (which forms JᵀJ with `normal_equations`) inside optimistix's trust region.
    """
    pen = penalties(free, problem.priors, problem.weights)
    return jnp.concatenate([_gathered_data(free, problem), pen])


# the same data residuals, the derivative applied by gathering (below)
_gathered_data = jax.custom_jvp(data_residuals)


def _gathered_data_jvp(primals, tangents):
    free, problem = primals
    _no_data_tangents(tangents[1], "residuals_gathered")
    d_free = jax.tree_util.tree_map(_instantiate, tangents[0], free)
    r, values, rows = _jacobian_values(free, problem)
    d = jnp.concatenate([d_free.u, d_free.d[None]])[:, rows]  # (5, N, T, K)
    return r.reshape(-1), jnp.sum(values * d, axis=(0, 3)).reshape(-1)


_gathered_data.defjvp(_gathered_data_jvp, symbolic_zeros=True)


def assemble(free: Free, priors: Priors, static_targets: np.ndarray, spread: np.ndarray):
    """All PCs' `DominanceParams` (n_visemes, k) and targets from stacked `Free` (trailing PC axis)."""
    fn = jax.vmap(lambda f, t, s: tables(f, priors, t, s), in_axes=(-1, -1, 0), out_axes=-1)
    p, targets = fn(free, jnp.asarray(static_targets), jnp.asarray(spread))
    return coarticulation.DominanceParams(*(p[i] for i in range(4))), targets


def predict(params: coarticulation.DominanceParams, targets, batch: Batch, *, half_window=None) -> jax.Array:
    """(N, T, k) coarticulated trajectories of every PC for a batch (the renderer's blend)."""
    hw = coarticulation.DEFAULT_HALF_WINDOW if half_window is None else half_window

    def one(segments, times):
        return coarticulation.blend(segments, targets, params, times, half_window=hw)

    return jax.vmap(one)(batch.segments, batch.times)


def baseline(kind: str, targets, batch: Batch) -> jax.Array:
    """(N, T, k) trajectories of a baseline: ``"linear"`` interpolation or the ``"step"`` (nearest viseme)."""
    fn = {"linear": coarticulation.linear, "step": coarticulation.step}[kind]
    return jax.vmap(lambda s, t: fn(s, targets, t))(batch.segments, batch.times)
