"""``python -m jaxtalk.demo --out demo.png``: the engine at work, as one picture (paper figs. 1–2).

Draws a synthetic face with a closed and an open mouth (`jaxtalk.synthetic`), then writes a sheet:

1. the RBF morph from closed to open at t = 0, ¼, ½, ¾, 1 (fig. 2e),
2. the plain cross-dissolve at the same t (fig. 2f), with its double exposure,
3. a mesh warped by the same RBF (fig. 1) and the backward warps of each image onto the middle.

Each row is titled and each picture captioned on the sheet itself.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from jaxtalk import _cli, _font, _io, morph, synthetic, warp


def mesh_image(size: int, step: int = 16) -> np.ndarray:
    img = np.ones((size, size, 3), np.float32)
    img[::step] = (0.2, 0.3, 0.6)
    img[:, ::step] = (0.2, 0.3, 0.6)
    return img


#: The title of each row of the sheet, and the caption of each of its tiles (t: the morph's time).
ROWS = (
    ("RBF morph, closed to open (paper fig. 2e)", "t={t}"),
    ("Cross-dissolve at the same t (fig. 2f): a double image", "t={t}"),
    ("The RBF warp (fig. 1)", ("mesh", "mesh warped", "closed to mid", "open to mid", "morph t=0.5")),
)


def demo_sheet(size: int = 256, columns: int = 5) -> np.ndarray:
    """The three rows described in the module docstring, as a uint8 image of `columns` tiles of
    `size`² a row, each row under a strip that gives its title and each tile's caption (`ROWS`)."""
    p0 = synthetic.face_points(size, opening=0.0)
    p1 = synthetic.face_points(size, opening=1.0, spread=-0.3)
    anchors = synthetic.face_anchors(size)
    i0, i1 = synthetic.draw_face(p0, size), synthetic.draw_face(p1, size)
    ts = np.linspace(0.0, 1.0, columns)
    morphs = [np.asarray(morph.morph(i0, i1, p0, p1, t, anchors=anchors)) for t in ts]
    dissolves = [np.asarray(morph.cross_dissolve(i0, i1, t)) for t in ts]
    mid = 0.5 * (p0 + p1)
    mesh = mesh_image(size)
    row3 = [
        mesh,
        np.asarray(warp.warp_image(mesh, p0, p1, anchors=anchors)),
        np.asarray(warp.warp_image(i0, p0, mid, anchors=anchors)),
        np.asarray(warp.warp_image(i1, p1, mid, anchors=anchors)),
        morphs[columns // 2],
    ]
    row3 = (row3 + [np.ones_like(mesh)] * columns)[:columns]
    font = 2 if size >= 160 else 1
    line = 7 * font
    parts = []
    for images, (title, captions) in zip((morphs, dissolves, row3), ROWS, strict=True):
        strip = np.full((2 * line + 4 * font, columns * size, 3), 255, np.uint8)
        _font.draw_text(strip, title, 3 * font, 2 * font, (0, 0, 0), font)
        for k in range(columns):
            caption = captions.format(t=f"{ts[k]:g}") if isinstance(captions, str) else captions[k]
            _font.draw_text(strip, caption, k * size + 3 * font, line + 3 * font, (90, 90, 90), font)
        tiles = np.concatenate(images, axis=1)
        parts += [strip, (np.clip(tiles, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)]
    return np.concatenate(parts, axis=0)


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="python -m jaxtalk.demo", description=__doc__.split("\n")[0])
    parser.add_argument("--out", "-o", default="demo.png", help="PNG file to write (default demo.png)")
    parser.add_argument("--size", type=int, default=256, help="side of each face image in pixels (≥ 64)")
    args = parser.parse_args(argv)
    if args.size < 64:
        parser.error(f"--size: expected at least 64, got {args.size}")
    if not args.out.lower().endswith(".png"):
        parser.error(f"--out: expected a .png file name, got {args.out!r}")
    folder = Path(args.out).parent if str(Path(args.out).parent) else Path(".")
    if not folder.is_dir():  # said before the sheet is computed, not after
        print(f"error: {args.out}: the folder {folder} does not exist", file=sys.stderr)
        return 2
    sheet = demo_sheet(args.size)
    try:
        _io.write_png(args.out, sheet)
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({sheet.shape[1]}×{sheet.shape[0]}): morph, cross-dissolve, mesh and warps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
