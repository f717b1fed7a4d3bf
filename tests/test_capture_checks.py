"""The head builder's checks on what it is given: one person only (dlib's face descriptor), and a
coverage report that warns, or with ``--strict`` fails, when a critical viseme class is missing."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dlib")

from jaxtalk import phones, render, speech
from jaxtalk.capture import build, tracking

CLIP = Path(__file__).parent / "data" / "grid" / "bbaf2n.mpg"
TRANSCRIPT = "bin blue at f two now"
GRID = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1"
#: "lay green with g three soon": no B, P, M, no F, V, no open vowel
NO_LIPS = GRID / "video" / "lgwg3s.mpg"


@pytest.fixture(scope="module")
def stranger(tmp_path_factory) -> Path:
    """A video of someone else: scikit-image's astronaut photograph (Eileen Collins, NASA, public
    domain), still, saying "hello there" with espeak-ng's voice."""
    from skimage import data
    from skimage.transform import resize

    photo = data.astronaut()[20:260, 100:340]  # her head and shoulders, the face about half the height
    face = (resize(photo, (288, 288), anti_aliasing=True) * 255).astype(np.uint8)
    utt = speech.say_text("hello there")
    n = round(utt.duration * 25)
    path = tmp_path_factory.mktemp("stranger") / "astronaut.mp4"
    render.write_video(path, [face] * n, utt.audio, utt.sample_rate, fps=25)
    return path


@pytest.fixture(scope="module")
def mixed(stranger):
    """The test clip and the stranger's, processed with the identity check off."""
    clips, _, _ = build.process_clips([(CLIP, TRANSCRIPT), (stranger, "hello there")], None, 128, None,
                                      allow_mixed=True)  # fmt: skip
    return clips


def test_a_video_of_another_person_is_refused_and_named(mixed):
    ours, theirs = mixed
    assert build.face_distance(ours, theirs) >= tracking.SAME_PERSON
    with pytest.raises(
        ValueError, match=r"astronaut\.mp4: not the person of .*bbaf2n\.mpg \(face descriptors"
    ):
        build.same_person(ours, theirs)
    # another frame of the same speaker, mouth open: well under the threshold
    frames, _ = build.read_frames(CLIP)
    later = dataclasses.replace(ours, descriptor=tracking.Tracker().descriptor(frames[40]))
    assert build.same_person(ours, later) < 0.4


def test_the_command_line_refuses_mixed_people(stranger, tmp_path):
    cmd = [sys.executable, "-m", "jaxtalk.capture", "build", "--video", str(CLIP), "--transcript", TRANSCRIPT,
           "--video", str(stranger), "--transcript", "hello there", "--out", str(tmp_path / "h"), "--size", "128"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "astronaut.mp4: not the person of" in proc.stderr
    assert "--allow-mixed" in proc.stderr and "Traceback" not in proc.stderr and "os.fork" not in proc.stderr
    assert not (tmp_path / "h").exists()


def test_coverage_of_a_head_with_every_critical_class(mixed):
    clips = mixed[:1]
    chosen = {p.label: [(0, 0)] for p in clips[0].phones}
    cover = build.coverage(clips, chosen)
    assert cover["missing_critical"] == []
    assert cover["phones"]["B"] == {"occurrences": 2, "samples": 1}
    assert cover["phones"]["P"]["borrows"] == "B" and cover["phones"]["P"]["from_class"] == "bilabial"
    del chosen["B"]
    cover = build.coverage(clips, chosen)
    assert cover["missing_critical"] == ["bilabial"] and cover["phones"]["B"]["borrows"] == phones.SILENCE


@pytest.mark.skipif(not NO_LIPS.is_file(), reason="the shared GRID s1 data is absent")
def test_a_build_without_lip_closures_warns_and_strict_fails(tmp_path):
    transcript = speech.grid_transcript(NO_LIPS.stem)
    cmd = [sys.executable, "-m", "jaxtalk.capture", "build", "--video", str(NO_LIPS), "--transcript", transcript,
           "--out", str(tmp_path / "h"), "--size", "128"]  # fmt: skip
    tracks = ["--tracks", str(tmp_path / "tracks" / "s1")]  # its parent is made only on success
    proc = subprocess.run([*cmd, *tracks, "--strict"], capture_output=True, text=True, timeout=300)
    assert (
        proc.returncode == 2
        and "no bilabial viseme of its own" in proc.stderr
        and "(--strict)" in proc.stderr
    )
    assert list(tmp_path.iterdir()) == []  # neither the head, nor the tracks, nor a temporary folder
    proc = subprocess.run([*cmd, *tracks], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h", "tracks"]
    assert (tmp_path / "tracks" / "s1" / f"{NO_LIPS.stem}.npz").is_file()
    report = json.loads((tmp_path / "h" / "build-report.json").read_text())
    missing = report["coverage"]["missing_critical"]
    assert {"bilabial", "labiodental", "open vowel"} <= set(missing)
    assert all(f"warning: no {cls} viseme of its own" in proc.stderr for cls in missing)
    assert "warning: no bilabial viseme of its own (M, B, P): the head borrows SIL" in proc.stderr
    assert "'Bob may pay a big bill by May.'" in proc.stderr
    assert "borrowed: " in proc.stdout and "B from SIL (silence)" in proc.stdout
    assert report["coverage"]["phones"]["B"] == {"occurrences": 0, "samples": 0, "borrows": "SIL",
                                                 "from_class": "silence"}  # fmt: skip
    assert report["coverage"]["phones"]["IY"]["occurrences"] == 3  # green, g, three
