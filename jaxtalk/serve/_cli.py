"""The command line: ``python -m jaxtalk.serve [--host 127.0.0.1] [--port 8000] [--head …]``."""

from __future__ import annotations

import argparse
import sys

from jaxtalk import _checks, _cli

DESCRIPTION = "the talking head live in a browser: a page that speaks as you type, and its HTTP API"


_positive = _checks.whole_argument(1, None, "a positive whole number")
_count = _checks.whole_argument(0, None, "a whole number ≥ 0")
_port = _checks.whole_argument(1, 65535, "a port number 1 … 65535")


def _parser() -> argparse.ArgumentParser:
    from jaxtalk.serve._service import Limits

    d = Limits()
    p = _cli.Parser(prog="python -m jaxtalk.serve", description=DESCRIPTION)
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only; "
                        "0.0.0.0 for every interface)")  # fmt: skip
    p.add_argument("--port", type=_port, default=8000, help="port (default 8000)")
    p.add_argument("--head", action="append", metavar="[NAME=]FOLDER",
                   help="a head the page offers (repeat for more; the first is the default); "
                        "default: the shipped GRID head")  # fmt: skip
    p.add_argument("--workers", type=_positive, default=d.workers,
                   help=f"renders at once (threads; default {d.workers})")  # fmt: skip
    p.add_argument("--queue", type=_count, default=d.queue,
                   help=f"renders waiting beyond those; more are refused with 429 "
                        f"(default {d.queue})")  # fmt: skip
    p.add_argument("--max-chars", type=_positive, default=d.max_chars,
                   help=f"longest text, in characters (default {d.max_chars})")  # fmt: skip
    p.add_argument("--max-upload-mb", type=_positive, default=d.max_upload // 2**20,
                   help=f"largest audio upload, in MB (default {d.max_upload // 2**20})")  # fmt: skip
    p.add_argument("--no-warm", action="store_true",
                   help="do not compile the default head's programs before listening")  # fmt: skip
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    return p


def _heads(values: list[str] | None, parser: argparse.ArgumentParser) -> dict[str, str | None]:
    from pathlib import Path

    if not values:
        return {"": None}
    heads: dict[str, str | None] = {}
    for value in values:
        name, sep, folder = value.partition("=")
        if not sep:
            name, folder = "", value
        if not Path(folder).is_dir():
            parser.error(f"--head {value}: {folder}: no such head folder")
        if name in heads:
            parser.error(f"--head {value}: the name {name!r} is given twice")
        heads[name] = folder
    return heads


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    heads = _heads(args.head, parser)
    import warnings

    from jaxtalk import _io

    # ffmpeg is started with subprocess (fork + exec at once): JAX's warning does not apply
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    _io.plain_warnings()
    try:
        import uvicorn
    except ImportError:
        print('error: the server needs the serve extra: pip install "jaxtalk[serve]"', file=sys.stderr)
        return 2
    from jaxtalk.render import enable_compilation_cache
    from jaxtalk.serve._app import create_app
    from jaxtalk.serve._service import Limits, Service

    enable_compilation_cache()
    limits = Limits(max_chars=args.max_chars, max_upload=args.max_upload_mb * 2**20, workers=args.workers,
                    queue=args.queue)  # fmt: skip
    try:
        service = Service(heads, limits=limits)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.no_warm:
        print("compiling the default head's programs …", file=sys.stderr, flush=True)
        service.warm()
    shown = "localhost" if args.host in ("127.0.0.1", "::1") else args.host
    print(f"jaxtalk: serving http://{shown}:{args.port}/ (heads: {', '.join(service.heads)}; "
          f"Ctrl-C stops)", file=sys.stderr, flush=True)  # fmt: skip
    try:
        uvicorn.run(create_app(service), host=args.host, port=args.port, log_level=args.log_level,
                    access_log=args.log_level == "debug")  # fmt: skip
    finally:
        service.close()
    return 0
