"""The fit: optimistix least squares over every PC's residuals, with the convergence reported."""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy as jsp
import lineax as lx
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from fitting import model as _model
from fitting.data import Batch, Sentence, make_batch
from jaxtalk import coarticulation

LINEAR_SOLVERS = ("structured", "cholesky", "qr")
SOLVERS = ("levenberg-marquardt", "gauss-newton", "bfgs", "gradient-descent")
PRECISIONS = ("float32", "float64")


class FitWarning(UserWarning):
    """A PC whose solve did not converge; its message gives the solver's result."""


class NormalCholesky(lx.AbstractLinearSolver):
    """Linear least squares min ‖A x − b‖ through the normal equations AᵀA x = Aᵀb, by Cholesky.

    What `lineax.Normal(lineax.Cholesky())` computes, arranged for a tall A given as a function
    (optimistix's damped Jacobian [J; √λ I], m ≈ 10,000 rows, n ≈ 200 columns): A is materialised
    as its transpose, one row of Aᵀ per basis vector, so that both AᵀA = Aᵀ(Aᵀ)ᵀ and Aᵀb are
    products over contiguous rows, which XLA's CPU matrix products run about twice as fast as the
    transposed ones. On GRID s1 a Levenberg–Marquardt step of one PC takes ~58 ms with it against
    ~66 ms with `lineax.Normal(lineax.Cholesky())`. A must have full column rank (the damping
    guarantees it; an undamped Gauss–Newton step on a rank-deficient Jacobian gives NaN, and the
    best iterate so far is kept).
    """

    def init(self, operator, options):
        del options
        if operator.out_size() < operator.in_size():
            raise ValueError("NormalCholesky: expected a tall operator (at least as many rows as columns)")
        template = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), operator.in_structure())
        flat, unravel = ravel_pytree(template)
        basis = jnp.eye(flat.size, dtype=flat.dtype)
        rows = jax.vmap(lambda e: ravel_pytree(operator.mv(unravel(e)))[0])(basis)  # Aᵀ, (n, m)
        factor, _ = jsp.linalg.cho_factor(rows @ rows.T)
        return rows, factor, template

    def compute(self, state, vector, options):
        del options
        rows, factor, template = state
        b, _ = ravel_pytree(vector)
        x = jsp.linalg.cho_solve((factor, False), rows @ b)
        return ravel_pytree(template)[1](x), lx.RESULTS.successful, {}

    def transpose(self, state, options):
        raise NotImplementedError("NormalCholesky solves least-squares problems forward only")

    def conj(self, state, options):
        raise NotImplementedError("NormalCholesky solves least-squares problems forward only")

    def assume_full_rank(self):
        return True


class _NormalState(eqx.Module):
    jtj: jax.Array
    jtr: jax.Array


class StructuredNormalDescent(optx.AbstractDescent):
    """optimistix's damped Newton (Levenberg–Marquardt) descent on normal equations formed from
    the fit's structure, once per accepted point.

    `optimistix.DampedNewtonDescent` solves [J; √λ I] δ = [r; 0] afresh at every step, each new λ
    included, which materialises J (a product with the identity, as optimistix hands the linear
    solver a function) and forms JᵀJ again. This descent forms JᵀJ and Jᵀr when the solver accepts
    a point (`fitting.model.normal_equations`, from the per-sentence blocks of J, never J itself)
    and solves (JᵀJ + λI) δ = Jᵀr by Cholesky for each λ the trust region tries: the same steps
    (the same λ = 1/step size), to rounding. It holds the problem's data, so it is made for one
    PC's solve (`SolverOptions.make` with `structure`).
    """

    problem: _model.Problem
    layout: _model.Layout
    pen_gram: jax.Array

    def init(self, y, f_info_struct):
        del f_info_struct
        flat = ravel_pytree(y)[0]
        return _NormalState(jnp.zeros((flat.size, flat.size), flat.dtype), jnp.zeros_like(flat))

    def query(self, y, f_info, state):
        del f_info, state
        return _NormalState(*_model.normal_equations(y, self.problem, self.layout, self.pen_gram))

    def step(self, step_size, state):
        # λ = 1/step size, as optimistix's `damped_newton_step` (with its guard for tiny steps)
        dtype = state.jtj.dtype
        step_size = step_size.astype(dtype)
        ok = step_size > jnp.finfo(dtype).eps
        lam = jnp.where(ok, 1 / jnp.where(ok, step_size, 1), jnp.finfo(dtype).max)
        a = state.jtj + lam * jnp.eye(state.jtj.shape[0], dtype=dtype)
        x = jsp.linalg.cho_solve(jsp.linalg.cho_factor(a), state.jtr)
        unravel = ravel_pytree(_model.Free.zeros(dtype))[1]
        return unravel(-x), optx.RESULTS.successful


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """How the least-squares problems are solved.

    - `solver`: ``"levenberg-marquardt"`` (default), ``"gauss-newton"``, ``"bfgs"`` or
      ``"gradient-descent"`` (first-order; uses `learning_rate`).
    - `rtol`, `atol`: optimistix's tolerances: a solve ends when both the step in the parameters
      (log-offsets, so 1e-4 is a relative change of 0.01 %) and the change in every residual are
      below atol + rtol·|value|, measured with `norm`: ``"rms"`` (default: the root mean square
      over all parameters and over all residuals) or ``"max"`` (every one of them, much stricter:
      weakly determined parameters then keep a solve going long after the cost has settled).
    - `max_steps`: the most iterations per PC.
    - `precision`: ``"float32"`` (default) or ``"float64"``, the arithmetic of the solves, whatever
      `jax_enable_x64` says outside them. On GRID s1 single precision takes the same 712 steps to
      the same cost (41,504.6, summed over 13 PCs) in 0.54–0.55× the time: the residuals are in
      units of the tracks' spread, and the damped normal matrices that are factorised are
      200 × 200.
    - `linear_solver`: ``"structured"`` (default: the normal equations from the fit's structure,
      formed once per accepted point, `StructuredNormalDescent`; Levenberg–Marquardt only, and
      Gauss–Newton falls back to ``"cholesky"``), ``"cholesky"`` (normal equations of the
      materialised Jacobian, `NormalCholesky`) or ``"qr"`` (steadier on ill-conditioned
      problems), for Levenberg–Marquardt and Gauss–Newton.
    """

    solver: str = "levenberg-marquardt"
    rtol: float = 1e-2
    atol: float = 1e-3
    max_steps: int = 200
    learning_rate: float = 1e-3
    linear_solver: str = "structured"
    norm: str = "rms"
    precision: str = "float32"

    @property
    def dtype(self):
        """The float dtype of the solves."""
        return jnp.float32 if self.precision == "float32" else jnp.float64

    @property
    def uses_structure(self) -> bool:
        """Whether the solve forms its normal equations from the fit's structure."""
        return self.solver == "levenberg-marquardt" and self.linear_solver == "structured"

    def make(self, structure: StructuredNormalDescent | None = None):
        """The optimistix solver; with `structure` (one PC's `StructuredNormalDescent`), the
        structured descent can be used."""
        if self.solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if not (self.rtol > 0 and self.atol > 0 and self.max_steps >= 1):
            raise ValueError("rtol, atol: expected > 0; max_steps: expected ≥ 1")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.norm not in ("rms", "max"):
            raise ValueError(f"norm: expected 'rms' or 'max', got {self.norm!r}")
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ValueError(
                f"linear_solver: expected one of {', '.join(LINEAR_SOLVERS)}, got {self.linear_solver!r}"
            )
        lin = lx.QR() if self.linear_solver == "qr" else NormalCholesky()
        norm = optx.rms_norm if self.norm == "rms" else optx.max_norm
        tol = dict(rtol=self.rtol, atol=self.atol, norm=norm)
        structured = self.uses_structure and structure is not None
        inner = {
            "levenberg-marquardt": lambda: (
                _structured_lm(tol, structure)
                if structured
                else optx.LevenbergMarquardt(**tol, linear_solver=lin)
            ),
            "gauss-newton": lambda: optx.GaussNewton(**tol, linear_solver=lin),
            "bfgs": lambda: optx.BFGS(**tol),
            "gradient-descent": lambda: optx.GradientDescent(self.learning_rate, **tol),
        }[self.solver]()
        # Keep the best iterate: a solve that wanders off returns the last good parameters.
        if isinstance(inner, optx.AbstractMinimiser):
            return optx.BestSoFarMinimiser(inner)
        return optx.BestSoFarLeastSquares(inner)


def _structured_lm(tol: dict, structure: StructuredNormalDescent):
    """optimistix's Levenberg–Marquardt (its classical trust region, its termination) with the
    structured descent in place of `DampedNewtonDescent`."""
    lm = optx.LevenbergMarquardt(**tol)
    return eqx.tree_at(lambda s: s.descent, lm, structure)


@dataclasses.dataclass(frozen=True)
class PCResult:
    """How the solve of one PC ended."""

    pc: int
    converged: bool
    message: str  # optimistix's result, "" when successful
    steps: int
    initial_cost: float  # ½‖r‖² at the start
    final_cost: float


@dataclasses.dataclass(frozen=True)
class Fit:
    """The fitted parameters with the convergence information of every PC.

    **Fields:**

    - `params`: `DominanceParams` (n_visemes, k).
    - `targets`: (n_visemes, k) fitted targets (the static ones where `fit_targets` is off).
    - `static_targets`: (n_visemes, k) the head's targets.
    - `free`: the unconstrained solution (stacked over PCs).
    - `results`: a `PCResult` per PC.
    - `seconds`: wall time of the solves (compilation included).
    """

    params: coarticulation.DominanceParams
    targets: np.ndarray
    static_targets: np.ndarray
    free: _model.Free
    results: tuple[PCResult, ...]
    seconds: float
    priors: _model.Priors

    @property
    def converged(self) -> bool:
        return all(r.converged for r in self.results)


def head_targets(head) -> np.ndarray:
    """(n_visemes, k) PC coordinates of every viseme's points (borrowed visemes filled in)."""
    model = head.shape_model
    pts = head.stack_points().reshape(len(head.stack_points()), -1)
    return np.asarray(model.project(pts.astype(np.float64)), np.float64)


def spreads(batch: Batch) -> np.ndarray:
    """(k,) standard deviation of each PC over the batch's tracked frames (the residuals' unit)."""
    obs = np.asarray(batch.observed)[np.asarray(batch.mask)]
    return np.maximum(obs.std(axis=0), 1e-6)


def _cost(free, problem):
    r = _model.residuals(free, problem)
    return 0.5 * jnp.sum(r * r)


@functools.partial(jax.jit, static_argnums=(0,))
def solve_one(options: SolverOptions, y0: _model.Free, problem: _model.Problem,
              lay: _model.Layout | None = None):  # fmt: skip
    """One PC's solve, jitted: each PC is its own problem (see `fitting.model`), solved in turn so
    that every solve stops when it converges rather than when the slowest PC does. With a `Layout`
    and the structured option, the descent forms the normal equations itself and J is only ever
    applied (`fitting.model.residuals_gathered`).

    **Returns:** `(value, code, steps, initial_cost, final_cost)` as arrays.
    """
    if options.uses_structure and lay is not None:
        pen_gram = _model.penalty_gram(problem.priors, problem.weights)  # once per solve, not per step
        solver = options.make(StructuredNormalDescent(problem, lay, pen_gram))
        fn = _model.residuals_gathered
    else:
        solver, fn = options.make(), _model.residuals
    sol = optx.least_squares(fn, solver, y0, problem, max_steps=options.max_steps, throw=False)
    return sol.value, sol.result._value, sol.stats["num_steps"], _cost(y0, problem), _cost(sol.value, problem)


def _to_host(free: _model.Free) -> _model.Free:
    """A `Free` of float64 NumPy arrays."""
    return jax.tree_util.tree_map(lambda a: np.asarray(a, np.float64), free)


def in_precision(tree, dtype):
    """The floating-point leaves of a pytree in `dtype` (the others as they are)."""

    def one(a):
        return jnp.asarray(a, dtype) if jnp.issubdtype(jnp.result_type(a), jnp.floating) else jnp.asarray(a)

    return jax.tree_util.tree_map(one, tree)


def solve_pc(options: SolverOptions, y0: _model.Free, problem: _model.Problem,
             lay: _model.Layout | None = None):  # fmt: skip
    """One PC's solve in `options.precision`, whatever `jax_enable_x64` says outside it.

    **Returns:** `(value, code, steps, initial_cost, final_cost)`, the value a `Free` of float64
    NumPy arrays, the rest Python numbers (code 0: converged).
    """
    with jax.enable_x64(options.precision == "float64"):
        y0, problem = in_precision((y0, problem), options.dtype)
        value, code, steps, c0, c1 = jax.block_until_ready(solve_one(options, y0, problem, lay))
        return _to_host(value), int(code), int(steps), float(c0), float(c1)


def seen_visemes(batch: Batch) -> np.ndarray:
    """(n_visemes,) bool: visemes said at least once in the batch."""
    v = np.asarray(batch.segments.viseme)[np.asarray(batch.segments.mask)]
    seen = np.zeros(len(_model.CLASS_INDEX), bool)
    seen[v] = True
    return seen


def fit_coarticulation(
    sentences: Sequence[Sentence] | Batch,
    head,
    *,
    priors: _model.Priors | None = None,
    options: SolverOptions | None = None,
    init: _model.Free | None = None,
    progress: Callable[[str], None] | None = None,
) -> Fit:
    """Fit α, θ←, θ→, c (and optionally the targets) of every viseme × PC to lip tracks.

    **Arguments:**

    - `sentences`: the training tracks (`fitting.load_tracks`), or a `Batch` made from them.
    - `head`: the `jaxtalk.head.Head` whose shape model and viseme targets are used.
    - `priors`: starting values and shrinkage (`fitting.model.Priors`).
    - `options`: the solver (`SolverOptions`); Levenberg–Marquardt by default.
    - `init`: unconstrained starting point (stacked `Free`), default the priors' values.

    **Returns:** a `Fit`. PCs whose solve did not converge are reported in `Fit.results` and with a
    `FitWarning`; their parameters are the best iterate seen (the start if every step was worse),
    never NaN.
    """
    priors = priors or _model.Priors()
    options = options or SolverOptions()
    options.make()  # validate before any tracing
    model = head.shape_model
    batch = sentences if isinstance(sentences, Batch) else make_batch(sentences, model)
    k = model.n_components
    if batch.observed.shape[-1] != k:
        raise ValueError(f"sentences: the batch has {batch.observed.shape[-1]} PCs, the head's model has {k}")
    static = head_targets(head)
    spread = spreads(batch)
    if init is None:
        z = _model.Free.zeros()
        init = jax.tree_util.tree_map(lambda a: jnp.repeat(a[..., None], k, axis=-1), z)
    weights = jnp.asarray(_model.class_weights(seen_visemes(batch)))
    t0 = time.perf_counter()
    win = _model.windows(batch, priors.half_window)  # the same for every PC and step
    lay = _model.layout(win) if options.uses_structure else None
    if progress:
        progress(f"fitting {k} PCs on {batch.times.shape[0]} sentences ({batch.n_frames} frames) "
                 f"with {options.solver}")  # fmt: skip
    values, results = [], []
    for p in range(k):
        y0 = jax.tree_util.tree_map(lambda a, p=p: a[..., p], init)
        problem = _model.Problem(priors, static[:, p], spread[p], batch.observed[..., p], win, weights)
        value, code, steps, c0, c1 = solve_pc(options, y0, problem, lay)
        finite = all(bool(np.all(np.isfinite(x))) for x in jax.tree_util.tree_leaves(value))
        good = finite and bool(np.isfinite(c1))
        if not good:  # cannot happen with BestSoFar unless the start itself is bad: keep the start
            value, c1 = _to_host(y0), c0
        message = _message(code)
        ok = code == 0 and good
        results.append(PCResult(p, ok, message, int(steps), float(c0), float(c1)))
        values.append(value)
        if progress:
            progress(f"  PC {p}: {int(steps)} steps, cost {float(c0):.4g} → {float(c1):.4g}"
                     + ("" if ok else f" (not converged: {message or 'non-finite cost'})"))  # fmt: skip
        if not ok:
            warnings.warn(
                f"PC {p}: the {options.solver} solve did not converge ({message or 'non-finite cost'}) "
                f"after {int(steps)} steps; keeping the best parameters seen (cost {float(c1):.4g}, "
                f"start {float(c0):.4g})",
                FitWarning,
                stacklevel=2,
            )
    value = jax.tree_util.tree_map(lambda *xs: np.stack(xs, axis=-1), *values)
    seconds = time.perf_counter() - t0
    params, targets = _model.assemble(value, priors, static, spread)
    return Fit(params, np.asarray(targets), static, value, tuple(results), seconds, priors)


def _message(code: int) -> str:
    """optimistix's message for a result code ("" for success), first sentence only."""
    if code == 0:
        return ""
    items = getattr(optx.RESULTS, "_name_to_item", {})  # equinox enumerations keep no public index
    for name, item in items.items():
        if int(item._value) == code:
            text = optx.RESULTS[item] or name
            return f"{name}: {text.split(chr(10))[0]}"
    return f"optimistix result {code}"
