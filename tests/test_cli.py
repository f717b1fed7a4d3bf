"""Every command line's usage errors: one line naming the flag, a pointer to --help, exit code 2."""

import subprocess
import sys

import pytest

COMMANDS = [
    ("jaxtalk.render", ["--text", "hi"]),
    ("jaxtalk.speech", ["hi"]),
    ("jaxtalk.capture", ["build", "--out", "h"]),
    ("jaxtalk.capture", ["prompts", "--out", "p.txt"]),
    ("jaxtalk.head", ["show", "h", "--out", "s.png"]),
    ("jaxtalk.demo", []),
    ("jaxtalk.serve", []),
    ("jaxtalk.serve.load", []),
    ("fitting", ["--tracks", "t", "--out", "p.npz"]),
]


@pytest.mark.parametrize("module, args", COMMANDS, ids=[" ".join([m, *a[:1]]) for m, a in COMMANDS])
def test_an_unknown_flag_is_one_line_with_a_pointer_to_help(tmp_path, module, args):
    proc = subprocess.run([sys.executable, "-m", module, *args, "--no-such-flag"], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: unrecognized arguments: --no-such-flag (see python -m ")
    assert lines[0].endswith(" --help)") and list(tmp_path.iterdir()) == []


def test_a_missing_required_flag_names_it():
    proc = subprocess.run([sys.executable, "-m", "fitting"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "the following arguments are required: --tracks, --out" in proc.stderr
