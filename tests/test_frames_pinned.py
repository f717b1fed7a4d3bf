"""The renderer's frames for a fixed utterance, pinned bit for bit.

The utterance is a hand-made alignment (no TTS, no audio), rendered with two heads and their
fitted parameters, the head still and without blinks (what perception experiments need: the
frames of a static face, unchanged by the living face's motion and blinks);
`tests/data/render/frames.json` holds the SHA-256 of every frame:

- ``old-format``: `tests/data/heads/grid-s1-96`, a head in the one-image-per-viseme format (uniform parameters),
  in every mode such a head has. Its pins never change: old heads render as they always did.
- ``default``: the shipped head, in every mode. A change that is meant to change its frames (a
  rebuilt head, a new fit) regenerates them with ``python tests/test_frames_pinned.py default``
  and says so in its commit message; any other change leaves them as they are.
"""

import hashlib
import json
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxtalk import render
from jaxtalk.head import Head, default_head_path
from jaxtalk.speech.utterance import Interval, Utterance

PINS = Path(__file__).parent / "data" / "render" / "frames.json"
OLD_HEAD = Path(__file__).parent / "data" / "heads" / "grid-s1-96"
OLD_MODES = ("coarticulated", "paper", "linear", "crossfade", "nearest")
LABELS = "SIL B AA B B AO T AH B IH G M AE P SIL".split()
DURATIONS = (0.1, 0.07, 0.12, 0.06, 0.07, 0.14, 0.06, 0.05, 0.06, 0.08, 0.07, 0.08, 0.13, 0.09, 0.1)


def utterance() -> Utterance:
    edges = np.concatenate([[0.0], np.cumsum(DURATIONS)])
    phones = tuple(
        Interval(p, float(a), float(b)) for p, a, b in zip(LABELS, edges[:-1], edges[1:], strict=True)
    )
    return Utterance(np.zeros(round(16000 * edges[-1]), np.float32), 16000, phones)


def head_of(which: str) -> Head:
    return Head.load(OLD_HEAD if which == "old-format" else default_head_path())


def frame_hashes(head: Head, mode: str) -> list[str]:
    frames = render.render_utterance(utterance(), head, mode=mode, motion="still", blinks=False).frames
    return [hashlib.sha256(np.ascontiguousarray(f).tobytes()).hexdigest() for f in frames]


CASES = [("old-format", m) for m in OLD_MODES] + [("default", m) for m in render.MODES]


@pytest.mark.parametrize("which, mode", CASES)
def test_frames_are_bit_identical_to_the_pinned_ones(which, mode):
    if which == "default" and not (default_head_path() / "head.toml").exists():
        pytest.skip("default head not built")
    pins = json.loads(PINS.read_text(encoding="utf-8"))
    want = pins["heads"][which][mode]
    got = frame_hashes(head_of(which), mode)
    assert len(got) == len(want), f"{which} {mode}: {len(got)} frames, pinned {len(want)}"
    differ = [k for k, (a, b) in enumerate(zip(got, want, strict=True)) if a != b]
    assert not differ, (
        f"{which} head, {mode}: frames {differ} differ from the pinned ones "
        f"(pinned with jax {pins['jax']}; now {jax.__version__})"
    )


def test_the_old_format_head_has_no_samples():
    head = head_of("old-format")
    assert not head.samples and not (OLD_HEAD / "samples.json").exists()


if __name__ == "__main__":
    # the tests' settings (tests/conftest.py): x64 on
    jax.config.update("jax_enable_x64", True)
    which = sys.argv[1:] or ["old-format", "default"]
    pins = json.loads(PINS.read_text(encoding="utf-8")) if PINS.exists() else {"heads": {}}
    pins["jax"] = jax.__version__
    pins.setdefault("heads", {})
    for w in which:
        modes = OLD_MODES if w == "old-format" else render.MODES
        pins["heads"][w] = {m: frame_hashes(head_of(w), m) for m in modes if m in render.MODES}
    PINS.write_text(json.dumps(pins, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {PINS}: {', '.join(which)}")
