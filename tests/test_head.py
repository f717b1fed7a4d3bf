"""jaxtalk.head: the folder format, validation, the contact sheet, the shipped default head."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxtalk import phones, synthetic
from jaxtalk.head import Head, HeadError, contact_sheet, default_head_path

SHAPES = {  # a few visemes of the synthetic face, one per class, enough to cover every phone
    "M": dict(opening=0.0), "F": dict(opening=0.15), "TH": dict(opening=0.2), "T": dict(opening=0.25),
    "SH": dict(opening=0.3, spread=-0.6), "K": dict(opening=0.5), "R": dict(opening=0.3, spread=-0.8),
    "AA": dict(opening=1.0), "IY": dict(opening=0.35, spread=1.0), "OW": dict(opening=0.6, spread=-1.0),
    "SIL": dict(opening=0.0, spread=0.1),
}  # fmt: skip


def synthetic_head(size=96) -> Head:
    pts = {p: synthetic.face_points(size, **kw).astype(np.float32) for p, kw in SHAPES.items()}
    imgs = {p: synthetic.draw_face(pts[p], size) for p in SHAPES}
    return Head(
        "synthetic", imgs, pts, synthetic.face_anchors(size).astype(np.float32), source="jaxtalk.synthetic"
    )


def test_save_load_round_trip(tmp_path):
    head = synthetic_head()
    head.save(tmp_path / "h")
    loaded = Head.load(tmp_path / "h")
    assert loaded.phones == head.phones and loaded.size == (96, 96)
    for p in head.phones:
        np.testing.assert_allclose(loaded.points[p], head.points[p], atol=0.006)
        assert np.abs(loaded.images[p] - head.images[p]).max() <= 1 / 255 + 1e-6
    np.testing.assert_allclose(loaded.anchors, head.anchors, atol=0.006)
    assert loaded.viseme_for("B") == "M" and loaded.viseme_for("ZH") == "SH"
    images, points = loaded.stack()
    assert images.shape == (40, 96, 96, 3) and points.shape == (40, 22, 2)


def test_shape_model_from_the_visemes():
    model = synthetic_head().shape_model
    assert 1 <= model.n_components <= 4 and float(model.explained_variance_ratio.sum()) >= 0.99


def corrupt(tmp_path, fn):
    synthetic_head().save(tmp_path / "h")
    fn(tmp_path / "h")
    return tmp_path / "h"


def edit_points(folder, fn):
    data = json.loads((folder / "points.json").read_text())
    fn(data)
    (folder / "points.json").write_text(json.dumps(data))


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda f: (f / "AA.png").unlink(), r"AA\.png: missing image for viseme AA"),
        (lambda f: (f / "head.toml").write_text("name = [unclosed"), r"head\.toml: not valid TOML"),
        (lambda f: (f / "head.toml").unlink(), r"head\.toml: missing manifest"),
        (lambda f: (f / "points.json").write_text("{}"), r"points\.json: not a points file"),
        (lambda f: edit_points(f, lambda d: d["visemes"].update(QQ=d["visemes"]["AA"])), "unknown phone 'QQ'"),
        (lambda f: edit_points(f, lambda d: d["visemes"]["AA"].__setitem__(0, [500.0, 5.0])), "AA has points outside"),
        (lambda f: edit_points(f, lambda d: d["visemes"]["AA"].__setitem__(1, d["visemes"]["AA"][0])), "AA has coincident points 8.1 and 8.2"),
        (lambda f: edit_points(f, lambda d: [d["visemes"].pop(k) for k in ("M", "SIL")]), "no viseme covers B"),
        (lambda f: (shutil.copy(f / "SIL.png", f / "AA.png"), _resize(f / "AA.png")), r"AA\.png: size 48×48, expected 96×96"),
    ],
)  # fmt: skip
def test_validation_names_the_file(tmp_path, damage, match):
    folder = corrupt(tmp_path, damage)
    with pytest.raises(HeadError, match=match):
        Head.load(folder)


def _resize(path):
    import imageio.v3 as iio

    iio.imwrite(path, iio.imread(path)[::2, ::2])


def test_contact_sheet_shows_every_viseme():
    sheet = contact_sheet(synthetic_head(), columns=8)
    assert sheet.shape == (5 * (96 + 18), 8 * 96, 3) and sheet.dtype == np.uint8


def test_head_show_command(tmp_path):
    synthetic_head().save(tmp_path / "h")
    out = tmp_path / "sheet.png"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxtalk.head", "show", str(tmp_path / "h"), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 1000
    bad = subprocess.run(
        [sys.executable, "-m", "jaxtalk.head", "show", str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode != 0 and "not a head folder" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.skipif(not (default_head_path() / "head.toml").exists(), reason="default head not built")
def test_default_head_ships_and_loads():
    head = Head.load(default_head_path())
    assert head.size == (256, 256) and "GRID" in head.attribution
    assert set(head.phones) >= {"SIL", "B", "M", "AA", "IY", "UW", "F", "S"}
    for p in phones.VISEMES:
        assert head.viseme_for(p) in head.images
    gap = lambda pts: np.linalg.norm(pts[11] - pts[10]) / np.linalg.norm(pts[2] - pts[3])  # noqa: E731
    assert gap(head.points["M"]) < 0.1 and gap(head.points["AA"]) > 0.15
    # the whole folder, samples included, within the 15 MB that issue 21 set for the default head
    size = sum(f.stat().st_size for f in default_head_path().rglob("*") if f.is_file())
    assert size < 15e6, size


@pytest.mark.parametrize("bad, said", [(1e30, "anchors outside the"), (np.nan, "anchors are not finite")])
def test_a_wild_anchor_is_refused_by_name_without_a_warning(bad, said):
    """A fuzzed head's anchor of 1e30 overflowed in the distances between points (a RuntimeWarning)
    before it was said to lie outside the images."""
    import dataclasses
    import warnings

    head = Head.load(Path(__file__).parent / "data" / "heads" / "grid-s1-96")
    anchors = head.anchors.copy()
    anchors[0, 0] = bad
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(HeadError, match=said):
            dataclasses.replace(head, anchors=anchors).validate("fuzzed")
