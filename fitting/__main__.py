"""``python -m fitting``: fit coarticulation parameters to lip tracks and evaluate them held out.

    python -m fitting --tracks TRACKS/ --out params.npz [--head PATH] [--config configs/fit.toml]
                      [--plots DIR] [--sentences N] [--solver NAME] [--max-steps N]
                      [--precision float32|float64] [-q] [--force]

Prints the held-out table and writes the parameter file that ``python -m jaxtalk.render --params``
reads (with the table in its ``info``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tomllib
import warnings
from pathlib import Path

from fitting import model as _model
from fitting.context import ContextOptions, fit_context
from fitting.data import load_tracks, make_batch, split
from fitting.evaluate import articulation, evaluate
from fitting.solve import LINEAR_SOLVERS, PRECISIONS, SOLVERS, SolverOptions, fit_coarticulation
from fitting.units import UnitOptions, fit_units
from jaxtalk import _cli, _io
from jaxtalk import phones as _phones
from jaxtalk.coarticulation import Articulation, Context, FittedParams, Units

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "fit.toml"


def _parser() -> argparse.ArgumentParser:
    p = _cli.Parser(prog="python -m fitting", description=__doc__.split("\n")[0])
    p.add_argument(
        "--tracks", required=True, help="folder of lip tracks (python -m jaxtalk.capture build --tracks)"
    )
    p.add_argument("--out", required=True, help="parameter file to write (.npz)")
    p.add_argument("--head", default=None, help="head folder (default: the shipped head)")
    p.add_argument("--config", default=None, help="TOML of defaults (default: configs/fit.toml)")
    p.add_argument("--plots", default=None, help="folder for dominance.png and sentence.png")
    p.add_argument("--report", default=None, help="write the held-out figures as JSON here")
    p.add_argument("--sentences", type=int, default=None, help="use only the first N sentences (quick runs)")
    p.add_argument("--held-out", type=float, default=None, help="fraction held out (default 0.2)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--solver", choices=SOLVERS, default=None)
    p.add_argument("--linear-solver", choices=LINEAR_SOLVERS, default=None)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--precision", choices=PRECISIONS, default=None, help="arithmetic of the solves")
    p.add_argument("--no-targets", action="store_true", help="keep the head's static targets")
    p.add_argument("--no-context", action="store_true", help="fit no phone-context correction")
    p.add_argument("--no-units", action="store_true", help="keep no triphone units (nor with --no-context)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    return p


_NO_OVERRIDES = argparse.Namespace(
    solver=None, linear_solver=None, max_steps=None, precision=None, no_targets=False
)


def read_config(path: str | None) -> dict:
    """The fit's config file (TOML; `configs/fit.toml` when `path` is None), checked: its keys, the
    types of its values, and the solver and priors they make. A `ValueError` names the file."""
    file = Path(path) if path else DEFAULT_CONFIG
    if not file.is_file():
        if path:
            raise ValueError(f"--config {file}: no such file")
        return {}
    try:
        cfg = tomllib.loads(file.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(f"--config {file}: not a text file in UTF-8 (byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--config {file}: not valid TOML ({err})") from None
    known = {"held_out", "seed", "rest_offset", "solver", "priors", "context", "units"}
    unknown = set(cfg) - known
    if unknown:
        raise ValueError(f"--config {file}: unknown keys {', '.join(sorted(unknown))}")
    held_out, seed = cfg.get("held_out", 0.2), cfg.get("seed", 0)
    if isinstance(held_out, bool) or not isinstance(held_out, int | float) or not 0 < held_out < 1:
        raise ValueError(f"--config {file}: held_out: expected a fraction between 0 and 1, got {held_out!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"--config {file}: seed: expected a non-negative integer, got {seed!r}")
    if not isinstance(cfg.get("rest_offset", True), bool):
        raise ValueError(f"--config {file}: rest_offset: expected true or false")
    for table in ("solver", "priors", "context", "units"):
        if not isinstance(cfg.get(table, {}), dict):
            raise ValueError(f"--config {file}: {table}: expected a table [{table}]")
    try:
        solver_options(cfg)
        context_options(cfg, False)
        unit_options(cfg, False)
    except ValueError as err:
        raise ValueError(f"--config {file}: {err}") from None
    return cfg


def solver_options(
    cfg: dict, args: argparse.Namespace = _NO_OVERRIDES
) -> tuple[SolverOptions, _model.Priors]:
    """The solver's options and the priors of the config `cfg` (`read_config`), with the command
    line's overrides in `args` (none by default)."""
    sol = dict(cfg.get("solver", {}))
    name = args.solver or sol.pop("name", "levenberg-marquardt")
    sol.pop("name", None)
    if args.linear_solver:
        sol["linear_solver"] = args.linear_solver
    if args.max_steps is not None:
        sol["max_steps"] = args.max_steps
    if args.precision:
        sol["precision"] = args.precision
    try:
        options = SolverOptions(solver=name, **sol)
        priors = dict(cfg.get("priors", {}))
        if args.no_targets:
            priors["fit_targets"] = False
        pri = _model.Priors(**priors)
    except TypeError as err:
        raise ValueError(f"config: {err}") from None
    options.make()
    return options, pri


def context_options(cfg: dict, disabled: bool) -> ContextOptions:
    """The ``[context]`` table of a config as `ContextOptions` (`disabled`: --no-context)."""
    return _table(cfg, "context", ContextOptions, disabled)


def unit_options(cfg: dict, disabled: bool) -> UnitOptions:
    """The ``[units]`` table of a config as `UnitOptions` (`disabled`: --no-units)."""
    return _table(cfg, "units", UnitOptions, disabled)


def _table(cfg: dict, name: str, options, disabled: bool):
    table = dict(cfg.get(name, {}))
    if disabled:
        table["enabled"] = False
    try:
        return options(**table)
    except TypeError as err:
        raise ValueError(f"{name}: {err}") from None


@dataclasses.dataclass(frozen=True)
class Corrections:
    """What is fitted after the dominance, in the order the renderer applies it: the phone-context
    `context`, the triphone `units` (None where not fitted) and the articulation, measured on the
    blend alone (`plain`), with the context (`restored`) and with both (`final`, the file's)."""

    plain: Articulation
    context: Context | None
    restored: Articulation
    units: Units | None
    final: Articulation


def fit_corrections(fit, train, head, ctx_options: ContextOptions, u_options: UnitOptions, *,
                    rest_offset: bool = True) -> Corrections:  # fmt: skip
    """The `Corrections` of `fit` on its training tracks `train`; the units draw the corrected
    blend, so there are none without the context."""
    plain = articulation(fit, train, head, rest_offset=rest_offset)
    context, restored = None, plain
    if ctx_options.enabled:
        context = fit_context(fit, train, head, options=ctx_options, rest_offset=rest_offset)
        restored = articulation(fit, train, head, rest_offset=rest_offset, context=context)
    units, final = None, restored
    if u_options.enabled and context is not None:
        units = fit_units(train, head, options=u_options, rest_offset=rest_offset)
        final = articulation(fit, train, head, rest_offset=rest_offset, context=context, units=units)
    return Corrections(plain, context, restored, units, final)


def params_file(fit, head, priors: _model.Priors, info: dict, corrections: Corrections) -> FittedParams:
    """The parameter file of `fit` and its `corrections` for `head` (the targets where they were
    fitted)."""
    model = head.shape_model
    targets = fit.targets if priors.fit_targets else None
    c = corrections
    return FittedParams(fit.params, model.mean, model.components, head.size, targets, info, c.final,
                        c.context, c.units)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    say = (lambda *_: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    try:
        import jax

        # the data, the evaluation and the file in float64; the solves in the configured precision
        jax.config.update("jax_enable_x64", True)
        from jaxtalk.head import Head, load_default

        cfg = read_config(args.config)
        options, priors = solver_options(cfg, args)
        ctx_options = context_options(cfg, args.no_context)
        u_options = unit_options(cfg, args.no_units)
        with _io.Outputs(overwrite=args.force) as outputs:
            # every output claimed before any work; they appear together when the fit is done
            out = outputs.file(args.out, "--out")
            report = outputs.file(args.report, "--report") if args.report else None
            plots = outputs.folder(args.plots, "--plots", parents=True) if args.plots else None
            # its own parameter file is not needed (and is refused when the head was rebuilt)
            head = Head.load(args.head, fitted=False) if args.head else load_default(fitted=False)
            held_out = args.held_out if args.held_out is not None else cfg.get("held_out", 0.2)
            seed = args.seed if args.seed is not None else cfg.get("seed", 0)
            rest_offset = bool(cfg.get("rest_offset", True))
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                sentences = load_tracks(args.tracks, n_points=head.shape_model.n_points)
            for w in caught:
                print(f"warning: {w.message}", file=sys.stderr)
            if args.sentences is not None:
                if args.sentences < 2:
                    raise ValueError("--sentences: expected at least 2 (one to fit, one to hold out)")
                sentences = sentences[: args.sentences]
            train, test = split(sentences, held_out, seed=seed)
            if not test:
                raise ValueError("--held-out: no sentence held out; the evaluation needs at least one")
            rest = head.shape(_phones.SILENCE) if rest_offset else None
            batch = make_batch(train, head.shape_model, rest=rest)
            say(f"{len(train)} sentences to fit, {len(test)} held out; head {head.name!r} "
                f"({head.shape_model.n_components} PCs)")  # fmt: skip
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                fit = fit_coarticulation(batch, head, priors=priors, options=options, progress=say)
            for w in caught:
                print(f"warning: {w.message}", file=sys.stderr)
            steps = [r.steps for r in fit.results]
            say(f"solved in {fit.seconds:.1f} s; steps per PC {min(steps)}–{max(steps)}; "
                f"{sum(r.converged for r in fit.results)}/{len(fit.results)} PCs converged")  # fmt: skip
            c = fit_corrections(fit, train, head, ctx_options, u_options, rest_offset=rest_offset)
            ev = evaluate(fit, test, head, rest_offset=rest_offset, articulation=c.restored,
                          context=c.context, plain_articulation=c.plain, units=c.units,
                          units_articulation=c.final)  # fmt: skip
            table = ev.table()
            if not args.quiet:
                print(table)
            info = {
                "head": head.name,
                "tracks": str(Path(args.tracks).name),
                "fitted_on": [s.name for s in train],
                "held_out": [s.name for s in test],
                "solver": options.solver,
                "precision": options.precision,
                "seconds": round(fit.seconds, 2),
                "converged": [r.converged for r in fit.results],
                "steps": steps,
                "rest_offset": rest_offset,
                "priors": {k: getattr(priors, k) for k in priors.__dataclass_fields__},
                "context": {k: getattr(ctx_options, k) for k in ctx_options.__dataclass_fields__},
                "units": {k: getattr(u_options, k) for k in u_options.__dataclass_fields__},
                "held_out_figures": {
                    r.name: {
                        "rmse_px": r.rmse_px,
                        "gap_correlation": r.gap_correlation,
                        "gain": r.gain,
                        "mean_opening": r.mean_opening,
                    }
                    for r in ev.rows
                },
            }
            params_file(fit, head, priors, info, c).save(out)
            if report is not None:
                report.write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
            if plots is not None:
                from fitting import plots as _plots

                _plots.plot_dominance(fit, plots / "dominance.png")
                _plots.plot_sentence(fit, test[0], head, plots / "sentence.png", rest_offset=rest_offset)
        say(f"wrote {args.out}")
        if args.plots:
            say(f"wrote {Path(args.plots) / 'dominance.png'} and {Path(args.plots) / 'sentence.png'}")
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
