"""Fitting speed: optimistix against scipy.optimize.least_squares on the same residuals.

Both solve the same per-PC problems (`fitting.model.residuals`) from the same start. optimistix's
Levenberg–Marquardt runs as `fitting` runs it (the default: float32, the normal equations JᵀJ from
the fit's per-sentence structure, `fitting.solve.StructuredNormalDescent`), then in float64, then
with optimistix's own damped Newton descent on the materialised Jacobian
(`fitting.solve.NormalCholesky`), then with a looser and with a tighter tolerance. scipy gets the
dense structured JAX Jacobian (`fitting.model.data_jacobian` and the penalties' own), jitted, the
cheapest dense J there is, as its solvers need J itself; its functions are evaluated in float64
and, in further rows, in float32 (scipy's own arithmetic is float64 either way). Prints wall time
(compilation included for optimistix, excluded for scipy's jitted functions, which are warmed up
first — in scipy's favour) and the final cost ½‖r‖² summed over the PCs.

    python benchmarks/fit.py --tracks TRACKS/ [--sentences 160] [--pcs 14] [--profile]

``--profile`` instead times one Levenberg–Marquardt solve of PC 0 (the default options) under
JAX's profiler and prints the operations that take the most time per step (XLA's own trace), then
exits.

The tracks come from ``python -m jaxtalk.capture build --grid ../shared/data/grid_s1 --out HEAD
--tracks TRACKS``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

import fitting  # noqa: E402
from fitting import model as M  # noqa: E402
from fitting import solve as S  # noqa: E402
from jaxtalk import phones  # noqa: E402
from jaxtalk.head import load_default  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", required=True)
    ap.add_argument("--sentences", type=int, default=None, help="first N (default: all, 80 %% fitted)")
    ap.add_argument("--pcs", type=int, default=None, help="fit only the first K PCs")
    ap.add_argument("--profile", action="store_true", help="profile one PC's solve and exit")
    args = ap.parse_args()
    warnings.simplefilter("ignore", fitting.TrackWarning)
    head = load_default()
    sentences = fitting.load_tracks(args.tracks, n_points=22)[: args.sentences]
    train, _ = fitting.split(sentences, 0.2)
    batch = fitting.make_batch(train, head.shape_model, rest=head.shape(phones.SILENCE))
    k = args.pcs or head.shape_model.n_components
    print(f"{len(train)} sentences, {batch.n_frames} frames, {k} PCs, {jax.device_count()} CPU device(s)")

    priors, options = M.Priors(), S.SolverOptions()
    static, spread = S.head_targets(head), S.spreads(batch)
    weights = jnp.asarray(M.class_weights(S.seen_visemes(batch)))
    win = M.windows(batch, priors.half_window)  # computed once, as fit_coarticulation does
    if args.profile:
        profile(options, M.Problem(priors, jnp.asarray(static[:, 0]), jnp.asarray(spread[0]),
                                   batch.observed[..., 0], win, weights))  # fmt: skip
        return

    lay = M.layout(win)
    optx_rows = []
    for label, opts in (
        ("structured normal equations, float32: the default", options),
        ("the same in float64", S.SolverOptions(precision="float64")),
        ("float32, optimistix's descent on the materialised J", S.SolverOptions(linear_solver="cholesky")),
        ("float32, rtol 2e-2 (stops sooner)", S.SolverOptions(rtol=2e-2)),
        ("float32, rtol 1e-3, atol 1e-4 (stops later)", S.SolverOptions(rtol=1e-3, atol=1e-4, max_steps=999)),
    ):
        t0 = time.perf_counter()
        results = []
        for p in range(k):
            problem = M.Problem(priors, static[:, p], spread[p], batch.observed[..., p], win, weights)
            results.append(S.solve_pc(opts, M.Free.zeros(), problem, lay))
        t = time.perf_counter() - t0
        optx_rows.append((label, t, sum(r[4] for r in results), sum(r[2] for r in results)))
    t_optx = optx_rows[0][1]

    from scipy.optimize import least_squares

    def make(p, dtype):
        """scipy's residual and Jacobian functions of PC p, evaluated by JAX in `dtype` (scipy's
        own arithmetic is float64 either way)."""
        unravel = ravel_pytree(M.Free.zeros(dtype))[1]
        a = S.in_precision(
            M.Problem(priors, static[:, p], spread[p], batch.observed[..., p], win, weights), dtype
        )
        fun = jax.jit(lambda x: M.residuals(unravel(x), a))

        @jax.jit
        def jac(x):
            # the dense structured Jacobian as it is built (`data_jacobian`), not through
            # `jax.jacfwd`, which would multiply it by the identity first: in scipy's favour
            _, jac_t = M.data_jacobian(unravel(x), a)
            penalty = jax.jacfwd(lambda z: M.penalties(unravel(z), priors, a.weights))(x)
            return jnp.concatenate([jac_t.T, penalty])

        def call(f, x):
            with jax.enable_x64(dtype == jnp.float64):
                return np.asarray(f(jnp.asarray(x, dtype)), np.float64)

        return (lambda x: call(fun, x)), (lambda x: call(jac, x))

    x0 = np.asarray(ravel_pytree(M.Free.zeros())[0])
    rows = []
    f32, f64 = jnp.float32, jnp.float64
    for method, dtype in (("trf", f64), ("lm", f64), ("trf", f32), ("lm", f32)):
        fns = [make(p, dtype) for p in range(k)]
        for fun, jac in fns:  # warm up: compile outside the timing
            fun(x0), jac(x0)
        t0 = time.perf_counter()
        cost, nfev = 0.0, 0
        for fun, jac in fns:
            # ftol: relative cost change, the cost settles as in optimistix's rtol = 1e-2
            res = least_squares(fun, x0, jac=jac, method=method, xtol=1e-8, ftol=1e-4)
            cost += float(res.cost)
            nfev += int(res.nfev)
        name = {"trf": "trf", "lm": "lm, MINPACK"}[method]
        label = f"scipy least_squares ({name}), JAX functions in {jnp.dtype(dtype).name}"
        rows.append((label, time.perf_counter() - t0, cost, nfev))

    print()
    print("| solver | wall s | final cost | steps / evaluations | time vs optimistix |")
    print("|---|---|---|---|---|")
    for label, t, c, n in optx_rows:
        print(f"| optimistix Levenberg–Marquardt, {label} (incl. compile) | {t:.1f} | {c:.1f} | {n} "
              f"| {t / t_optx:.1f}× |")  # fmt: skip
    for name, t, c, n in rows:
        print(f"| {name} | {t:.1f} | {c:.1f} | {n} | {t / t_optx:.1f}× |")


def profile(options, problem, top: int = 12) -> None:
    """Per-step time of the operations of one PC's solve, from a trace of JAX's profiler."""
    lay = M.layout(problem.batch)
    import collections
    import gzip
    import json
    import tempfile
    from pathlib import Path

    def solve():
        return S.solve_pc(options, M.Free.zeros(), problem, lay)

    solve()  # compile outside the trace
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            steps = solve()[2]
        wall = time.perf_counter() - t0
        trace = next(Path(tmp).rglob("perfetto_trace.json.gz"))
        events = json.load(gzip.open(trace))["traceEvents"]
    total = collections.Counter()
    for e in events:
        name = e.get("name", "")
        # XLA's operations (fusions, dots, scatters, custom calls), not the runtime's own spans
        if e.get("ph") == "X" and not name.startswith(("$", "Thunk", "Slinky", "Pjit", "while", "cond")):
            total[name] += e.get("dur", 0)
    with jax.enable_x64(options.precision == "float64"):  # the program `solve_pc` runs
        y0, cast = S.in_precision((M.Free.zeros(), problem), options.dtype)
        hlo = S.solve_one.lower(options, y0, cast, lay).compile().as_text()
    print(f"PC 0: {steps} steps in {wall:.2f} s under the profiler ({1e3 * wall / steps:.1f} ms per step)")
    print("| operation | result | from | ms per step |")
    print("|---|---|---|---|")
    for name, us in total.most_common(top):
        shape, origin = _describe(hlo, name)
        print(f"| {name} | {shape} | {origin} | {us / 1e3 / steps:.2f} |")


def _describe(hlo: str, name: str) -> tuple[str, str]:
    """The result type of an HLO instruction and the JAX operation it came from (its metadata)."""
    import re

    m = re.search(r"%" + re.escape(name) + r" = (\S+) .*", hlo)
    if not m:
        return "", ""
    origin = re.search(r'op_name="([^"]+)"', m.group(0))
    # the metadata names the traced call stack; its last two parts say what the operation was
    tail = "/".join(origin.group(1).split("/")[-2:]) if origin else ""
    return m.group(1), tail


if __name__ == "__main__":
    main()
