"""Unit selection: which real sample of its phones each frame shows (the ``samples`` mode).

Sample-based synthesis (Cosatto & Graf, IEEE Trans. Multimedia 2000; Bregler, Covell & Slaney,
"Video Rewrite", SIGGRAPH 1997) keeps many real mouth samples per phone and picks, frame by frame,
the samples closest to the wanted shape, with a cost for jumping between dissimilar samples,
solved by dynamic programming over the utterance. Each frame then needs only a small warp onto
its coarticulated shape, and blends two similar images (or one) rather than two visemes each
warped far from where it was taken.

- **Candidates** of a frame: the samples of the phones around it (the two whose centres enclose
  it and the one it falls in); inside a bilabial, only the bilabial's own.
- **Target cost**: the mean squared distance (px²) over the 22 points from a sample's shape to the
  frame's coarticulated shape (the PCA space's distance: the components are orthonormal), plus
  `opening` × the squared difference of their inner-lip openings: two of the 22 points carry the
  opening, and without it a closed sample of the right width wins over an open one.
- **Join cost** between consecutive frames: nothing for the same sample; otherwise `switch` plus
  `shape` × the mean squared distance between the two samples' points plus `appearance` × the
  mean squared difference of their mouth regions' pixels (0–255), both warped onto one shape
  first, so that what is compared is what a warp cannot change: teeth, tongue, shading.
- **Viterbi** over the whole utterance. Where the chosen sample changes, the video cuts from one
  to the next (`FADE` = 0 frames of cross-fade): both are warped onto consecutive coarticulated
  shapes, so the lips' outline moves on smoothly and only the texture changes, as it does between
  two frames of real video at 25 fps. Every frame then shows one real mouth; a cross-fade shows
  two at once (softer, and at a bilabial it shows the open mouth through the closed one).

The selection is a discrete step on the host; given it, the warp and blend are the engine's pure
JAX functions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Default costs (see the module docstring), in px² of mean squared point distance.
SWITCH = 10.0
SHAPE = 0.5
APPEARANCE = 0.003
OPENING = 2.0
#: Frames over which two samples cross-fade where the selection changes.
FADE = 0


@dataclasses.dataclass(frozen=True)
class SampleTable:
    """The samples a selection chooses from.

    **Fields:** `points` (S, n, 2) each sample's shape; `viseme_samples`: for every viseme row
    (`jaxtalk.phones.VISEMES` order) the indices of the samples that show it; `appearance` (S, S)
    mean squared pixel difference of the samples' mouth regions, both warped onto the mean shape.
    """

    points: np.ndarray
    viseme_samples: tuple[np.ndarray, ...]
    appearance: np.ndarray

    @classmethod
    def create(cls, points: np.ndarray, viseme_samples, appearance: np.ndarray) -> SampleTable:
        """From the samples' points (S, n, 2), the samples of every viseme row and the (S, S)
        appearance distances (`jaxtalk.head.Head.sample_appearance`)."""
        vis = tuple(np.asarray(v, np.int64) for v in viseme_samples)
        return cls(np.asarray(points, np.float32), vis, np.asarray(appearance, np.float64))


def viterbi(cost: np.ndarray, candidates: np.ndarray, join: np.ndarray) -> np.ndarray:
    """The least-cost path through per-frame candidates.

    **Arguments:**

    - `cost`: (T, C) target cost of each frame's candidates (`inf` for padding).
    - `candidates`: (T, C) the sample each column is (any value where the cost is `inf`).
    - `join`: (S, S) cost of going from sample i to sample j between consecutive frames.

    **Returns:** (T,) the chosen sample of every frame.
    """
    t_len = cost.shape[0]
    total = cost[0].copy()
    back = np.zeros(cost.shape, np.int64)
    for t in range(1, t_len):
        step = total[:, None] + join[np.ix_(candidates[t - 1], candidates[t])]
        back[t] = np.argmin(step, axis=0)
        total = step[back[t], np.arange(cost.shape[1])] + cost[t]
    path = np.empty(t_len, np.int64)
    col = int(np.argmin(total))
    for t in range(t_len - 1, -1, -1):
        path[t] = candidates[t, col]
        col = back[t, col]
    return path


def crossfade(path: np.ndarray, frames: int = FADE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, w) per frame from a selected `path`: the frame blends samples a and b with b's
    weight w. Where the path changes sample the two are cross-faded over `frames` frames (0: a
    cut; 1: one frame half and half; 2: weights ¼ and ¾)."""
    a, b = path.copy(), path.copy()
    w = np.zeros(len(path), np.float32)
    for t in np.flatnonzero(path[1:] != path[:-1]) + 1:
        first = t - frames // 2
        for k in range(frames):
            frame = first + k
            if 0 <= frame < len(path):
                a[frame], b[frame], w[frame] = path[t - 1], path[t], (k + 0.5) / frames
    return a, b, w


def select(
    table: SampleTable, targets: np.ndarray, near: tuple[np.ndarray, ...], *, switch: float = SWITCH,
    shape: float = SHAPE, appearance: float = APPEARANCE, opening: float = OPENING,
) -> np.ndarray:  # fmt: skip
    """The selected sample of every frame (`viterbi`).

    **Arguments:**

    - `table`: the samples.
    - `targets`: (T, n, 2) each frame's coarticulated shape.
    - `near`: viseme-row arrays (T,) whose samples are each frame's candidates (the plan's `v0`,
      `v1` and `nearest`).
    - `switch`, `shape`, `appearance`: the join cost's weights; `opening`: the target cost's
      weight of the inner-lip opening (module docstring).
    """
    from jaxtalk import features
    from jaxtalk import phones as _phones

    # a frame inside a bilabial shows one of its samples only: the lips must close on B, P and M,
    # and a nearly closed sample of a neighbouring vowel, warped shut, still shows its cavity
    closures = np.isin(near[-1], [_phones.VISEME_INDEX[p] for p in ("B", "P", "M")])
    lists = [
        table.viseme_samples[near[-1][t]]
        if closures[t]
        else np.unique(np.concatenate([table.viseme_samples[v[t]] for v in near]))
        for t in range(len(targets))
    ]
    width = max(len(c) for c in lists)
    candidates = np.zeros((len(targets), width), np.int64)
    cost = np.full((len(targets), width), np.inf)
    pts = table.points.astype(np.float64)
    gaps, wanted = features.inner_gap(pts), features.inner_gap(np.asarray(targets, np.float64))
    for t, c in enumerate(lists):
        candidates[t, : len(c)] = c
        cost[t, : len(c)] = ((pts[c] - targets[t]) ** 2).sum(-1).mean(-1) + opening * (
            gaps[c] - wanted[t]
        ) ** 2
    flat = pts.reshape(len(pts), -1)
    sq = (flat**2).sum(axis=1)
    shape_d = np.maximum(sq[:, None] + sq[None, :] - 2.0 * flat @ flat.T, 0.0) / pts.shape[1]
    join = switch + shape * shape_d + appearance * table.appearance
    np.fill_diagonal(join, 0.0)
    return viterbi(cost, candidates, join)


# ------------------------------------------------------------------------- footage runs
#: The ``footage`` mode's costs: a cut to another frame (or holding one) costs `RUN_SWITCH` plus
#: `SHAPE` × the shape distance; going on to the next frame of the same take costs nothing.
RUN_SWITCH = 40.0
#: A frame of the take behind the mouth (the background take) costs `OWN` px² less: where one of
#: its frames is nearly as near the target as another take's, the mouth and the face around it
#: are then one recording (one light, colour, grain and moment), and the seam between them shows
#: nothing of two takes.
OWN = 10.0
#: Each frame's candidates: its `NEAREST` nearest footage frames by target cost, and the
#: successors of the previous frame's `KEEP` best paths (without them a run could only go on
#: where the next frame of the take is also among the nearest).
NEAREST, KEEP = 64, 128
#: Frames whose target costs `select_runs` computes at once.
BLOCK = 128
#: Inside a bilabial a footage frame whose lips are apart by more than `SHUT` of the mouth's width
#: (the recordings' closures sit near 0.025) costs `CLOSURE` px² more: warped shut, a real open
#: frame still shows its cavity, so the lips must close on B, P and M in a frame that closed them.
SHUT, CLOSURE = 0.05, 1000.0


def select_runs(
    points: np.ndarray, successors: np.ndarray, targets: np.ndarray, *, switch: float = RUN_SWITCH,
    shape: float = SHAPE, opening: float = OPENING, nearest: int = NEAREST, keep: int = KEEP,
    own: float = OWN, prefer: np.ndarray | None = None, closed: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """The footage frame of every frame: runs of consecutive frames of the takes, as Video Rewrite
    and MMM played their footage (`jaxtalk.head.Footage`).

    **Arguments:**

    - `points`: (N, n, 2) every footage frame's shape; `successors`: (N,) the frame that follows
      each in its take, or −1 (`Footage.successors`).
    - `targets`: (T, n, 2) each frame's coarticulated shape.
    - `switch`, `shape`: a cut's cost (`RUN_SWITCH`); `opening`: the target cost's weight of the
      inner-lip opening, as in `select`; `nearest`, `keep`: the candidates (`NEAREST`).
    - `prefer`: (N,) bool, the frames of the background take, which cost `own` less (`OWN`).
    - `closed`: (T,) bool, the frames inside a bilabial, where open footage frames cost more
      (`SHUT`).

    **Returns:** (T,) the chosen footage frame of every frame.
    """
    from jaxtalk import features

    pts = np.asarray(points, np.float64)
    flat = pts.reshape(len(pts), -1)
    sq = (flat**2).sum(axis=1)
    gaps = features.inner_gap(pts)
    wanted = features.inner_gap(np.asarray(targets, np.float64))
    n = pts.shape[1]
    tflat = np.asarray(targets, np.float64).reshape(len(wanted), -1)
    bonus = 0.0 if prefer is None else own * np.asarray(prefer, np.float64)
    apart = CLOSURE * (features.inner_gap_ratio(pts) > SHUT)
    shut = np.zeros(len(tflat), bool) if closed is None else np.asarray(closed, bool)
    lists, backs = [], []
    total = None
    for t in range(len(tflat)):
        if t % BLOCK == 0:  # the target costs of a block of frames at once: one product, not many
            block = tflat[t : t + BLOCK]
            costs = np.maximum(sq - 2.0 * block @ flat.T + (block**2).sum(axis=1)[:, None], 0.0) / n
            costs += opening * (gaps - wanted[t : t + BLOCK, None]) ** 2 - bonus
            costs[shut[t : t + BLOCK]] += apart
            nears = np.argpartition(costs, min(nearest, len(sq) - 1), axis=1)[:, :nearest]
        cost, near = costs[t % BLOCK], nears[t % BLOCK]
        if total is None:
            cand = np.unique(near)
            total = cost[cand]
            lists.append(cand)
            backs.append(np.zeros(len(cand), np.int64))
            continue
        prev = lists[-1]
        best = prev[np.argsort(total)[:keep]]
        follow = successors[best]
        cand = np.unique(np.concatenate([near, follow[follow >= 0]]))
        d = np.maximum(sq[prev][:, None] + sq[cand][None, :] - 2.0 * flat[prev] @ flat[cand].T, 0.0) / n
        join = switch + shape * d
        join[successors[prev][:, None] == cand[None, :]] = 0.0
        step = total[:, None] + join
        back = np.argmin(step, axis=0)
        total = step[back, np.arange(len(cand))] + cost[cand]
        lists.append(cand)
        backs.append(back)
    if total is None:
        return np.zeros(0, np.int64)
    path = np.empty(len(lists), np.int64)
    col = int(np.argmin(total))
    for t in range(len(lists) - 1, -1, -1):
        path[t] = lists[t][col]
        col = backs[t][col]
    return path
