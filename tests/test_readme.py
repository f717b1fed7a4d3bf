"""The README and docs/ cannot rot: their Python examples run, their quick commands run for real,
and every option of their long commands (a whole corpus to track, a full fit) is one the command
accepts.

Code blocks marked ```py (not ```python) are examples that need what no test can make, a SLURM
cluster, or that run until stopped, a server: they are shown, not run.

The user's files they name (`me.wav`, `me.ogg`, `me.txt`, `me.TextGrid`, `jobs.csv`) are made
first: espeak-ng speech of "what I said", its text and alignment, and a one-row manifest.
``jaxtalk-rhubarb`` commands run as ``python -m jaxtalk.cues``, the same program.
"""

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jaxtalk.head import default_head_path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [
    block
    for doc in DOCS
    for block in re.findall(r"```(\w*)\n(.*?)```", doc.read_text(encoding="utf-8"), re.S)
]

# Commands that take minutes or need what a test cannot make (a corpus, a video of "me"): their
# options are checked against --help instead of running them.
LONG = ("jaxtalk.capture build", "jaxtalk.capture idle", "jaxtalk.capture footage", "fitting", "pytest")
# Commands on the head the reader builds first (`my-head`): checked against --help too.
BUILT = "my-head"
# Commands that start a Dask cluster: tests/test_batch.py runs them (a cluster costs seconds to
# start), so here their options are checked against --help.
CLUSTER = ("--workers", "--scheduler")
# Servers run until stopped: tests/test_serve.py starts them; here their options are checked.
SERVERS = ("jaxtalk.serve", "jaxtalk.serve.load")
# Commands whose engine may be absent (Flite / Festival are system packages).
NEEDS = {"--engine flite": "flite"}


def commands() -> list[str]:
    """Every `python -m …` and `jaxtalk-rhubarb …` command of the shell blocks, continuation lines
    joined."""
    out = []
    for lang, body in BLOCKS:
        if lang != "bash":
            continue
        body = body.replace("\\\n", " ")
        for line in body.splitlines():
            line = line.split("  #")[0].strip()
            for part in line.split("&&"):
                part = part.strip()
                if part.startswith("python -m "):
                    out.append(part)
                elif part.startswith("jaxtalk-rhubarb "):
                    out.append("python -m jaxtalk.cues" + part.removeprefix("jaxtalk-rhubarb"))
    return out


def module_of(cmd: str) -> str:
    words = shlex.split(cmd)[2:]
    sub = [w for w in words[1:2] if not w.startswith("-") and w in ("build", "idle", "footage", "show")]
    return " ".join(words[:1] + sub)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    from jaxtalk import render, speech

    d = tmp_path_factory.mktemp("readme")
    utt = speech.say_text("what I said")
    render.write_wav(d / "me.wav", utt.audio, utt.sample_rate)
    import soundfile

    soundfile.write(d / "me.ogg", utt.audio, utt.sample_rate, format="OGG", subtype="VORBIS")
    (d / "me.txt").write_text("what I said\n", encoding="utf-8")
    speech.write_textgrid(d / "me.TextGrid", utt.phones, utt.words, duration=utt.duration)
    # what `python -m fitting … --out params.npz` writes (that command itself is checked by --help)
    shutil.copy(default_head_path() / "coarticulation.npz", d / "params.npz")
    (d / "jobs.csv").write_text("text,out\nHi there.,hi.mp4\nGood bye.,bye.gif\n", encoding="utf-8")
    return d


@pytest.fixture
def inputs(workdir, tmp_path):
    """A folder of its own for each command, with the user's files in it."""
    for f in workdir.iterdir():
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


def test_the_readme_has_commands_to_check():
    mods = {module_of(c) for c in commands()}
    assert {
        "jaxtalk.render",
        "jaxtalk.speech",
        "jaxtalk.head show",
        "jaxtalk.cues",
        "jaxtalk.capture build",
        "fitting",
    } <= mods


@pytest.mark.parametrize("cmd", sorted(set(commands())))
def test_command(cmd, inputs):
    mod = module_of(cmd)
    words = shlex.split(cmd)
    built = BUILT in words and mod != "jaxtalk.capture build"
    if mod in LONG or mod.split()[0] in LONG + SERVERS or any(opt in words for opt in CLUSTER) or built:
        res = subprocess.run([sys.executable, "-m", *mod.split(), "--help"], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        for opt in (w for w in words if w.startswith("--")):
            assert opt in res.stdout, f"{cmd!r}: {mod} has no option {opt}"
        return
    for needle, program in NEEDS.items():
        if needle in cmd and shutil.which(program) is None:
            pytest.skip(f"{program} is not installed")
    res = subprocess.run([sys.executable, *words[1:], *(["--force"] if "render" in mod else [])],
                         capture_output=True, text=True, cwd=inputs, timeout=600)  # fmt: skip
    assert res.returncode == 0, f"{cmd}\n{res.stderr}"
    assert "Traceback" not in res.stderr
    for out in (w for w in words if re.search(r"\.(mp4|gif|wav|json|tsv|png|dat)$", w)):
        assert (inputs / out).exists() and (inputs / out).stat().st_size > 0, f"{cmd}: no {out}"


@pytest.mark.parametrize("index", [i for i, (lang, _) in enumerate(BLOCKS) if lang == "python"])
def test_python_example(index, inputs):
    code = BLOCKS[index][1]
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=inputs, timeout=600
    )
    assert res.returncode == 0, f"{code}\n{res.stderr}"
    # no alarming warnings either (JAX's fork warning once came from write_video's ffmpeg)
    assert "Warning" not in res.stderr, f"{code}\n{res.stderr}"
