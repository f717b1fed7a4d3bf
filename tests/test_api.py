"""Conventions across the public surface (as dm_pix's api_test): cheap, and it keeps them uniform."""

import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxtalk
from jaxtalk import coarticulation, morph, warp

PUBLIC = [
    warp.fit_rbf,
    warp.evaluate,
    warp.warp_image,
    warp.sampling_map,
    warp.border_anchors,
    warp.warp_batch,
    warp.warp_rbf,
    warp.region_for,
    warp.map_fields,
    warp.maps_from_fields,
    warp.options_for,
    warp.sample_bilinear,
    warp.sample_bicubic,
    morph.blend_warped,
    morph.morph,
    morph.morph_to_shape,
    morph.correction_warp,
    morph.cross_dissolve,
    coarticulation.blend,
    coarticulation.blend_weights,
    coarticulation.linear,
    coarticulation.step,
    coarticulation.dominance,
    coarticulation.default_params,
]


@pytest.mark.parametrize("fn", PUBLIC, ids=lambda f: f.__name__)
def test_options_are_keyword_only_and_documented(fn):
    sig = inspect.signature(fn)
    for name, p in sig.parameters.items():
        if p.default is not inspect.Parameter.empty and p.kind is not inspect.Parameter.KEYWORD_ONLY:
            # only the data arguments of a function may be positional
            assert name in {"t", "weight"}, f"{fn.__name__}: option {name!r} should be keyword-only"
    assert fn.__doc__ and len(fn.__doc__.strip()) > 40, f"{fn.__name__} needs a docstring"
    assert sig.return_annotation is not inspect.Signature.empty, f"{fn.__name__} needs a return type"


def test_image_first_points_next_across_warps():
    for fn in (warp.warp_image, morph.correction_warp):
        names = list(inspect.signature(fn).parameters)[:3]
        assert names[0] == "image" and names[1].endswith("points") and names[2].endswith("points")


def test_package_reexports_and_module_names_do_not_clash():
    assert jaxtalk.warp_image is warp.warp_image
    import jaxtalk.morph as morph_module

    assert inspect.ismodule(morph_module)


def test_render_api_at_the_top_level_is_imported_on_first_use():
    code = (
        "import sys, jaxtalk; assert 'jaxtalk.render' not in sys.modules; "
        "from jaxtalk import render; "
        "assert jaxtalk.say is render.say and jaxtalk.write_video is render.write_video; "
        "assert jaxtalk.render_utterance is render.render_utterance"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    with pytest.raises(AttributeError, match="no attribute 'sayy'"):
        jaxtalk.sayy  # noqa: B018


def test_every_module_states_its_conventions():
    for mod in (warp, morph, coarticulation):
        doc = mod.__doc__
        assert "(x, y)" in doc or "seconds" in doc, mod.__name__


def test_demo_command_writes_a_png(tmp_path):
    out = tmp_path / "demo.png"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxtalk.demo", "--out", str(out), "--size", "96"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    import imageio.v3 as iio

    img = iio.imread(out)
    strip = img.shape[0] // 3 - 96  # each row's title and captions
    assert img.shape == (3 * (96 + strip), 5 * 96, 3) and 10 <= strip <= 40
    assert img.std() > 10  # not blank
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left behind


def test_demo_command_bad_output(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "jaxtalk.demo", "--out", str(tmp_path / "missing" / "d.png"), "--size", "64"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    assert "does not exist" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "jaxtalk.demo", "--out", str(tmp_path / "d.jpg")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0 and "--out" in proc.stderr and "Traceback" not in proc.stderr


def test_demo_sheet_morph_row_differs_from_dissolve_row():
    from jaxtalk.demo import demo_sheet

    sheet = demo_sheet(64, columns=3).astype(np.int16)
    strip = (sheet.shape[0] - 3 * 64) // 3  # each row's title and captions above it
    assert sheet.shape == (3 * (strip + 64), 3 * 64, 3) and strip > 0
    morph_row, dissolve_row = sheet[strip : strip + 64], sheet[2 * strip + 64 : 2 * strip + 128]
    middle = slice(64, 128)
    assert np.abs(morph_row[:, middle] - dissolve_row[:, middle]).max() > 25
    np.testing.assert_array_equal(morph_row[:, :64], dissolve_row[:, :64])  # t = 0: both the closed face
    for k in range(3):  # every strip is labelled: dark text on white
        label = sheet[k * (strip + 64) : k * (strip + 64) + strip]
        assert label.max() == 255 and (label.sum(-1) < 300).sum() > 20, f"row {k} has no label"


def test_a_second_say_compiles_nothing():
    """The programs are compiled once per process: a second sentence of about the same length
    (the blend pads to power-of-two lengths) reuses every one of them."""
    import collections

    import jax

    import jaxtalk

    compiles = collections.Counter()
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: (
            compiles.update([name]) if name.endswith("backend_compile_duration") else None
        )
    )
    jaxtalk.say("Bob bought purple marbles at the market.")
    before = sum(compiles.values())
    again = jaxtalk.say("Sue sold yellow pebbles near the harbour.")
    assert len(again.frames) > 40 and sum(compiles.values()) == before


def test_one_cache_serves_every_way_in(tmp_path):
    """`say`, `render_utterance`, the jobs' `Renderer` and the server's `Service` get their heads
    and synthesisers from one cache; a head rebuilt in place is loaded again."""
    import os
    import shutil

    from jaxtalk.render import _cache
    from jaxtalk.render._jobs import Renderer, check_job

    folder = tmp_path / "head"
    shutil.copytree(Path(__file__).parent / "data" / "heads" / "grid-s1-96", folder)
    head = _cache.head(folder)
    assert _cache.head(str(folder)) is head and _cache.head(folder, 64) is _cache.head(folder, 64)
    synth = _cache.synthesiser(head, "coarticulated")
    assert _cache.synthesiser(head, "coarticulated") is synth
    assert _cache.synthesiser(head, "linear") is not synth
    job = check_job(
        {"text": "hi", "out": str(tmp_path / "a.gif"), "head": str(folder), "mode": "coarticulated"}
    )
    Renderer().render(job, quiet=True)
    assert _cache.synthesiser(head, "coarticulated") is synth  # the job used the cached one
    toml = folder / "head.toml"
    os.utime(toml, ns=(toml.stat().st_atime_ns, toml.stat().st_mtime_ns + 10**9))
    assert _cache.head(folder) is not head  # rebuilt (a newer head.toml): loaded again
    for k in range(_cache.MAX_SYNTHESISERS):
        _cache.synthesiser(head, "coarticulated", grid=k + 1)
    assert _cache.synthesiser(head, "coarticulated") is not synth  # the least recently used went
