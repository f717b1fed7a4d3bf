"""``python -m jaxtalk.render``: text, recorded audio or an alignment → a talking-head video.

Conventions as in the engine: images are (H, W, 3) floats in [0, 1] until the video writer, which
takes uint8; times in seconds.

**Frame synthesis.** ``samples`` (default): unit selection (`jaxtalk.render._select`): each frame
shows the real sample of its phones whose shape is nearest its coarticulated shape (the dominance
blend of the PCs, paper eq. 12, reconstructed to points), chosen by Viterbi over the utterance,
warped onto that shape. The other modes work at
each frame time t between the two segments whose centres enclose t (sᵢ, sᵢ₊₁ with linear weight
w = (t − cᵢ) / (cᵢ₊₁ − cᵢ)):

- ``coarticulated``: both viseme images are warped directly onto the coarticulated shape
  (the dominance blend of the PCs, paper eq. 12, reconstructed to points) and blended with w: one
  resampling per image.
- ``paper``: the paper's §6.1: a linear morph at w, then the further warp from its linear shape
  onto the coarticulated shape: two resamplings, so slightly softer.
- ``linear``: the morph at w alone (the paper's trivial baseline).
- ``crossfade``: the two images cross-dissolved with w (no warp).
- ``nearest``: the image of the segment t falls in (a step function).

Frames are made in fixed-size chunks by jitted, vmapped programs (the last chunk padded) and
streamed to ffmpeg as they are made, so memory does not grow with the utterance; the output is
written to a temporary file beside the target and renamed at the end.

The plan of an utterance is `jaxtalk.plan`'s (re-exported here). The modules: `_synth` (the
`Synthesiser`'s programs), `_cache` (the process's heads and compiled synthesisers), `_settings`
(`RenderSettings`, `Source` and `Job`: the rules of a render, for every way in), `_video` (mp4,
gif, PNG and WAV files), `_jobs` (config and manifest files, the render of a job), `_batch`
(manifest runs, in this process or on a Dask cluster) and `_cli` (the command line).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import jax
import numpy as np

from jaxtalk import living
from jaxtalk.head import Head
from jaxtalk.plan import DEFAULT_FPS as DEFAULT_FPS
from jaxtalk.plan import Coarticulation as Coarticulation
from jaxtalk.plan import Plan as Plan
from jaxtalk.plan import coarticulation_for as coarticulation_for
from jaxtalk.plan import frame_times as frame_times
from jaxtalk.plan import plan as plan
from jaxtalk.render import _cache
from jaxtalk.render._batch import Row as Row
from jaxtalk.render._batch import Summary as Summary
from jaxtalk.render._batch import connect as connect
from jaxtalk.render._batch import run_manifest as run_manifest
from jaxtalk.render._batch import start_cluster as start_cluster
from jaxtalk.render._cache import coarticulation as coarticulation
from jaxtalk.render._cache import synthesiser as synthesiser
from jaxtalk.render._cli import main as main
from jaxtalk.render._cues import mouth_cues as mouth_cues
from jaxtalk.render._jobs import DEFAULTS as DEFAULTS
from jaxtalk.render._jobs import JOB_FIELDS as JOB_FIELDS
from jaxtalk.render._jobs import check_job as check_job
from jaxtalk.render._jobs import load_head as load_head
from jaxtalk.render._jobs import read_config as read_config
from jaxtalk.render._jobs import read_manifest as read_manifest
from jaxtalk.render._settings import Aligned as Aligned
from jaxtalk.render._settings import Job as Job
from jaxtalk.render._settings import Recording as Recording
from jaxtalk.render._settings import RenderSettings as RenderSettings
from jaxtalk.render._settings import Source as Source
from jaxtalk.render._settings import SourceError as SourceError
from jaxtalk.render._settings import Text as Text
from jaxtalk.render._settings import source_kind as source_kind
from jaxtalk.render._settings import utterance_of as utterance_of
from jaxtalk.render._synth import CHUNK as CHUNK
from jaxtalk.render._synth import DEFAULT_MODE as DEFAULT_MODE
from jaxtalk.render._synth import MODES as MODES
from jaxtalk.render._synth import Synthesiser as Synthesiser
from jaxtalk.render._synth import default_mode as default_mode
from jaxtalk.render._synth import modes_of as modes_of
from jaxtalk.render._synth import resolve_mode as resolve_mode
from jaxtalk.render._video import is_complete as is_complete
from jaxtalk.render._video import write_video as write_video
from jaxtalk.render._video import write_wav as write_wav


@functools.cache
def _cache_dir() -> str:
    path = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "jaxtalk" / "jax"
    path.mkdir(parents=True, exist_ok=True)
    return str(path)


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache, so a second run does not recompile."""
    try:
        jax.config.update("jax_compilation_cache_dir", _cache_dir())
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except (OSError, AttributeError):  # an unwritable home only costs the recompile
        pass


@dataclasses.dataclass
class Rendering:
    """What `say` returns: the frames (uint8), the utterance (audio, phones, words), the plan and
    the animation (the blinks placed and the head's pose per frame, `jaxtalk.living.Animation`)."""

    frames: np.ndarray
    utterance: object
    plan: Plan
    fps: float
    animation: living.Animation | None = None


def say(text: str, head: Head | str | None = None, *, mode: str = DEFAULT_MODE, fps: float = DEFAULT_FPS,
        voice: str | None = None, rate: int | None = None, params=None, motion: str = "natural",
        blinks: bool | str = True, seed: int = 0) -> Rendering:  # fmt: skip
    """Say `text` with a head (default: the shipped GRID head) and return frames, audio and timeline.

    `motion` ("natural" or "still"), `blinks` (True / "on" or False / "off") and `seed` as in
    `render_utterance`. The head and the compiled programs are kept for the process
    (`jaxtalk.render._cache`): only the first call compiles."""
    settings = RenderSettings.create(
        {"mode": mode, "fps": fps, "motion": motion, "blinks": blinks, "seed": seed}
    )
    utt = utterance_of(Text(text, voice, rate))
    return _render(utt, head, params, settings)


def render_utterance(utterance, head: Head | str | None = None, *, mode: str = DEFAULT_MODE,
                     fps: float = DEFAULT_FPS, params=None, motion: str = "natural",
                     blinks: bool | str = True, seed: int = 0) -> Rendering:  # fmt: skip
    """Render an `Utterance` (speech with phone timings) with a head: frames, utterance and plan.

    The head's own blinks and head motion (`jaxtalk.living`, if it has them) are added unless
    `motion` is "still" and `blinks` False (or "off"); `seed` picks them: the same seed, the same
    frames. A still head without blinks gives the frozen head's frames exactly.
    """
    settings = RenderSettings.create(
        {"mode": mode, "fps": fps, "motion": motion, "blinks": blinks, "seed": seed}
    )
    return _render(utterance, head, params, settings)


def _render(utterance, head, params, s: RenderSettings) -> Rendering:
    head = load_head(head)
    if params is None or isinstance(params, str | os.PathLike):
        co = _cache.coarticulation(head, params)
    else:
        co = Coarticulation.resolve(head, params)
    p = plan(utterance, head, fps=s.fps, params=co)
    frames, anim = _cache.synthesiser(head, s.mode, s.kernel, s.grid).living_frames(
        p, utterance.phones, s.fps, motion=s.moving, blinks=s.blinks, seed=s.seed
    )
    return Rendering(np.stack(list(frames)), utterance, p, s.fps, anim)
