"""The renderer's frames for fixed utterances, pinned to within rounding.

The utterances are hand-made alignments (no TTS, no audio), rendered with two heads and their
fitted parameters, the head still and without blinks (what perception experiments need: the
frames of a static face, unchanged by the living face's motion and blinks):

- ``old-format``: `tests/data/heads/grid-s1-96`, a head in the one-image-per-viseme format (uniform
  parameters), in every mode such a head has. Its pins never change: old heads render as they
  always did.
- ``default``: the shipped head, in every mode.
- ``selection``: the shipped head's sample selection (the samples mode's two samples per frame
  and the weight of the second) for a longer utterance (4.7 s, 47 phones), which makes enough
  choices to notice a change of its costs (by 20 %; within ±15 % of the switch cost its choices
  stay the same). Its frames are the samples warped as the default head's samples case pins.

`tests/data/render/frames/` holds the frames themselves, one lossless video a case (H.264 in RGB
at qp 0: decoded, it gives back the exact bytes), and the selection as JSON.

**The tolerance.** A frame matches its pin when no value is more than 1 grey level off and at most
`SHARE` (0.5 %) of its values differ at all. Float rounding moves a value across a rounding edge
of the final uint8 now and then, and never by more than one level: between XLA's AVX2 and SSE4.2
code (``XLA_FLAGS=--xla_cpu_max_isa=SSE4_2``) the worst frame of any case differs in 0.023 % of
its values, each by one level, and OpenBLAS's Haswell kernels change nothing. A change of the
picture is far outside it: one viseme's points moved by 0.5 px change up to 23 % of a frame's
values, by up to 19 levels; a switch cost 20 % off (8 or 12 instead of 10) changes the selection's
samples;
samples without their colour matching change every value (`test_a_small_change_is_caught`).

A change that is meant to change the default head's frames (a rebuilt head, a new fit) regenerates
them with ``python tests/test_frames_pinned.py default selection`` and says so in its commit
message; any other change leaves them as they are.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxtalk import render
from jaxtalk.head import Head, colour_unmatched, default_head_path
from jaxtalk.plan import plan
from jaxtalk.render._synth import Synthesiser
from jaxtalk.speech.utterance import Interval, Utterance

PINS = Path(__file__).parent / "data" / "render" / "frames"
OLD_HEAD = Path(__file__).parent / "data" / "heads" / "grid-s1-96"
OLD_MODES = ("coarticulated", "paper", "linear", "crossfade", "nearest")
#: The largest difference of one value from its pin, in grey levels, that rounding may make.
LEVELS = 1
#: The largest share of a frame's values that may differ from the pin at all.
SHARE = 0.005

#: "Bob bought a big map", and its phones' durations (seconds).
LABELS = "SIL B AA B B AO T AH B IH G M AE P SIL".split()
DURATIONS = (0.1, 0.07, 0.12, 0.06, 0.07, 0.14, 0.06, 0.05, 0.06, 0.08, 0.07, 0.08, 0.13, 0.09, 0.1)
#: "Bob bought a big map for his mother; then he played with the green ball"
LONG_LABELS = (
    "SIL B AA B B AO T AH B IH G M AE P F AO R HH IH Z M AH DH ER SIL DH EH N HH IY P L EY D W IH DH "
    "DH AH G R IY N B AO L SIL"
).split()
LONG_DURATIONS = (
    0.12, 0.07, 0.12, 0.1, 0.06, 0.09, 0.09, 0.06, 0.12, 0.06, 0.09, 0.1, 0.09, 0.1, 0.12, 0.14, 0.08,
    0.11, 0.11, 0.08, 0.05, 0.14, 0.08, 0.08, 0.2, 0.1, 0.09, 0.12, 0.05, 0.11, 0.08, 0.06, 0.11, 0.13,
    0.07, 0.11, 0.08, 0.12, 0.11, 0.07, 0.12, 0.11, 0.11, 0.12, 0.09, 0.12, 0.12,
)  # fmt: skip


def utterance(labels=LABELS, durations=DURATIONS) -> Utterance:
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    phones = tuple(
        Interval(p, float(a), float(b)) for p, a, b in zip(labels, edges[:-1], edges[1:], strict=True)
    )
    return Utterance(np.zeros(round(16000 * edges[-1]), np.float32), 16000, phones)


def head_of(which: str) -> Head:
    return Head.load(OLD_HEAD if which == "old-format" else default_head_path())


def frames_of(which: str, mode: str, head: Head | None = None) -> np.ndarray:
    """The frames of one case: (T, H, W, 3) uint8. `head` replaces the case's own, for the
    deliberate changes."""
    head = head_of(which) if head is None else head
    return render.render_utterance(utterance(), head, mode=mode, motion="still", blinks=False).frames


def selection_of(**costs) -> dict[str, list]:
    """The shipped head's selection for the long utterance: per frame the two samples blended and
    the second's weight. `costs` replace the selection's own (the deliberate changes)."""
    head = head_of("default")
    synth = Synthesiser(head, mode="samples")
    synth.selection = {**synth.selection, **costs}
    a, b, w = synth.select(plan(utterance(LONG_LABELS, LONG_DURATIONS), head, fps=25))
    return {"a": np.asarray(a).tolist(), "b": np.asarray(b).tolist(), "w": np.round(w, 6).tolist()}


def selection_mismatches(got: dict, want: dict) -> list[str]:
    """The frames whose samples differ from the pin, or whose weight is 1e-4 or more off."""
    if len(got["a"]) != len(want["a"]):
        return [f"{len(got['a'])} frames, pinned {len(want['a'])}"]
    a, b, w = (np.asarray(got[k]) for k in "abw")
    same = (a == np.asarray(want["a"])) & (b == np.asarray(want["b"]))
    ok = same & (np.abs(w - np.asarray(want["w"])) < 1e-4)
    return [f"frame {k}: samples {a[k]}, {b[k]} at {w[k]:.4f}, pinned {want['a'][k]}, {want['b'][k]} at "
            f"{want['w'][k]:.4f}" for k in np.flatnonzero(~ok)]  # fmt: skip


# the footage mode's frames: tests/test_footage.py, against a plain scikit-image resampling
CASES = [("old-format", m) for m in OLD_MODES] + [("default", m) for m in render.MODES if m != "footage"]
SELECTION = PINS / "selection-samples.json"


def pin_path(which: str, mode: str) -> Path:
    return PINS / f"{which}-{mode}.mkv"


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def write_pin(path: Path, frames: np.ndarray) -> None:
    """`frames` as a lossless video: H.264 in RGB at qp 0 (libx264rgb), which decodes exactly."""
    _, h, w, _ = frames.shape
    cmd = [_ffmpeg(), "-nostdin", "-y", "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", "25", "-i", "-", "-c:v", "libx264rgb", "-qp", "0", "-preset",
           "veryslow", "-fflags", "+bitexact", "-flags:v", "+bitexact", str(path)]  # fmt: skip
    subprocess.run(cmd, input=np.ascontiguousarray(frames).tobytes(), check=True)
    if not np.array_equal(read_pin(path, frames.shape[1:3]), frames):
        raise RuntimeError(f"{path}: the lossless video does not decode to the frames")


def read_pin(path: Path, size: tuple[int, int]) -> np.ndarray:
    h, w = size
    cmd = [_ffmpeg(), "-nostdin", "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    raw = subprocess.run(cmd, capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w, 3)


def mismatches(got: np.ndarray, want: np.ndarray) -> list[str]:
    """What is wrong with `got` against the pinned `want`, a line per frame outside the tolerance
    (empty when every frame is within it)."""
    if got.shape != want.shape:
        return [f"{len(got)} frames of {got.shape[1:]}, pinned {len(want)} of {want.shape[1:]}"]
    d = np.abs(got.astype(np.int16) - want.astype(np.int16)).reshape(len(got), -1)
    worst, share = d.max(axis=1), (d > 0).mean(axis=1)
    return [
        f"frame {k}: {share[k] * 100:.3f} % of its values differ, by up to {worst[k]} grey levels"
        for k in np.flatnonzero((worst > LEVELS) | (share > SHARE))
    ]


def _meta() -> dict:
    return json.loads((PINS / "pins.json").read_text(encoding="utf-8"))


def _skip_without_default(which: str) -> None:
    if which != "old-format" and not (default_head_path() / "head.toml").exists():
        pytest.skip("default head not built")


@pytest.mark.parametrize("which, mode", CASES)
def test_frames_match_the_pinned_ones(which, mode):
    _skip_without_default(which)
    got = frames_of(which, mode)
    wrong = mismatches(got, read_pin(pin_path(which, mode), got.shape[1:3]))
    meta = _meta()
    assert not wrong, (
        f"{which} head, {mode}: {len(wrong)} frames differ from the pinned ones by more than rounding "
        f"(≤ {LEVELS} grey level in ≤ {SHARE * 100:g} % of a frame's values); pinned with jax "
        f"{meta['jax']} on {meta['machine']}, now jax {jax.__version__}:\n  " + "\n  ".join(wrong[:8])
    )


def test_the_selection_matches_its_pin():
    _skip_without_default("default")
    wrong = selection_mismatches(selection_of(), json.loads(SELECTION.read_text(encoding="utf-8")))
    assert not wrong, "the samples mode's selection differs from its pin:\n  " + "\n  ".join(wrong[:8])


def _moved(head: Head, phone: str, by: float) -> Head:
    """`phone`'s points moved by `by` px right and down: its own image's too, where the head's
    shape model is not fitted to (a fitted head's parameters hold its shape model fixed)."""
    samples = {p: [(im, pt + np.float32(by) if p == phone else pt) for im, pt in items]
               for p, items in head.samples.items()}  # fmt: skip
    points = dict(head.points)
    if head.fitted is None:
        points[phone] = points[phone] + np.float32(by)
    return dataclasses.replace(head, points=points, samples=samples)


@pytest.mark.parametrize(
    "what, which, mode",
    [
        ("AA's points moved by 0.5 px", "old-format", "paper"),
        ("AA's samples' points moved by 0.5 px", "default", "samples"),
        ("the switch cost 12 instead of 10", "selection", "samples"),
        ("the switch cost 8 instead of 10", "selection", "samples"),
        ("the samples without their colour matching", "default", "samples"),
    ],
)
def test_a_small_change_is_caught(what, which, mode):
    """Each of these small changes of the picture takes frames outside the tolerance."""
    _skip_without_default(which)
    if what.startswith("the switch"):
        got = selection_of(switch=float(what.split()[3]))
        pinned = json.loads(SELECTION.read_text(encoding="utf-8"))
        assert selection_mismatches(got, pinned), f"{what}: the selection still matches its pin"
        return
    if "colour" in what:
        got = frames_of(which, mode, head=colour_unmatched(head_of(which)))
    else:
        got = frames_of(which, mode, head=_moved(head_of(which), "AA", 0.5))
    pinned = read_pin(pin_path(which, mode), got.shape[1:3])
    assert mismatches(got, pinned), f"{what}: every frame still within the tolerance of the pins"


def test_the_tolerance_takes_one_level_in_few_values_only():
    """The comparison itself: one level in 0.5 % of a frame's values passes; two levels in one
    value, or one level in 0.6 %, fails."""
    want = np.full((2, 100, 100, 3), 128, np.uint8)
    got = want.copy()
    got[0].reshape(-1)[:150] += 1  # exactly 0.5 %
    assert not mismatches(got, want)
    got[1].reshape(-1)[0] += 2
    assert mismatches(got, want) == ["frame 1: 0.003 % of its values differ, by up to 2 grey levels"]
    got[1] = want[1]
    got[1].reshape(-1)[:180] -= 1
    assert len(mismatches(got, want)) == 1
    assert mismatches(got[:1], want) == [f"1 frames of {want.shape[1:]}, pinned 2 of {want.shape[1:]}"]


def test_the_old_format_head_has_no_samples():
    head = head_of("old-format")
    assert not head.samples and not (OLD_HEAD / "samples.json").exists()


def _machine() -> str:
    """The CPU's architecture and widest vector instructions, where Linux says them."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        flags = set()
    isa = next((name for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("sse4_2", "SSE4.2"))
                if flag in flags), "")  # fmt: skip
    return f"{platform.machine()} {isa}".strip()


if __name__ == "__main__":
    # the tests' settings (tests/conftest.py): x64 on
    jax.config.update("jax_enable_x64", True)
    which = sys.argv[1:] or ["old-format", "default", "selection"]
    PINS.mkdir(parents=True, exist_ok=True)
    for w, m in CASES:
        if w in which:
            write_pin(pin_path(w, m), frames_of(w, m))
            print(f"wrote {pin_path(w, m)}")
    if "selection" in which:
        SELECTION.write_text(json.dumps(selection_of()) + "\n", encoding="utf-8")
        print(f"wrote {SELECTION}")
    meta = {"jax": jax.__version__, "machine": _machine()}
    (PINS / "pins.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
