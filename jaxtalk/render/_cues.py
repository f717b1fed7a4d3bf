"""Mouth cues from the lips the renderer plans: the renderer calls the cue builder (`jaxtalk.cues`
takes shapes and never the renderer)."""

from __future__ import annotations

from jaxtalk import cues
from jaxtalk.render import _cache
from jaxtalk.render._plan import plan


def mouth_cues(
    utterance,
    head=None,
    *,
    params=None,
    cue_map: cues.CueMap | None = None,
    extended_shapes: str = "GHX",
    smoothing: bool = True,
) -> list[cues.Cue]:
    """Mouth cues from the coarticulated lip shapes that `head` shows for `utterance`.

    Plans the utterance at 100 frames per second (`plan`, with the head's fitted coarticulation
    unless `params` says otherwise) and takes the nearest of the head's reference shapes
    (`jaxtalk.cues.references` of `jaxtalk.cues.sample_shapes`) at every centisecond
    (`jaxtalk.cues.from_shapes`). `head`: a `Head`, a head folder, or None for the default head.
    """
    head = _cache.head(head)
    table = cues.load_cue_map() if cue_map is None else cue_map
    p = plan(utterance, head, fps=cues.RATE, params=params)
    refs = cues.references(cues.sample_shapes(head), cue_map=table, extended_shapes=extended_shapes)
    return cues.from_shapes(
        p.targets,
        utterance.phones,
        utterance.duration,
        refs,
        cue_map=table,
        extended_shapes=extended_shapes,
        smoothing=smoothing,
    )
