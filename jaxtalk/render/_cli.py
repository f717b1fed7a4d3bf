"""The command line: options, a TOML file of defaults, one job or a manifest of them."""

from __future__ import annotations

import argparse
import sys

from jaxtalk import _checks, _cli, _io
from jaxtalk.render._batch import run_manifest
from jaxtalk.render._jobs import (
    DEFAULTS,
    IO_FIELDS,
    JOB_FIELDS,
    Renderer,
    check_job,
    read_config,
)
from jaxtalk.render._settings import RenderSettings
from jaxtalk.render._synth import DEFAULT_MODE, MODES

DESCRIPTION = "text, recorded audio or an alignment → a talking-head video"


def _parser() -> argparse.ArgumentParser:
    p = _cli.Parser(prog="python -m jaxtalk.render", description=DESCRIPTION)
    src = p.add_argument_group("what to say (one of)")
    src.add_argument("--text", help="text to speak with the TTS engine")
    src.add_argument("--audio", help="your own recording; with --alignment or --transcript")
    src.add_argument("--alignment", help="phone alignment of --audio (.TextGrid, .lab, GRID .align)")
    src.add_argument("--transcript", help="what --audio says (force-aligned with pocketsphinx)")
    src.add_argument(
        "--manifest", help="a .csv or .jsonl of jobs, one output per row (fields as the options)"
    )
    batch = p.add_argument_group("where a manifest runs (default: in this process)")
    batch.add_argument("--workers", type=_checks.whole_argument(1, None, "a positive number of processes"),
                       metavar="N",
                       help="on a local Dask cluster of N processes (needs jaxtalk[dask])")  # fmt: skip
    batch.add_argument("--scheduler", metavar="ADDRESS",
                       help="on the running Dask cluster at ADDRESS, e.g. tcp://host:8786")  # fmt: skip
    p.add_argument("-o", "--out", help="output: .mp4 (with audio), .gif, or a folder for PNG frames")
    p.add_argument("--config", help="TOML file of defaults (see configs/render.toml)")
    p.add_argument("--head", help="head folder (default: the shipped GRID s1 head)")
    p.add_argument("--voice", help="espeak-ng voice (default en-us)")
    p.add_argument("--rate", type=int, help="speaking rate, words per minute (default 175)")
    p.add_argument("--fps", type=float, help="frames per second (default 25)")
    p.add_argument("--size", type=int, help="video height in pixels (default: the head's own, 256)")
    p.add_argument("--mode", help=f"frame synthesis: {DEFAULT_MODE} (default: footage for a head that keeps "
                   f"its takes, else samples), {', '.join(MODES)}")  # fmt: skip
    p.add_argument("--kernel", help="RBF kernel: imq (default), gaussian, tps")
    p.add_argument("--grid", help="coarse-grid stride in pixels, or auto (default)")
    p.add_argument("--params", help="coarticulation parameter file (python -m fitting), or 'uniform' "
                   "(default: the head's fitted parameters)")  # fmt: skip
    p.add_argument("--motion", help="head motion: natural (the speaker's own, default) or still")
    p.add_argument("--blinks", help="blinks: on (default) or off")
    p.add_argument(
        "--seed", type=int, help="seed of the blinks and motion (default 0): same seed, same video"
    )
    p.add_argument("--timeline", help="also write the phones and visemes with times (.json or .tsv)")
    p.add_argument("--wav", help="also write the audio as a WAV file")
    p.add_argument("--force", action="store_true",
                   help="overwrite existing outputs (a manifest run skips complete ones)")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    return p


def _settings(args, parser) -> dict:
    """The settings of every job: the options given, else --config's, else the built-in defaults."""
    values = dict(DEFAULTS)
    if args.config:
        values.update(read_config(args.config))  # a ValueError names the file: main prints it
    settings = {f: getattr(args, f) for f in JOB_FIELDS if f not in IO_FIELDS}
    for key, value in values.items():
        if settings[key] is None and value not in ("", 0):
            settings[key] = value
    return settings


def main(argv: list[str] | None = None) -> int:
    import warnings

    from jaxtalk.render import enable_compilation_cache

    # imageio-ffmpeg starts ffmpeg with subprocess (fork + exec at once): JAX's warning does not apply
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    _io.plain_warnings()
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        settings = _settings(args, parser)
    except ValueError as err:
        print(f"error: --config: {err}", file=sys.stderr)
        return 2
    if args.manifest:
        if args.text is not None or args.audio is not None or args.out:
            parser.error(
                "--manifest gives the inputs and outputs itself: no --text, --audio or --out with it"
            )
        try:
            RenderSettings.create(settings, prefix="--")
        except ValueError as err:
            parser.error(str(err))
        if args.workers is not None and args.scheduler is not None:
            parser.error("give --workers (a new local cluster) or --scheduler (a running one), not both")
        enable_compilation_cache()
        return _run_manifest(args, settings)
    if args.workers is not None or args.scheduler is not None:
        parser.error("--workers and --scheduler run a --manifest")
    try:
        job = check_job({**settings, **{f: getattr(args, f) for f in IO_FIELDS}}, flag="--")
    except ValueError as err:
        parser.error(str(err))
    enable_compilation_cache()
    try:
        with _cli.interruptible():
            line = Renderer().render(job, quiet=args.quiet)
    except KeyboardInterrupt:
        print("error: interrupted; no output written", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(line)
    return 0


def _run_manifest(args, settings: dict) -> int:
    try:
        with _cli.interruptible():
            summary = run_manifest(args.manifest, settings, workers=args.workers, scheduler=args.scheduler,
                                   quiet=args.quiet)  # fmt: skip
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # while the cluster was starting: no row had begun
        print("error: interrupted before any row began", file=sys.stderr)
        return 130
    failed = [row for row in summary.rows if row.status == "failed"]
    if summary.interrupted:
        print("error: interrupted; the unfinished rows were cancelled and left no files", file=sys.stderr)
    if not args.quiet or failed or summary.interrupted:
        print(summary.line(), file=sys.stderr if failed or summary.interrupted else sys.stdout)
    for row in failed:
        print(f"  failed {row.where}: {row.message}", file=sys.stderr)
    return 130 if summary.interrupted else 1 if failed else 0
