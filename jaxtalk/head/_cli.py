"""The command line of ``python -m jaxtalk.head``: ``show PATH --out sheet.png`` draws a contact
sheet of a head's visemes."""

from __future__ import annotations

import sys

from jaxtalk.head._model import Head, load_default
from jaxtalk.head._sheet import contact_sheet


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxtalk.head show PATH --out sheet.png``: a contact sheet of a head's visemes."""
    from jaxtalk import _cli, _io

    parser = _cli.Parser(prog="python -m jaxtalk.head", description=main.__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="draw the visemes of a head with their points, labelled")
    show.add_argument("path", nargs="?", default=None, help="head folder (default: the shipped head)")
    show.add_argument("--out", "-o", required=True, help="PNG to write")
    show.add_argument("--scale", type=float, default=0.5, help="size of each tile relative to the head")
    show.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = parser.parse_args(argv)
    if not args.out.lower().endswith(".png"):
        parser.error(f"--out: expected a .png file name, got {args.out!r}")
    try:
        head = Head.load(args.path) if args.path else load_default()
        _io.write_png(args.out, contact_sheet(head, scale=args.scale), overwrite=args.force)
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {len(head.phones)} visemes of {head.name!r} ({head.size[1]}×{head.size[0]})")
    return 0
