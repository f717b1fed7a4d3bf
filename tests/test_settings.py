"""`RenderSettings`, `Source` and `Job`: one set of rules for every way into a render."""

import pytest

from jaxtalk.render import Aligned, Job, Recording, RenderSettings, Text
from jaxtalk.render._settings import source_of


def test_defaults_and_what_not_set_means():
    assert RenderSettings.create() == RenderSettings()
    # a manifest's empty cells and a config's "" and 0 mean "not set"
    blank = {"head": "", "size": 0, "params": "", "fps": None, "mode": "", "grid": "", "seed": None}
    assert RenderSettings.create(blank) == RenderSettings()
    s = RenderSettings()
    assert (s.mode, s.kernel, s.grid, s.fps, s.motion, s.blinks, s.seed) == ("auto", "imq", "auto", 25.0,
                                                                             "natural", True, 0)  # fmt: skip


def test_strings_and_numbers_alike():
    """A manifest gives strings, TOML and JSON numbers: the same settings either way."""
    from_csv = RenderSettings.create({"fps": "30", "size": "128", "grid": "4", "seed": "7", "blinks": "off",
                                      "motion": "still", "mode": "paper", "kernel": "tps"})  # fmt: skip
    from_json = RenderSettings.create({"fps": 30, "size": 128, "grid": 4, "seed": 7, "blinks": False,
                                       "motion": "still", "mode": "paper", "kernel": "tps"})  # fmt: skip
    assert from_csv == from_json == RenderSettings(size=128, mode="paper", kernel="tps", grid=4, fps=30.0,
                                                   motion="still", blinks=False, seed=7)  # fmt: skip
    assert not from_csv.moving and RenderSettings().moving


@pytest.mark.parametrize(
    "values, said",
    [
        ({"fps": 0}, r"--fps: expected a rate in \(0, 240\], got 0"),
        ({"fps": 1000}, r"--fps: expected a rate in \(0, 240\], got 1000"),
        ({"fps": "fast"}, r"--fps: expected a rate"),
        ({"fps": True}, r"--fps: expected a rate"),
        ({"mode": "psychedelic"}, "--mode: expected one of auto, samples, coarticulated"),
        ({"kernel": "cubic"}, "--kernel: expected one of"),
        ({"grid": "-3"}, "--grid: expected a positive integer or auto, got '-3'"),
        ({"grid": 2.5}, "--grid: expected a positive integer or auto"),
        ({"motion": "wild"}, "--motion: expected one of natural, still"),
        ({"blinks": "sometimes"}, "--blinks: expected on or off"),
        ({"seed": -1}, "--seed: expected a whole number ≥ 0"),
        ({"seed": 2**63}, "--seed: expected a whole number ≥ 0"),
        ({"seed": 1.5}, "--seed: expected a whole number ≥ 0"),
        ({"size": "big"}, "--size: expected a height in pixels"),
        ({"head": 3}, "--head: expected a path"),
    ],
)
def test_a_bad_setting_is_named(values, said):
    with pytest.raises(ValueError, match=said):
        RenderSettings.create(values, prefix="--")


def test_the_three_sources():
    assert source_of({"text": "hi", "voice": "en-gb", "rate": "150"}) == Text("hi", "en-gb", 150)
    assert source_of({"text": "hi", "rate": 0}) == Text("hi")  # 0: the engine's own rate
    assert source_of({"audio": "a.wav", "transcript": "hi"}) == Recording("a.wav", "hi")
    assert source_of({"audio": "a.wav", "alignment": "a.lab", "transcript": ""}) == Aligned("a.wav", "a.lab")


@pytest.mark.parametrize(
    "values, said",
    [
        ({"text": "hi", "audio": "a.wav"}, "text and audio can't both be given"),
        ({}, "give text, or audio with alignment or transcript"),
        ({"audio": "a.wav"}, "audio needs exactly one of alignment or transcript"),
        ({"audio": "a.wav", "alignment": "a.lab", "transcript": "hi"}, "audio needs exactly one of"),
        ({"text": "hi", "transcript": "hi"}, "alignment and transcript go with audio, not text"),
        ({"text": "hi", "rate": "quick"}, "rate: expected an integer, got 'quick'"),
    ],
)
def test_a_bad_source_is_named(values, said):
    with pytest.raises(ValueError, match=said):
        source_of(values)


def test_a_job_and_its_outputs():
    job = Job.create({"text": "hi", "out": "a.mp4", "wav": "a.wav", "fps": "50"})
    assert job.source == Text("hi") and job.settings.fps == 50.0 and not job.force
    assert job.outputs == {"out": "a.mp4", "wav": "a.wav"}
    with pytest.raises(ValueError, match=r"--out: cannot write '\.avi' files"):
        Job.create({"text": "hi", "out": "a.avi"}, prefix="--")
    with pytest.raises(ValueError, match="-o/--out is required"):
        Job.create({"text": "hi"}, prefix="--")


@pytest.mark.parametrize("cell, forced", [("1", True), ("yes", True), ("TRUE", True), ("0", False),
                                           ("false", False), ("off", False), ("", False), (True, True)])  # fmt: skip
def test_a_rows_force(cell, forced):
    assert Job.create({"text": "hi", "out": "a.mp4", "force": cell}).force is forced


def test_the_command_line_and_the_server_say_the_same_rule(tmp_path):
    """One fps rule: the server's field, the API and the command line refuse 1000 alike."""
    import subprocess
    import sys

    from jaxtalk import render

    with pytest.raises(ValueError, match=r"fps: expected a rate in \(0, 240\], got 1000"):
        render.render_utterance(None, fps=1000)
    proc = subprocess.run([sys.executable, "-m", "jaxtalk.render", "--text", "hi", "-o", "x.mp4", "--fps", "1000"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and "--fps: expected a rate in (0, 240], got 1000.0" in proc.stderr


def test_one_source_rule_for_every_way_in():
    """`source_kind` is the rule: `source_of` (flags, manifests, the API) and the server's form
    (`Service.check`, through its own words) accept exactly the combinations it accepts."""
    import itertools

    from jaxtalk.render import SourceError, source_kind

    for text, audio, transcript, alignment in itertools.product([False, True], repeat=4):
        given = {"text": text, "audio": audio, "transcript": transcript, "alignment": alignment}
        values = {k: v for k, v in {"text": "hi", "audio": "a.wav", "transcript": "hi",
                                    "alignment": "a.lab"}.items() if given[k]}  # fmt: skip
        try:
            kind = source_kind(**given)
        except SourceError as err:
            assert err.rule in ("both", "neither", "text with audio fields", "audio needs one", "audio both")
            with pytest.raises(ValueError):
                source_of(values)
        else:
            assert type(source_of(values)) is kind
            assert kind is (Text if text else Aligned if alignment else Recording)
