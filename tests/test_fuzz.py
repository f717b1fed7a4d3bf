"""Every reader of user files, fuzzed: a valid file mutated (truncated, bytes flipped, lines dropped,
duplicated or swapped, numbers turned into NaN, inf, negatives or huge values, re-encoded, a BOM,
CRLF line ends; arrays of an ``.npz`` replaced), or random bytes. Each reader must return or raise
`ValueError` naming the file; any other exception, a hang past the deadline, or a file written
fails the test.

The CI profile tries 200 examples per reader (60 for the video reader, which starts ffmpeg for
each); ``pytest tests/test_fuzz.py --fuzz-long`` tries thousands (see `tests/conftest.py`).
"""

from __future__ import annotations

import functools
import io
import json
import re
import shutil
import signal
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxtalk import cues, living, render, speech
from jaxtalk.coarticulation import FittedParams
from jaxtalk.head import Head, default_head_path

DATA = Path(__file__).parent / "data"
HEAD = DATA / "heads" / "grid-s1-96"
#: Seconds one reader may take on one example before it counts as a hang.
DEADLINE = 20

NUMBERS = ["nan", "NaN", "inf", "-inf", "-1", "-0.5", "1e308", "1e-320", "99999999999999999999", "0x1F", ""]


# ---- valid files, the seeds of the mutations ------------------------------------------------------


@functools.cache
def utterance():
    return speech.say_text("Bob bought a big map")


def _written(write: Callable[[Path], None], suffix: str) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"seed{suffix}"
        write(p)
        return p.read_bytes()


def seed_textgrid() -> bytes:
    u = utterance()
    return _written(lambda p: speech.write_textgrid(p, u.phones, u.words, duration=u.duration), ".TextGrid")


def seed_textgrid_short() -> bytes:
    u = utterance()
    rows = "".join(f'{p.start:.4f}\n{p.end:.4f}\n"{p.label}"\n' for p in u.phones)
    return (
        f'File type = "ooTextFile"\nObject class = "TextGrid"\n\n0\n{u.duration:.4f}\n<exists>\n1\n'
        f'"IntervalTier"\n"phones"\n0\n{u.duration:.4f}\n{len(u.phones)}\n{rows}'
    ).encode()


def seed_htk() -> bytes:
    return "".join(
        f"{round(p.start * 1e7)} {round(p.end * 1e7)} {p.label.lower()}\n" for p in utterance().phones
    ).encode()


def seed_festival() -> bytes:
    rows = "".join(f"{p.end:.4f} 125 {p.label.lower()}\n" for p in utterance().phones)
    return ("separator ;\nnfields 1\n#\n" + rows.replace(" sil\n", " pau\n")).encode()


def seed_timeline() -> bytes:
    u = utterance()
    return _written(lambda p: speech.write_timeline(p, u), ".json")


def seed_track() -> bytes:
    u = utterance()
    t = np.arange(0, u.duration, 0.04)
    pts = np.asarray(Head.load(HEAD, fitted=False).shape("SIL"))[None].repeat(len(t), 0)
    buf = io.BytesIO()
    np.savez(buf, points=pts, times=t, tracked=np.ones(len(t), bool), phones=np.array(u.labels),
             phone_start=np.array([p.start for p in u.phones]), phone_end=np.array([p.end for p in u.phones]))  # fmt: skip
    return buf.getvalue()


def seed_wav() -> bytes:
    u = speech.say_text("hi")
    return _written(lambda p: render.write_wav(p, u.audio, u.sample_rate), ".wav")


def seed_video() -> bytes:
    import imageio.v3 as iio

    frames = np.zeros((6, 32, 32, 3), np.uint8)
    frames[:, 8:24, 8:24] = 200
    return _written(lambda p: iio.imwrite(p, frames, extension=".mp4", fps=25, codec="libx264"), ".mp4")


def seed_idle() -> bytes:
    """A small ``idle.npz`` for the 96-pixel test head: two blink sequences and a motion model."""
    rng = np.random.default_rng(0)
    blinks = living.Blinks(
        tuple(rng.integers(0, 255, (n, 8, 30, 3), dtype=np.uint8) for n in (4, 5)), (20, 28, 30, 60),
        np.ones((8, 30), np.float32), 25.0, np.array([0.16, 0.2, 0.3]), 25.0,
    )  # fmt: skip
    coef = np.zeros((2, 4, 2))
    coef[..., 0], coef[..., 1] = 1.5, -0.6
    motion = living.Motion(coef, np.full((2, 4), 0.01), np.array([48.0, 50.0]), 25.0)
    return _written(lambda p: living.Idle(blinks, motion, (96, 96), {"blink_rate": 25.0}).save(p), ".npz")


# ---- the readers --------------------------------------------------------------------------------


def read_head_file(name: str) -> Callable[[Path], object]:
    """Head.load of a copy of the test head with `name` replaced by the fuzzed file."""

    def read(path: Path):
        folder = path.parent / "head"  # made by check_reader
        shutil.copy(path, folder / name)
        return Head.load(folder)

    return read


def read_fit_config(path: Path):
    import fitting.__main__ as cli

    return cli.read_config(str(path))


def read_track(path: Path):
    from fitting.data import read_track as read

    return read(path)


def read_video(path: Path):
    from jaxtalk.capture.build import read_frames

    return read_frames(path)


#: name → (file name, the valid file's bytes, the reader)
READERS: dict[str, tuple[str, Callable[[], bytes], Callable[[Path], object]]] = {
    "textgrid-long": ("a.TextGrid", seed_textgrid, speech.read_textgrid),
    "textgrid-short": ("a.TextGrid", seed_textgrid_short, speech.read_textgrid),
    "lab-htk": ("a.lab", seed_htk, speech.read_lab),
    "lab-festival": ("a.lab", seed_festival, speech.read_lab),
    "grid-align": ("a.align", lambda: (DATA / "grid" / "bbaf2n.align").read_bytes(), speech.read_grid_align),
    "timeline": ("a.json", seed_timeline, speech.read_timeline),
    "manifest-csv": (
        "jobs.csv",
        lambda: b"text,out,fps\nHi there.,hi.mp4,25\nGood bye.,bye.gif,\n",
        render.read_manifest,
    ),
    "manifest-jsonl": (
        "jobs.jsonl",
        lambda: b'{"text": "Hi.", "out": "hi.mp4"}\n{"text": "Bye.", "out": "b.gif", "fps": 30}\n',
        render.read_manifest,
    ),
    "render-config": (
        "render.toml",
        lambda: (DATA.parent.parent / "configs" / "render.toml").read_bytes(),
        render.read_config,
    ),
    "fit-config": (
        "fit.toml",
        lambda: (DATA.parent.parent / "configs" / "fit.toml").read_bytes(),
        read_fit_config,
    ),
    "head-toml": ("head.toml", lambda: (HEAD / "head.toml").read_bytes(), read_head_file("head.toml")),
    "points-json": (
        "points.json",
        lambda: (HEAD / "points.json").read_bytes(),
        read_head_file("points.json"),
    ),
    "head-idle": ("idle.npz", seed_idle, read_head_file("idle.npz")),
    "params-npz": (
        "params.npz",
        lambda: (default_head_path() / "coarticulation.npz").read_bytes(),
        FittedParams.load,
    ),
    "track-npz": ("track.npz", seed_track, read_track),
    "cues-tsv": ("a.tsv", lambda: (DATA / "rhubarb" / "hi.tsv").read_bytes(), cues.read),
    "cues-xml": ("a.xml", lambda: (DATA / "rhubarb" / "hi.xml").read_bytes(), cues.read),
    "cues-json": ("a.json", lambda: (DATA / "rhubarb" / "hello-there.json").read_bytes(), cues.read),
    "cues-dat": ("a.dat", lambda: (DATA / "rhubarb" / "moho-switch.dat").read_bytes(), cues.read),
    "cue-map": ("cues.toml", lambda: cues.DEFAULT_TABLE.read_bytes(), cues.load_cue_map),
    "audio": ("a.wav", seed_wav, speech.read_audio),
    "video": ("a.mp4", seed_video, read_video),
}


@functools.cache
def seed_of(name: str) -> bytes:
    return READERS[name][1]()


# ---- mutations ----------------------------------------------------------------------------------


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [data]


@st.composite
def mutate_text(draw, data: bytes) -> bytes:
    op = draw(
        st.sampled_from(
            ["truncate", "flip", "drop", "duplicate", "swap", "number", "encoding", "bom", "crlf", "insert"]
        )
    )
    if op == "truncate":
        return data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    if op == "flip":
        out = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            if out:
                out[draw(st.integers(0, len(out) - 1))] = draw(st.integers(0, 255))
        return bytes(out)
    if op in ("drop", "duplicate", "swap"):
        lines = _lines(data)
        i = draw(st.integers(0, len(lines) - 1))
        if op == "drop":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        else:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        return b"".join(lines)
    if op == "number":
        spans = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", data)]
        if not spans:
            return data
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        return data[:a] + draw(st.sampled_from(NUMBERS)).encode() + data[b:]
    if op == "encoding":
        text = data.decode("utf-8", "replace")
        return text.encode(draw(st.sampled_from(["utf-16", "utf-16-le", "latin-1", "cp1252"])), "replace")
    if op == "bom":
        return b"\xef\xbb\xbf" + data
    if op == "crlf":
        return data.replace(b"\n", b"\r\n")
    i = draw(st.integers(0, len(data)))
    return data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i:]


@st.composite
def mutate_npz(draw, data: bytes) -> bytes:
    """An ``.npz`` with one array replaced (NaN, inf, huge, negative, empty, another shape or
    dtype) or removed."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = draw(st.sampled_from(sorted(arrays)))
    a = arrays[key]
    op = draw(
        st.sampled_from(["nan", "inf", "huge", "negative", "empty", "reshape", "strings", "drop", "scalar"])
    )
    if op == "drop":
        del arrays[key]
    elif op == "empty":
        arrays[key] = a.reshape(-1)[:0]
    elif op == "reshape":
        arrays[key] = a.reshape(-1)[: max(a.size - 1, 0)]
    elif op == "strings":
        arrays[key] = np.array(["x"] * max(a.size, 1))
    elif op == "scalar":
        arrays[key] = np.array(draw(st.sampled_from([0, -1, 1e308, float("nan")])))
    elif a.dtype.kind == "f" and a.size:
        b = a.copy()
        b.flat[draw(st.integers(0, a.size - 1))] = {
            "nan": np.nan,
            "inf": np.inf,
            "huge": 1e300,
            "negative": -1e3,
        }[op]
        arrays[key] = b
    elif a.dtype.kind in "iub" and a.size:
        b = a.astype(np.int64)
        b.flat[draw(st.integers(0, a.size - 1))] = {
            "nan": -1,
            "inf": 2**40,
            "huge": 2**62,
            "negative": -(2**31),
        }[op]
        arrays[key] = b
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def inputs(name: str):
    seed = seed_of(name)
    options = [mutate_text(seed), st.binary(max_size=512)]
    if READERS[name][0].endswith(".npz"):
        options.append(mutate_npz(seed))
    return st.one_of(*options)


# ---- the property -------------------------------------------------------------------------------


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang(f"no answer in {DEADLINE} s")


def check_intervals(name: str, got) -> None:
    """What a timing reader returns (intervals, or a TextGrid's (phones, words)) holds finite,
    non-negative times, each interval ending at or after its start."""
    for intervals in got if isinstance(got, tuple) else (got,):
        if isinstance(intervals, list) and intervals and isinstance(intervals[0], speech.Interval):
            times = np.array([(iv.start, iv.end) for iv in intervals])
            assert np.all(np.isfinite(times)) and np.all(times >= 0), f"{name}: bad times {times}"
            assert np.all(times[:, 1] >= times[:, 0]), f"{name}: an interval ends before it starts"


def check_reader(name: str, data: bytes) -> None:
    file_name, _, reader = READERS[name]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / file_name
        path.write_bytes(data)
        if name.startswith(("head", "points")):
            shutil.copytree(HEAD, Path(d) / "head")
        before = sorted(Path(d).rglob("*"))
        old = signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(DEADLINE)
        try:
            got = reader(path)
            check_intervals(name, got)
        except ValueError as err:
            message = str(err)
            assert str(path) in message or str(path.parent / "head") in message, (
                f"{name}: {message!r} names no file"
            )
            assert "\n" not in message.strip(), f"{name}: more than one line: {message!r}"
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)
        if not name.startswith(("head", "points")):  # those readers copy the file into the head
            assert sorted(Path(d).rglob("*")) == before, f"{name}: the reader wrote files"


def test_every_seed_is_valid():
    """The mutations start from files that every reader takes."""
    for name in READERS:
        file_name, _, reader = READERS[name]
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / file_name
            path.write_bytes(seed_of(name))
            if name.startswith(("head", "points")):
                shutil.copytree(HEAD, Path(d) / "head")
            reader(path)


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_fuzzed(name, request):
    # the video reader starts ffmpeg for every example (0.2 s each): fewer of them in the default run
    examples = 3000 if request.config.getoption("fuzz_long") else 60 if name == "video" else 200

    @settings(
        max_examples=examples,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        deadline=None,
        database=None,
    )
    @given(data=inputs(name))
    def run(data):
        check_reader(name, data)

    run()


# ---- the corpus of bad files, and the command lines given them ---------------------------------

BAD = DATA / "bad"
ERRORS = json.loads((BAD / "errors.json").read_text(encoding="utf-8"))


def _placed(name: str, folder: Path) -> Path:
    """The corpus file `name` copied into `folder` under its reader's file name (into a copy of the
    test head for the head's files)."""
    file_name = READERS[ERRORS[name]["reader"]][0]
    path = folder / file_name
    shutil.copy(BAD / name, path)
    if ERRORS[name]["reader"].startswith(("head", "points")):
        shutil.copytree(HEAD, folder / "head")
        shutil.copy(BAD / name, folder / "head" / file_name)
    return path


def test_the_corpus_is_large_and_covers_every_reader():
    assert len(ERRORS) >= 30
    assert {e["reader"] for e in ERRORS.values()} >= set(READERS) - {"textgrid-short", "lab-festival"}


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_bad_file_gives_its_error(name, tmp_path):
    path = _placed(name, tmp_path)
    with pytest.raises(ValueError) as err:
        READERS[ERRORS[name]["reader"]][2](path)
    expected = ERRORS[name]["error"].replace("{path}", str(path)).replace("{head}", str(tmp_path / "head"))
    if ERRORS[name].get("prefix"):  # the rest is ffmpeg's, and its wording varies by version
        assert str(err.value).startswith(expected)
    else:
        assert str(err.value) == expected


def _cli(reader: str, path: Path, tmp: Path) -> tuple[str, list[str]] | None:
    """The command line that reads a file of `reader`, given `path`, as (module, argv)."""
    wav = tmp / "ok.wav"
    if not wav.exists():
        wav.write_bytes(seed_of("audio"))
    out = str(tmp / "out.mp4")
    if reader.startswith(("textgrid", "lab", "grid")):
        return "jaxtalk.speech", ["--audio", str(wav), "--alignment", str(path)]
    if reader == "audio":
        (tmp / "ok.TextGrid").write_bytes(seed_of("textgrid-long"))
        return "jaxtalk.speech", ["--audio", str(path), "--alignment", str(tmp / "ok.TextGrid")]
    if reader.startswith("manifest"):
        return "jaxtalk.render", ["--manifest", str(path)]
    if reader == "render-config":
        return "jaxtalk.render", ["--config", str(path), "--text", "Hi.", "-o", out]
    if reader.startswith(("head", "points")):
        return "jaxtalk.head", ["show", str(tmp / "head"), "--out", str(tmp / "sheet.png")]
    if reader == "params-npz":
        return "jaxtalk.render", ["--params", str(path), "--text", "Hi.", "-o", out]
    if reader == "fit-config":
        return "fitting", ["--config", str(path), "--tracks", str(tmp), "--out", str(tmp / "p.npz")]
    if reader == "cue-map":
        return "jaxtalk.speech", [
            "Hi.",
            "--cues",
            str(tmp / "x.tsv"),
            "--cue-map",
            str(path),
            "--cues-from",
            "phones",
        ]
    if reader == "video":
        return "jaxtalk.capture", [
            "build",
            "--video",
            str(path),
            "--transcript",
            "hi",
            "--out",
            str(tmp / "h"),
        ]
    return None  # timelines, tracks and cue files are read by the library, not a command line


CLI_CASES = [n for n in sorted(ERRORS) if ERRORS[n]["reader"] not in ("timeline", "track-npz") and
             not ERRORS[n]["reader"].startswith("cues")]  # fmt: skip


@pytest.mark.parametrize("name", CLI_CASES)
def test_cli_given_a_bad_file_exits_2_with_one_line(name, tmp_path, capsys):
    import importlib

    path = _placed(name, tmp_path)
    module, argv = _cli(ERRORS[name]["reader"], path, tmp_path)
    where = {"jaxtalk.head": "jaxtalk.head", "jaxtalk.render": "jaxtalk.render"}.get(
        module, f"{module}.__main__"
    )
    main = importlib.import_module(where).main
    try:
        status = main(argv)
    except SystemExit as exit:
        status = exit.code
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error:"), err
    assert not (tmp_path / "out.mp4").exists() and not (tmp_path / "p.npz").exists()
