"""Mouth cues from the lips the renderer plans, with the process's cached head."""

from __future__ import annotations

from jaxtalk import cues
from jaxtalk.render import _cache


def mouth_cues(
    utterance,
    head=None,
    *,
    params=None,
    cue_map: cues.CueMap | None = None,
    extended_shapes: str = "GHX",
    smoothing: bool = True,
) -> list[cues.Cue]:
    """`jaxtalk.cues.mouth_cues` with `head` (a `Head`, a head folder, or None for the default
    head) loaded once per process (`load_head`)."""
    return cues.mouth_cues(
        utterance,
        _cache.head(head),
        params=params,
        cue_map=cue_map,
        extended_shapes=extended_shapes,
        smoothing=smoothing,
    )
