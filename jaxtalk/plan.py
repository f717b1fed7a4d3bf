"""The plan of an utterance: which visemes, weights and target shapes every frame uses.

`plan` places each phone's viseme on the timeline and blends the targets with the head's
coarticulation (`Coarticulation`, resolved once from whatever the caller gave), then applies its
fitted corrections. The renderer synthesises frames from a plan (`jaxtalk.render`), and the cue
builder reads the lips of one (`jaxtalk.cues.mouth_cues`), so it sits below both. `check_fps` is
the one frame-rate rule of every way in.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import coarticulation
from jaxtalk import phones as _phones
from jaxtalk.head import Head

DEFAULT_FPS = 25.0
#: The most frames per second any render takes.
MAX_FPS = 240.0


@dataclasses.dataclass(frozen=True)
class Plan:
    """Per-frame inputs of the synthesis: (T,) arrays.

    **Fields:** `times` (s); `v0`, `v1`: the viseme indices of the segments whose centres enclose
    each frame (at or before it, after it); `weight`: the linear weight of `v1`; `nearest`: the
    viseme of the segment the frame falls in; `targets` (T, 22, 2): the coarticulated shape.
    """

    times: np.ndarray
    v0: np.ndarray
    v1: np.ndarray
    weight: np.ndarray
    nearest: np.ndarray
    targets: np.ndarray


def check_fps(fps, name: str = "fps") -> float:
    """`fps` as a float in (0, `MAX_FPS`]; a `ValueError` names `name` otherwise. The one rule of
    the frame rate, for every way in (the command line, manifests, the server and the API)."""
    try:
        value = float(fps) if not isinstance(fps, bool) else math.nan
    except (TypeError, ValueError):
        value = math.nan
    if not 0 < value <= MAX_FPS:
        raise ValueError(f"{name}: expected a rate in (0, {MAX_FPS:g}], got {fps!r}")
    return value


def frame_times(duration: float, fps: float) -> np.ndarray:
    """Times of the frames of a video of `duration` seconds: n = round(duration · fps) frames."""
    fps = check_fps(fps)
    n = max(1, round(duration * fps))
    return np.arange(n) / fps


@dataclasses.dataclass(frozen=True)
class Coarticulation:
    """A head's coarticulation, resolved once (`resolve`) from whatever the caller gave: the
    dominance parameters, the fitted PC targets of every viseme (None: the head's own shapes,
    projected), and the fitted corrections the renderer applies during speech, which scale by
    `scale`, the ratio of the head's height to the one they were fitted on."""

    params: coarticulation.DominanceParams
    targets: np.ndarray | None = None
    context: coarticulation.Context | None = None
    units: coarticulation.Units | None = None
    articulation: coarticulation.Articulation | None = None
    scale: float = 1.0

    @classmethod
    def resolve(cls, head: Head, params=None) -> Coarticulation:
        """`params` for `head`: None for the head's fitted parameters (``coarticulation.npz`` in
        its folder) or, if it has none, the uniform defaults; ``"uniform"`` for the uniform
        defaults (α = 1, θ = 30, c = 1); a `FittedParams`, a path to a parameter file, or a
        `DominanceParams` (with the head's static targets and no corrections). A `Coarticulation`
        is returned as it is."""
        if isinstance(params, Coarticulation):
            return params
        model = head.shape_model
        if params is None:
            params = head.fitted if head.fitted is not None else "uniform"
        if isinstance(params, str | Path):
            if str(params) == "uniform":
                return cls(coarticulation.default_params(len(_phones.VISEMES), model.n_components))
            params = coarticulation.FittedParams.load(params)
        if isinstance(params, coarticulation.DominanceParams):
            return cls(params)
        if not isinstance(params, coarticulation.FittedParams):
            raise ValueError(
                f"params: expected None, 'uniform', a parameter file or DominanceParams, got {params!r}"
            )
        dominance, targets = params.for_shape_model(model, head.size, where="params")
        return cls(dominance, targets, params.context, params.units, params.articulation,
                   float(head.size[0]) / float(params.image_size[0]))  # fmt: skip


def coarticulation_for(head: Head, params=None):
    """The dominance parameters and PC targets the renderer uses for `head` (`params` as in
    `Coarticulation.resolve`): `(DominanceParams, targets (n_visemes, k) or None)`."""
    co = Coarticulation.resolve(head, params)
    return co.params, co.targets


def _bucket(n: int, smallest: int = 64) -> int:
    """The power of two (at least `smallest`) that `n` items are padded to."""
    return max(smallest, 1 << (max(n, 1) - 1).bit_length())


def settle(pcs, times: np.ndarray, start: float, last: float, rest: np.ndarray) -> np.ndarray:
    """`pcs` (frames, PCs) eased onto `rest` over the final silence, from its `start` to the `last`
    frame's time, which shows `rest` exactly: an utterance ends with the mouth at rest, as a pause
    shows it. The dominance blend alone leaves it 2–4 px short: the last phone's dominance still
    holds after 0.4 s of silence. The ease is a smoothstep, so the mouth keeps its speed where the
    ease begins."""
    if not last > start:
        return pcs
    x = np.clip((np.asarray(times) - start) / (last - start), 0.0, 1.0)[:, None]
    w = x * x * (3.0 - 2.0 * x)
    return ((1.0 - w) * np.asarray(pcs) + w * np.asarray(rest)[None, :]).astype(np.float32)


def plan(
    utterance,
    head: Head,
    *,
    fps: float = DEFAULT_FPS,
    params=None,
    articulation: bool = True,
    context: bool = True,
    units: bool = True,
) -> Plan:
    """Which visemes, weights and target shapes every frame of `utterance` uses.

    `params`: the coarticulation, a `Coarticulation` (or what `Coarticulation.resolve` takes,
    resolved here; default the head's fitted ones). `context`: add the phone-context correction
    that they carry
    (`jaxtalk.coarticulation.Context`), during speech; `units`: then draw it toward the triphone
    units that they carry (`jaxtalk.coarticulation.Units`), during speech; `articulation`: restore
    the articulation strength that they carry (`jaxtalk.coarticulation.Articulation`), during
    speech. With all three False the blend is rendered as it is. An utterance that ends with a
    silence ends on the head's rest shape (`settle`).
    """
    model = head.shape_model
    stack_points = head.stack_points()  # the images are not needed to plan, only to synthesise
    vis = np.array([_phones.VISEME_INDEX[p.label] for p in utterance.phones], np.int32)
    starts = np.array([p.start for p in utterance.phones])
    ends = np.array([p.end for p in utterance.phones])
    centres = 0.5 * (starts + ends)
    times = frame_times(utterance.duration, fps)
    i = np.clip(np.searchsorted(centres, times, side="right") - 1, 0, len(vis) - 1)
    i1 = np.minimum(i + 1, len(vis) - 1)
    span = np.where(i1 > i, centres[i1] - centres[i], 1.0)
    w = np.clip((times - centres[i]) / span, 0.0, 1.0)
    w = np.where(times < centres[0], 0.0, w)
    inside = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(vis) - 1)
    co = Coarticulation.resolve(head, params)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), co.params)
    if co.targets is None:
        targets_pc = np.asarray(model.project(stack_points.reshape(len(_phones.VISEMES), -1)), np.float32)
    else:
        targets_pc = np.asarray(co.targets, np.float32)
    # padded to power-of-two lengths, so that one compiled blend serves every sentence up to twice
    # its length, and JAX's persistent cache serves a new sentence without a compile
    segments = coarticulation.Segments.create(vis, starts, ends, dtype=jnp.float32, pad_to=_bucket(len(vis)))
    padded = np.concatenate([times, np.full(_bucket(len(times)) - len(times), times[-1])])
    pcs = coarticulation.blend(segments, targets_pc, params, padded.astype(np.float32))
    correct = co.context if context else None
    draw = co.units if units else None
    restore = co.articulation if articulation else None
    corrections = [c for c in (correct, draw, restore) if c is not None]
    if corrections:
        track = coarticulation.PhoneTrack.create(utterance.phones)
        weight = track.speech_weight(padded).astype(np.float32)
        pcs = np.asarray(pcs)
        for c in corrections:  # the context, then the units, then the articulation restored
            pcs = c.apply(pcs, padded, track, weight, scale=co.scale)
    if vis[-1] == _phones.VISEME_INDEX[_phones.SILENCE]:
        pcs = settle(pcs, padded, starts[-1], times[-1], targets_pc[vis[-1]])
    shapes = np.asarray(model.reconstruct(pcs))[: len(times)]
    return Plan(times, vis[i], vis[i1], w.astype(np.float32), vis[inside], shapes.astype(np.float32))
