"""jaxtalk.render through its real command line and its Python API: mp4 with both streams, lip
closure at B/P/M from an alignment file, bad input, atomic output, determinism."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxtalk import features, render, speech
from jaxtalk.head import default_head_path

OLD_HEAD = Path(__file__).parent / "data" / "heads" / "grid-s1-96"  # one image a viseme, no footage

pytestmark = pytest.mark.skipif(
    not (default_head_path() / "head.toml").exists(), reason="default head not built"
)


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jaxtalk.render", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)  # fmt: skip


def probe(path):
    import imageio_ffmpeg

    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                         capture_output=True, text=True).stderr  # fmt: skip
    return out


def test_text_to_mp4_with_audio(tmp_path):
    out = tmp_path / "hello.mp4"
    proc = run(
        "--text", "Hello, I am a talking head.", "-o", str(out), "--timeline", str(tmp_path / "t.json")
    )
    assert proc.returncode == 0, proc.stderr
    info = probe(out)
    assert "Video: h264" in info and "yuv420p" in info and "Audio: aac" in info
    duration = json.loads((tmp_path / "t.json").read_text())["metadata"]["duration"]
    import re

    h, m, s = re.search(r"Duration: (\d+):(\d+):([\d.]+)", info).groups()
    assert abs(int(h) * 3600 + int(m) * 60 + float(s) - duration) <= 1 / 25 + 0.03
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hello.mp4", "t.json"]


def test_mouth_closed_at_bilabial_centres_from_an_alignment(tmp_path):
    """A B/P/M-rich sentence from an alignment file: at each bilabial's centre frame the rendered
    shape is closed (inner-lip gap under 10 % of the mouth width, the head issue's measure) and so
    are the rendered pixels (no cavity between the lips, by the head builder's own check), while
    the open vowels' frames show one."""
    from jaxtalk.capture import tracking  # numpy only; no tracker is made

    utt = speech.say_text("Bob bought a big brown map in Bombay.")
    wav, lab = tmp_path / "b.wav", tmp_path / "b.lab"
    render.write_wav(wav, utt.audio, utt.sample_rate)
    speech.write_lab(lab, utt.phones)
    aligned = speech.from_alignment(wav, lab)
    result = render.render_utterance(aligned)
    p = result.plan
    assert result.frames.shape[0] == len(p.times) and result.frames.dtype == np.uint8
    closed = [round(ph.centre * result.fps) for ph in aligned.phones if ph.label in ("B", "P", "M")]
    opened = [round(ph.centre * result.fps) for ph in aligned.phones if ph.label in ("AA", "AE", "AO")]
    assert len(closed) >= 6 and len(opened) >= 3
    ratio = features.inner_gap_ratio(p.targets)
    assert np.all(ratio[closed] < 0.10), ratio[closed]
    assert ratio[opened].mean() > ratio[closed].mean() + 0.03
    # where the frames show the lips: in the default head's footage mode, moved into its take's
    # posture, whose inner lips open as the targets do (their ratios are the targets')
    shown = render.Synthesiser(render.load_head(None)).shown(p)
    np.testing.assert_allclose(features.inner_gap(shown), features.inner_gap(p.targets), atol=1e-3)
    shut = [tracking.mouth_is_open(result.frames[i], shown[i]) for i in closed]
    assert shut == [False] * len(closed), shut
    seen_open = [tracking.mouth_is_open(result.frames[i], shown[i]) for i in opened]
    assert sum(v is True for v in seen_open) >= 2 * len(opened) / 3, seen_open


@pytest.mark.parametrize("mode", render.modes_of(render.load_head(None)))  # footage: test_footage.py
def test_every_mode_renders(mode):
    utt = speech.say_text("mama")
    result = render.render_utterance(utt, mode=mode)
    assert result.frames.shape[1:] == (256, 256, 3)
    assert result.frames.std() > 10


def test_modes_differ_and_nearest_is_a_step():
    utt = speech.say_text("a wide open mouth")
    lin = render.render_utterance(utt, mode="linear").frames.astype(float)
    co = render.render_utterance(utt, mode="coarticulated").frames.astype(float)
    assert np.abs(lin - co).mean() > 0.1
    near = render.render_utterance(utt, mode="nearest", motion="still", blinks=False).frames
    distinct = {f.tobytes() for f in near}
    assert len(distinct) <= len(utt.phones)  # a still face shows one image per phone


@pytest.mark.parametrize("mode", ["coarticulated", "linear"])
def test_synthesiser_frames_match_the_engines_dense_morph(mode):
    """The renderer's fast path (static window, uint8 sampling, two programs per chunk) draws what
    the engine's `morph.morph_to_shape` draws with the dense map (grid=1): the maps differ by
    under 0.2 px, which moves a few grey levels at most on the sharpest edges, almost none on
    average."""
    from jaxtalk import morph
    from jaxtalk.head import load_default

    head = load_default()
    p = render.plan(speech.say_text("a bob"), head)
    frames = np.stack(list(render.Synthesiser(head, mode=mode).frames(p)))
    images, points = head.stack()
    diffs = []
    for i in np.linspace(0, len(p.times) - 1, 5).astype(int):
        w = float(p.weight[i])
        p0, p1 = points[p.v0[i]], points[p.v1[i]]
        dest = p.targets[i] if mode == "coarticulated" else (1 - w) * p0 + w * p1
        ref = morph.morph_to_shape(
            images[p.v0[i]], images[p.v1[i]], p0, p1, dest, w, anchors=head.anchors, grid=1
        )
        ref8 = np.clip(np.asarray(ref) * 255 + 0.5, 0, 255).astype(int)
        diffs.append(np.abs(frames[i].astype(int) - ref8))
    diffs = np.stack(diffs)
    assert diffs.max() <= 8
    assert diffs.mean() < 0.05
    assert np.mean(diffs > 1) < 1e-3


def test_sentences_of_different_lengths_share_one_compiled_plan():
    """The plan is padded to power-of-two lengths: a new text of another length within the same
    bucket reuses the compiled blend (so JAX's persistent cache serves a new sentence too)."""
    from jaxtalk import coarticulation
    from jaxtalk.head import load_default

    head = load_default()
    first = speech.say_text("Bob bought a map.")
    render.plan(first, head)
    before = coarticulation._dominance._blend_jit._cache_size()
    second = speech.say_text("Bob bought a bigger map.")
    p = render.plan(second, head)
    assert len(p.times) != len(render.plan(first, head).times)  # another length ...
    assert coarticulation._dominance._blend_jit._cache_size() == before  # ... and no new program
    assert p.targets.shape == (len(p.times), 22, 2) and np.isfinite(p.targets).all()


def test_identical_input_gives_identical_frames():
    utt = speech.say_text("the same again")
    a = render.render_utterance(utt).frames
    b = render.render_utterance(utt).frames
    assert np.array_equal(a, b)


def test_the_same_text_twice_in_one_process_gives_the_same_video():
    """From the text on, as a manifest or a notebook saying a sentence again does: the speech (and
    so the phones, the frames and the audio) must not drift between the two."""
    a = render.say("Bob bought a map, maybe.")
    render.say("Something else in between.")
    b = render.say("Bob bought a map, maybe.")
    assert np.array_equal(a.utterance.audio, b.utterance.audio) and np.array_equal(a.frames, b.frames)


def test_gif_and_png_folder(tmp_path):
    assert run("--text", "hi", "-o", str(tmp_path / "a.gif"), "-q").returncode == 0
    assert run("--text", "hi", "-o", str(tmp_path / "frames"), "-q").returncode == 0
    assert len(list((tmp_path / "frames").glob("frame_*.png"))) >= 5


@pytest.mark.parametrize(
    "args, match",
    [
        (["--text", "hi", "-o", "x.mp4", "--mode", "psychedelic"], "--mode: expected one of"),
        (["--text", "hi", "-o", "x.mp4", "--fps", "0"], "--fps: expected a rate"),
        (["--text", "hi", "-o", "x.avi"], "--out: cannot write '.avi'"),
        (["--text", "", "-o", "x.mp4"], "text: expected something to say"),
        (["--text", "hi", "-o", "missing/x.mp4"], "does not exist"),
        (["--text", "hi", "-o", "x.mp4", "--head", "nohead"], "not a head folder"),
        (["--audio", "a.wav", "-o", "x.mp4"], "--audio needs exactly one of"),
        (["--text", "hi", "-o", "x.mp4", "--kernel", "cubic"], "--kernel: expected one of"),
        (
            ["--text", "hi", "-o", "x.mp4", "--mode", "footage", "--head", str(OLD_HEAD)],
            "mode footage: the head 'grid-s1' keeps no footage",
        ),
        (["--text", "hi", "-o", "x.mp4", "--grid", "-3"], "--grid: expected a positive integer"),
        (
            ["--text", "hi", "-o", "x.mp4", "--params", "nothere.npz"],
            "nothere.npz: no such coarticulation parameter file",
        ),
        (
            ["--text", "hi", "-o", "x.mp4", "--timeline", "nodir/t.json"],
            "--timeline nodir/t.json: the folder nodir does not exist",
        ),
        (
            ["--text", "hi", "-o", "x.mp4", "--wav", "nodir/t.wav"],
            "--wav nodir/t.wav: the folder nodir does not exist",
        ),
        (["--text", "hi", "-o", "x.mp4", "--wav", "x.mp4"], "--wav x.mp4: named twice as an output"),
        (["--text", "hi", "--audio", "a.wav", "-o", "x.mp4"], "--text and --audio can't both be given"),
        (["--text", "hi", "-o", "x.mp4", "--fps", "fast"], "argument --fps: invalid float value: 'fast'"),
        (["--text", "hi", "-o", "x.mp4", "--volume", "11"], "unrecognized arguments: --volume 11"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, args, match):
    proc = run(*args, cwd=tmp_path)
    assert proc.returncode == 2 and match in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # no usage block before it
    assert proc.stderr.startswith("error: ")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("output", ["--timeline", "--wav", "-o"])
def test_a_missing_output_folder_is_refused_before_any_work(tmp_path, monkeypatch, capsys, output):
    """The command refuses the path before the text is spoken, let alone rendered."""
    from jaxtalk.render._cli import main

    spoken = []
    monkeypatch.setattr(speech, "say_text", lambda *args, **kwargs: spoken.append(args))
    monkeypatch.chdir(tmp_path)
    args = {"-o": "x.mp4", "--timeline": None, "--wav": None, output: f"nodir/x{output[-4:]}"}
    with pytest.raises(SystemExit) as stop:
        main(["--text", "hi", *(w for k, v in args.items() if v for w in (k, v))])
    assert stop.value.code == 2 and spoken == [] and list(tmp_path.iterdir()) == []
    assert "the folder nodir does not exist" in capsys.readouterr().err


def test_a_failure_after_the_video_is_made_leaves_nothing(tmp_path, monkeypatch):
    """The video is complete when the timeline's writer fails: neither the video nor any temporary
    file is left, and a corrected run then writes all three (no "exists already")."""
    from jaxtalk.render._jobs import Renderer, check_job

    job = check_job({"text": "hi", "out": str(tmp_path / "t.mp4"), "timeline": str(tmp_path / "t.json"),
                     "wav": str(tmp_path / "t.wav")})  # fmt: skip

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(speech, "write_timeline", broken)
    with pytest.raises(OSError, match="disk full"):
        Renderer().render(job, quiet=True)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    Renderer().render(check_job(job), quiet=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json", "t.mp4", "t.wav"]


def test_never_overwrites_without_force(tmp_path):
    out = tmp_path / "v.mp4"
    out.write_bytes(b"keep me")
    proc = run("--text", "hi", "-o", str(out))
    assert proc.returncode != 0 and "exists already" in proc.stderr
    assert out.read_bytes() == b"keep me"


def test_audio_and_alignment_of_different_lengths(tmp_path):
    clip = Path(__file__).parent / "data" / "grid" / "bbaf2n.align"
    utt = speech.say_text("hi")
    wav = tmp_path / "hi.wav"
    render.write_wav(wav, utt.audio, utt.sample_rate)
    proc = run("--audio", str(wav), "--alignment", str(clip), "-o", str(tmp_path / "x.mp4"))
    assert proc.returncode != 0 and "runs to 2.120 s but the audio hi.wav lasts" in proc.stderr
    assert not (tmp_path / "x.mp4").exists()


def test_manifest_renders_rows_and_reports_failures(tmp_path):
    manifest = tmp_path / "jobs.csv"
    manifest.write_text(
        "text,out,mode\n"
        f"Hello there.,{tmp_path / 'a.mp4'},coarticulated\n"
        f",{tmp_path / 'b.mp4'},linear\n"
        f"Good bye.,{tmp_path / 'c.gif'},linear\n"
    )
    proc = run("--manifest", str(manifest))
    assert proc.returncode == 1
    assert (
        (tmp_path / "a.mp4").exists() and (tmp_path / "c.gif").exists() and not (tmp_path / "b.mp4").exists()
    )
    assert (
        "jobs.csv:3" in proc.stderr
        and "3 rows: 2 done, 1 failed, 0 skipped;" in proc.stderr
        and "Traceback" not in proc.stderr
    )
    jsonl = tmp_path / "jobs.jsonl"
    jsonl.write_text(json.dumps({"text": "Hi.", "out": str(tmp_path / "d.mp4")}) + "\n{not json\n")
    proc = run("--manifest", str(jsonl))
    assert proc.returncode != 0 and "jobs.jsonl:2: not a JSON object" in proc.stderr


def test_config_file_sets_defaults_and_rejects_unknown_keys(tmp_path):
    cfg = tmp_path / "r.toml"
    cfg.write_text('mode = "nearest"\nfps = 10.0\n')
    out = tmp_path / "n.mp4"
    proc = run("--text", "hello", "-o", str(out), "--config", str(cfg))
    assert proc.returncode == 0 and "mode nearest" in proc.stdout and "at 10 fps" in proc.stdout
    cfg.write_text('colour = "blue"\n')
    proc = run("--text", "hello", "-o", str(tmp_path / "m.mp4"), "--config", str(cfg))
    assert proc.returncode != 0 and "unknown keys ['colour']" in proc.stderr


def test_shipped_config_lists_the_defaults():
    import tomllib

    cfg = tomllib.loads((Path(__file__).parents[1] / "configs" / "render.toml").read_text())
    assert cfg == {**render.DEFAULTS}


def test_ctrl_c_leaves_nothing_behind(tmp_path):
    import signal
    import time

    existing = tmp_path / "old.mp4"
    existing.write_bytes(b"previous render")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxtalk.render", "--text", "Speech researchers reach for it first. " * 60,
         "-o", str(existing), "--force"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline and not any(p.name.startswith(".old.mp4") for p in tmp_path.iterdir()):
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert [p.name for p in tmp_path.iterdir()] == ["old.mp4"]
    assert existing.read_bytes() == b"previous render"  # --force replaces only a finished render


def test_size_option_scales_the_head(tmp_path):
    out = tmp_path / "small.mp4"
    assert run("--text", "hi", "-o", str(out), "--size", "128", "-q").returncode == 0
    assert "128x128" in probe(out)
    proc = run("--text", "hi", "-o", str(tmp_path / "big.mp4"), "--size", "1024")
    assert proc.returncode != 0 and "gives 32 … 256 pixels, not 1024" in proc.stderr


def test_params_option_uniform_versus_the_heads_fitted(tmp_path):
    """The shipped head renders with its fitted parameters by default; --params uniform differs."""
    import imageio.v3 as iio

    utt = speech.say_text("Mama bought a map.")
    wav, align = tmp_path / "a.wav", tmp_path / "a.lab"
    render.write_wav(wav, utt.audio, utt.sample_rate)
    speech.write_lab(align, utt.phones)
    frames = {}
    for name, extra in (("fitted", []), ("uniform", ["--params", "uniform"])):
        out = tmp_path / name
        proc = run("--audio", str(wav), "--alignment", str(align), "-o", str(out), "-q", *extra)
        assert proc.returncode == 0, proc.stderr
        frames[name] = np.stack([iio.imread(f) for f in sorted(out.glob("*.png"))]).astype(float)
    assert frames["fitted"].shape == frames["uniform"].shape
    assert np.abs(frames["fitted"] - frames["uniform"]).mean() > 0.5


def _frames(n, size=(16, 16)):
    return [np.full((*size, 3), 10 * k % 256, np.uint8) for k in range(n)]


FRAME_CASES = [
    ([], 25, "frames: expected at least one frame, got none"),
    ([*_frames(2), np.zeros((16, 16))], 25, r"frames\[2\]: expected a uint8 \(H, W, 3\)"),
    ([*_frames(2), np.zeros((8, 8, 3), np.uint8)], 25, r"frames\[2\]: expected the size of frame 0"),
    ([np.zeros((16, 16, 3), np.float32)], 25, r"frames\[0\]: expected a uint8"),
    (np.zeros((16, 16, 3), np.uint8), 25, r"frames: expected \(T, H, W, 3\)"),
    (_frames(3), 0, r"fps: expected a rate in \(0, 240\]"),
    (_frames(3), float("inf"), r"fps: expected a rate in \(0, 240\]"),
]


@pytest.mark.parametrize("frames, fps, match", FRAME_CASES)
@pytest.mark.parametrize("name", ["out.mp4", "out.gif", "frames"])
def test_write_video_rejects_bad_frames_and_rates(tmp_path, name, frames, fps, match):
    """The Python API checks what it is given (a bad frame mid-stream included) and, like the
    command line, leaves no file behind: imageio-ffmpeg itself would encode mis-sized frames."""
    with pytest.raises(ValueError, match=match):
        render.write_video(tmp_path / name, iter(frames) if isinstance(frames, list) else frames,
                           np.zeros(800), 16000, fps=fps)  # fmt: skip
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "audio, rate, match",
    [
        (np.zeros(800), 0, "sample_rate: expected a positive integer"),
        (np.zeros(800), 16000.0, "sample_rate: expected a positive integer"),
        (np.zeros((2, 2, 2)), 16000, r"audio: expected \(n,\) or \(n, channels\)"),
        (np.zeros(0), 16000, r"audio: expected \(n,\) or \(n, channels\) samples with n ≥ 1"),
        (np.full(800, np.nan), 16000, "audio: expected finite samples"),
    ],
)
def test_write_video_rejects_bad_audio(tmp_path, audio, rate, match):
    with pytest.raises(ValueError, match=match):
        render.write_video(tmp_path / "out.mp4", iter(_frames(3)), audio, rate)
    assert list(tmp_path.iterdir()) == []


def test_write_wav_keeps_integer_samples(tmp_path):
    import soundfile

    pcm = (np.sin(np.arange(1600) / 7) * 20000).astype(np.int16)
    render.write_wav(tmp_path / "a.wav", pcm, 16000)
    assert np.array_equal(soundfile.read(str(tmp_path / "a.wav"), dtype="int16")[0], pcm)


def test_write_video_writes_what_it_checked(tmp_path):
    render.write_video(tmp_path / "ok.mp4", iter(_frames(5)), np.zeros(3200), 16000, fps=25)
    out = probe(tmp_path / "ok.mp4")
    assert "Video: h264" in out and "Audio: aac" in out


def _frames_in(path) -> int:
    import imageio_ffmpeg

    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-map", "0:v:0",
                          "-fps_mode", "passthrough", "-f", "framemd5", "-"], capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return sum(1 for line in out.stdout.splitlines() if line and not line.startswith("#"))


@pytest.mark.parametrize("seconds", [1.23, 1.021, 2.57])
def test_an_mp4_keeps_every_frame_the_renderer_makes(tmp_path, seconds):
    """round(duration · fps) frames run up to half a frame past the audio: none is dropped."""
    n = round(seconds * 25)
    render.write_video(tmp_path / "a.mp4", iter(_frames(n)), np.zeros(round(seconds * 16000)), 16000, fps=25)
    assert _frames_in(tmp_path / "a.mp4") == n


def test_frames_far_past_the_audio_are_an_error_and_leave_no_file(tmp_path):
    with pytest.raises(
        ValueError, match=r"frames: frame 26 starts at 1\.040 s, after the audio's end \(1\.000 s\)"
    ):
        render.write_video(tmp_path / "a.mp4", iter(_frames(40)), np.zeros(16000), 16000, fps=25)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: render.say(5), "text: expected a string, got int"),
        (lambda: render.say("hi", fps=0), r"fps: expected a rate in \(0, 240\]"),
        (lambda: render.say("hi", fps=1000), r"fps: expected a rate in \(0, 240\], got 1000"),
        (lambda: render.say("hi", mode="psychedelic"), "mode: expected one of"),
        (lambda: render.say("hi", head="/etc/hostname"), "not a head folder .a file, not a folder"),
        (lambda: render.write_wav("x.wav", np.zeros(10), -1), "sample_rate: expected a positive integer"),
    ],
)
def test_python_api_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


SHARED_SYNTHESISER = """
import threading
import numpy as np
from jaxtalk import render, speech
from jaxtalk.head import load_default
head = load_default()
p = render.plan(speech.say_text("bob bought a map"), head)
for mode in ("coarticulated", "paper"):
    synth = render.Synthesiser(head, mode=mode)
    alone = np.stack(list(synth.frames(p)))
    out = {}
    def work(k):
        for _ in range(3):
            out[k] = np.stack(list(synth.frames(p)))
    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads: t.start()
    for t in threads: t.join()
    assert len(out) == 2 and all(np.array_equal(f, alone) for f in out.values()), mode
print("done")
"""


def test_one_synthesiser_shared_by_two_threads(finishes):
    """A server may render two requests at once with one compiled Synthesiser: both finish, with
    the frames of a render alone. (With XLA's CPU LAPACK solve in the warps, paper mode hangs here.)"""
    finishes(SHARED_SYNTHESISER, 240, "two threads sharing one Synthesiser")


def test_a_render_of_text_ends_at_rest():
    """The last frame's shape is the head's rest, the shape a pause shows; the mouth eases onto it
    over the final silence (a smoothstep), not in a jump."""
    from jaxtalk.plan import plan
    from jaxtalk.speech.utterance import Interval, Utterance

    head = render.load_head(None)
    pause = Utterance(np.zeros(16000, np.float32), 16000, (Interval("SIL", 0.0, 1.0),))
    rest = plan(pause, head).targets[12]
    for text in ("Stop", "Bob bought purple marbles."):
        utt = speech.say_text(text)
        shapes = plan(utt, head).targets
        step = np.abs(np.diff(shapes, axis=0)).max(axis=(1, 2))
        assert np.abs(shapes[-1] - rest).max() < 1e-3, text
        assert np.abs(shapes[-6] - rest).max() > 1.0, f"{text}: at rest before the tail"
        assert step[-1] < step[-3:].max(), f"{text}: the ease stops gently"
    cut = plan(
        utt, head, articulation=False, context=False, units=False
    ).targets  # the blend alone: 2–4 px off
    assert np.abs(cut[-1] - rest).max() < 1e-3 and np.abs(cut[-8] - rest).max() > 1.0


def test_settle_is_a_smoothstep_onto_rest():
    from jaxtalk.plan import settle

    times = np.linspace(0.0, 1.0, 11)
    pcs = np.ones((11, 2), np.float32)
    out = settle(pcs, times, 0.5, 1.0, np.zeros(2, np.float32))
    np.testing.assert_allclose(out[:6], 1.0)
    x = (times[6:] - 0.5) / 0.5
    np.testing.assert_allclose(out[6:, 0], 1 - (3 * x**2 - 2 * x**3), atol=1e-6)
    assert np.array_equal(settle(pcs, times, 1.0, 1.0, np.zeros(2)), pcs)  # no frame in the silence
