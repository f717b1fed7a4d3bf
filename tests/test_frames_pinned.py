"""The renderer's frames for a fixed utterance, pinned bit for bit in every mode.

The utterance is a hand-made alignment (no TTS, no audio), rendered with the shipped head and its
fitted parameters; `tests/data/render/frames.json` holds the SHA-256 of every frame. A change
that is meant to change the frames regenerates the file with ``python tests/test_frames_pinned.py``
and says so in its commit message; any other change must leave them as they are.
"""

import hashlib
import json
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxtalk import render
from jaxtalk.head import default_head_path
from jaxtalk.speech.utterance import Interval, Utterance

PINS = Path(__file__).parent / "data" / "render" / "frames.json"
LABELS = "SIL B AA B B AO T AH B IH G M AE P SIL".split()
DURATIONS = (0.1, 0.07, 0.12, 0.06, 0.07, 0.14, 0.06, 0.05, 0.06, 0.08, 0.07, 0.08, 0.13, 0.09, 0.1)

pytestmark = pytest.mark.skipif(
    not (default_head_path() / "head.toml").exists(), reason="default head not built"
)


def utterance() -> Utterance:
    edges = np.concatenate([[0.0], np.cumsum(DURATIONS)])
    phones = tuple(
        Interval(p, float(a), float(b)) for p, a, b in zip(LABELS, edges[:-1], edges[1:], strict=True)
    )
    return Utterance(np.zeros(round(16000 * edges[-1]), np.float32), 16000, phones)


def frame_hashes(mode: str) -> list[str]:
    frames = render.render_utterance(utterance(), mode=mode).frames
    return [hashlib.sha256(np.ascontiguousarray(f).tobytes()).hexdigest() for f in frames]


@pytest.mark.parametrize("mode", render.MODES)
def test_frames_are_bit_identical_to_the_pinned_ones(mode):
    pins = json.loads(PINS.read_text(encoding="utf-8"))
    got, want = frame_hashes(mode), pins["modes"][mode]
    assert len(got) == len(want), f"{mode}: {len(got)} frames, pinned {len(want)}"
    differ = [k for k, (a, b) in enumerate(zip(got, want, strict=True)) if a != b]
    assert not differ, (
        f"{mode}: frames {differ} differ from the pinned ones "
        f"(pinned with jax {pins['jax']}, jaxlib {pins['jaxlib']}; now {jax.__version__}, "
        f"{jax.lib.__version__ if hasattr(jax.lib, '__version__') else '?'})"
    )


if __name__ == "__main__":
    import jaxlib

    # the tests' settings (tests/conftest.py): the frames must not depend on them
    jax.config.update("jax_enable_x64", "--x32" not in sys.argv)
    pins = {
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "modes": {m: frame_hashes(m) for m in render.MODES},
    }
    PINS.write_text(json.dumps(pins, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {PINS}")
