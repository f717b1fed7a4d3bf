"""One-take capture: GRID s1 sentences joined into one long take (with a false start, a sentence off
the script and one skipped), read against its script, built into a head whose lips close."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dlib")
pytest.importorskip("face_recognition_models")

from jaxtalk import features
from jaxtalk.capture import build
from jaxtalk.head import Head
from jaxtalk.speech import align_file, grid_transcript

CLIP = Path(__file__).parent / "data" / "grid" / "bbaf2n.mpg"
GRID = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "video"
#: The script, in reading order; the take reads all but SKIPPED.
SCRIPT = ("brbm7s", "pbwp7s", "lrar2p", "prav8n", "lgbs8p", "swib3s", "pwwy4p")
SKIPPED = "lrar2p"
OFF_SCRIPT = "bwat3s"


def test_a_stretch_of_a_video_is_read_frame_exactly():
    whole, fps = build.read_frames(CLIP)
    for first in range(1, 14):  # every place in its 12-frame groups of pictures
        part, part_fps = build.read_frames(CLIP, first, 4)
        assert part_fps == fps and len(part) == 4
        for k, frame in enumerate(part):
            assert np.array_equal(frame, whole[first + k])
    tail, _ = build.read_frames(CLIP, len(whole) - 2, 10)
    assert len(tail) == 2
    # a clip that is a stretch of the video, from its first frame or later, reads only its stretch
    from jaxtalk.capture import tracking
    from jaxtalk.speech import read_audio

    audio, rate = read_audio(CLIP)
    tracker, reference = tracking.Tracker(), None
    for start in (0.0, 1.2):
        segment = build.Segment(CLIP, "bin blue at f two now", start, start + 1.0, "part")
        clip, reference = build.process_clip(segment, segment.transcript, tracker, reference, 128, None)
        first = round(start * fps)
        assert clip.first_frame == first and len(clip.times) == 25
        frames = build.clip_frames(clip)
        assert len(frames) == 25 and all(np.array_equal(f, whole[first + k]) for k, f in enumerate(frames))
        sound, sound_rate = build.clip_audio(clip)
        assert sound_rate == rate and np.array_equal(sound, audio[round(first / fps * rate) :][: len(sound)])
        assert abs(len(sound) / rate - 1.0) < 1e-3


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """The take (an mp4 made by ffmpeg from the GRID videos) and where each piece starts in it."""
    if not GRID.is_dir():
        pytest.skip(f"the GRID s1 data is not at {GRID}")
    import imageio_ffmpeg

    folder = tmp_path_factory.mktemp("take")
    pieces = [("pbwp7s", 1.3)]  # a false start: the first 1.3 s (half a second of speech)
    pieces = [(SCRIPT[0], None), *pieces, (SCRIPT[1], None), (SCRIPT[3], None), (OFF_SCRIPT, None),
              *[(name, None) for name in SCRIPT[4:]]]  # fmt: skip
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y"]
    for name, cut in pieces:
        cmd += (["-t", str(cut)] if cut else []) + ["-i", str(GRID / f"{name}.mpg")]
    joined = "".join(f"[{k}:v][{k}:a]" for k in range(len(pieces))) + f"concat=n={len(pieces)}:v=1:a=1[v][a]"
    path = folder / "take.mp4"
    cmd += ["-filter_complex", joined, "-map", "[v]", "-map", "[a]", "-c:v", "libx264", "-crf", "18",
            "-pix_fmt", "yuv420p", "-c:a", "aac", str(path)]  # fmt: skip
    subprocess.run(cmd, check=True)
    starts, t = {}, 0.0
    for name, cut in pieces:
        starts.setdefault(name if not cut else "false start", t)
        t += cut if cut else 3.0  # every GRID s1 video is 75 frames at 25 fps
    script = folder / "prompts.txt"
    script.write_text("# the test's script\n" + "\n".join(grid_transcript(n) for n in SCRIPT) + "\n")
    return path, script, starts


def test_a_head_from_one_take_of_a_script(take, tmp_path):
    path, script, starts = take
    out, tracks = tmp_path / "head", tmp_path / "tracks"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxtalk.capture", "build", "--video", str(path), "--script", str(script),
         "--out", str(out), "--tracks", str(tracks), "--samples", "2"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "found 6 of the 7 sentences" in proc.stdout
    skipped_line = 2 + SCRIPT.index(SKIPPED)
    assert (
        f"prompts.txt, line {skipped_line}: {grid_transcript(SKIPPED)!r} not found in the take" in proc.stderr
    )
    # the off-script sentence resembles line 7 ("bin white at t three soon", "set white in b three
    # soon"): line 7's own reading fits better and is kept
    assert "line 7: read more than once; the reading that fits best, at 17.0 s" in proc.stderr
    report = json.loads((out / "build-report.json").read_text())
    said = report["script"]
    assert [f["line"] for f in said["found"]] == [2 + SCRIPT.index(n) for n in SCRIPT if n != SKIPPED]
    assert said["not_found"] == [{"line": skipped_line, "text": grid_transcript(SKIPPED)}]
    assert said["read_again"] == [7]
    # the false start (half a second of speech) and any clicks at the joins are counted, not listed
    short = [u for u in said["unmatched_speech"] if u["end"] - u["start"] < 0.8]
    assert re.search(rf"warning: {len(short)} short sounds? fits? no sentence \(under 0\.8 s", proc.stderr)
    assert proc.stderr.count("fits no sentence of") == len(said["unmatched_speech"]) - len(short)
    off = [u["start"] for u in said["unmatched_speech"]]
    assert any(abs(t - (starts["false start"] + 0.6)) < 0.3 for t in off), off
    assert sorted(p.name for p in tracks.glob("*.npz")) == sorted(
        f"take-line{f['line']:03d}.npz" for f in said["found"]
    )
    # each sentence found where it was put into the take, and aligned as the video alone is
    for f in said["found"]:
        name = SCRIPT[f["line"] - 2]
        alone = [
            p for p in align_file(GRID / f"{name}.mpg", grid_transcript(name)).phones if p.label != "SIL"
        ]
        track = np.load(tracks / f"take-line{f['line']:03d}.npz")
        labels = [str(p) for p in track["phones"]]
        spoken = [k for k, p in enumerate(labels) if p != "SIL"]
        assert [labels[k] for k in spoken] == [p.label for p in alone], name
        first = round(f["clip"][0] * 25) / 25  # the clip starts at a frame
        moved = [
            first + track["phone_start"][k] - (starts[name] + p.start)
            for k, p in zip(spoken, alone, strict=True)
        ]
        # pocketsphinx's boundaries move a frame or two with the context (the take's audio is AAC)
        assert np.median(np.abs(moved)) <= 0.02 and np.max(np.abs(moved)) < 0.1, (name, np.round(moved, 3))
        assert (
            f["start"] - 0.3 < starts[name] + alone[0].start and f["end"] + 0.3 > starts[name] + alone[-1].end
        )
    # the coverage report counts the take's phones; the lips close on the bilabials
    cover = report["coverage"]["phones"]
    assert cover["B"]["samples"] >= 1 and cover["P"]["samples"] >= 1 and cover["M"]["samples"] >= 1
    said_in_tracks = Counter(str(p) for t in tracks.glob("*.npz") for p in np.load(t)["phones"])
    assert {p: c["occurrences"] for p, c in cover.items() if c["occurrences"]} == dict(said_in_tracks)
    assert said_in_tracks["B"] >= 4 and said_in_tracks["P"] >= 4 and said_in_tracks["M"] >= 1
    assert "bilabial" not in report["coverage"]["missing_critical"]
    assert report["bpm_closed_fraction_centre"] >= 0.9
    head = Head.load(out, fitted=False)
    gap = {p: features.inner_gap(np.asarray(head.points[p])[None])[0] for p in ("B", "P", "M", "AY", "EY")}
    width = features.mouth_width(np.asarray(head.points["SIL"])[None])[0]
    assert max(gap["B"], gap["P"], gap["M"]) < 0.05 * width, gap
    assert min(gap["AY"], gap["EY"]) > 0.1 * width, gap
