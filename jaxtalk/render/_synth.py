"""Frame synthesis: the compiled, vmapped programs that turn a `Plan` into uint8 frames."""

from __future__ import annotations

import dataclasses
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Iterator

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import morph, warp
from jaxtalk import phones as _phones
from jaxtalk.head import Head
from jaxtalk.plan import Plan
from jaxtalk.render import _select

MODES = ("samples", "coarticulated", "paper", "linear", "crossfade", "nearest", "footage")
#: The mode used unless another is asked for: each head's own best (`default_mode`).
DEFAULT_MODE = "auto"
CHUNK = 16
#: Background takes whose frames the ``footage`` mode keeps stabilised into the head's layout, per
#: synthesiser (a GRID take of 75 frames at 256² is 15 MB): each frame behind the mouth is then
#: sampled from its video once, however often the take plays through or is drawn again.
BACKS = 4
#: Distinct takes the ``footage`` mode has decoded ahead of the frames it is making.
AHEAD = 8


def modes_of(head: Head) -> tuple[str, ...]:
    """The modes `head` can render: every one of `MODES` but ``footage`` for a head that keeps no
    footage (`jaxtalk.head.Footage`)."""
    return tuple(m for m in MODES if m != "footage" or head.footage is not None)


def default_mode(head: Head) -> str:
    """The mode ``auto`` renders `head` in: the one whose frames a classifier finds hardest to tell
    from the recordings (docs/benchmarks.md, *Realism*). That is ``footage`` for a head that keeps
    its takes (``python -m jaxtalk.capture footage``), and ``samples`` for every other."""
    return "footage" if head.footage is not None else "samples"


def resolve_mode(head: Head, mode: str) -> str:
    """`mode`, with ``auto`` made `head`'s own default (`default_mode`)."""
    return default_mode(head) if mode == DEFAULT_MODE else mode


def _to_uint8(values: jax.Array) -> jax.Array:
    """Round 0 … 255 floats to uint8."""
    return jnp.clip(values + 0.5, 0, 255).astype(jnp.uint8)


@dataclasses.dataclass
class Synthesiser:
    """Compiled frame synthesis for one head, mode, kernel and grid; reuse it across utterances.

    Each chunk of `chunk` frames is two programs, `jaxtalk.warp`'s two stages of a map: the solves
    and small fields of every frame (`warp.map_fields`), then the maps, the sampling and the
    blend. The ``paper`` mode's further warp is a second such pair. The ``samples`` mode warps the
    samples that unit selection chose (`jaxtalk.render._select`) as ``coarticulated`` warps the
    visemes; `selection` holds its costs (`jaxtalk.render._select.select`'s keywords) and
    ``fade``, the frames of cross-fade where the chosen sample changes (0: a cut). The ``footage``
    mode plays runs of the head's own takes (`jaxtalk.head.Footage`, chosen by
    `jaxtalk.render._select.select_runs`, whose keywords `selection` then holds), as Video Rewrite
    and MMM did, on a background take as theirs did: one recorded take, drawn by the seed, shows
    the face around the mouth (played through, and back where the utterance is longer), and the
    targets are moved into its posture (`shown`), so that the mouth sits as that take's face does
    but opens as the target does; inside a bilabial the runs close the lips in a frame that closed
    them (`jaxtalk.render._select.SHUT`).
    Each frame's mouth is sampled once, bilinearly, straight from its video frame through the
    stabilising matrix and the warp onto the target, as the stabilised crops of the recordings
    are made, and keeps its take's colour; its outline by the ears is warped onto the background
    frame's; the background take's own frames are preferred (`jaxtalk.render._select.OWN`). With
    `still` the face around it is the silence image, still, as in the ``samples`` mode. The
    background take's frames are sampled into the head's layout once and kept (`BACKS` takes),
    and the takes the runs cut to are decoded ahead on threads of their own (`AHEAD`).
    """

    head: Head
    mode: str = DEFAULT_MODE
    kernel: str = "imq"
    grid: int | str = "auto"
    chunk: int = CHUNK
    selection: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self.mode = resolve_mode(self.head, self.mode)
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {DEFAULT_MODE}, {', '.join(MODES)}, got {self.mode!r}")
        if self.kernel not in warp.KERNELS:
            raise ValueError(f"kernel: expected one of {', '.join(warp.KERNELS)}, got {self.kernel!r}")
        if self.mode == "footage" and self.head.footage is None:
            raise ValueError(
                f"mode footage: the head {self.head.name!r} keeps no footage (footage.npz; write it "
                "with python -m jaxtalk.capture footage)"
            )
        if self.mode == "samples":
            images, points, _ = self.head.stack_samples()
            self._table = _select.SampleTable.create(
                points, self.head.sample_rows(), self.head.sample_appearance()
            )
        else:
            images, points = self.head.stack()
            # The frames are uint8 in the end and the head's images are PNGs: sampling them as
            # uint8 and rounding inside the program moves a quarter of the bytes of float32 images.
            images = np.clip(np.round(np.asarray(images) * 255.0), 0, 255).astype(np.uint8)
        self._images = jnp.asarray(images)
        self._points = jnp.asarray(points, jnp.float32)
        h, w = self.head.size
        self._shape = (h, w)
        stride = warp.resolve_grid(self.grid, h, w)
        # One fixed region for the whole head, around the sharp kernels (the lips) of every
        # viseme and fitted target, with room to spare for coarticulated shapes: compiled once, no
        # per-frame placement.
        shapes = [np.asarray(points)]
        if self.head.fitted is not None:
            model = self.head.shape_model
            shapes.append(np.asarray(model.reconstruct(jnp.asarray(self.head.fitted.targets))))
        region = warp.region_for(self._shape, stride, np.concatenate(shapes), anchors=self.head.anchors)
        self._options = warp.WarpOptions(self.kernel, stride, region)
        if self.mode == "footage":
            # the footage's warp takes each frame's outline by the ears onto the usual one as well
            usual = self.head.footage.outline_target
            both = [np.concatenate([s_, np.broadcast_to(usual, (len(s_), *usual.shape))], axis=1)
                    for s_ in (x.reshape(-1, *x.shape[-2:]) for x in shapes)]  # fmt: skip
            foot_region = warp.region_for(
                self._shape, stride, np.concatenate(both), anchors=self.head.anchors
            )
            self._foot_options = warp.WarpOptions(self.kernel, stride, foot_region)
        self._anchors = jnp.asarray(self.head.anchors, jnp.float32)
        self._fields = jax.jit(jax.vmap(self._solve))
        self._draw = jax.jit(jax.vmap(self._one))
        self._fix_fields = jax.jit(jax.vmap(self._solve_fix))
        self._fix = jax.jit(jax.vmap(self._correct))
        if self.mode in ("samples", "footage"):
            margin = 8
            lo = np.floor(np.asarray(points).reshape(-1, 2).min(axis=0) - margin).astype(int).clip(min=0)
            hi = np.minimum(
                np.ceil(np.asarray(points).reshape(-1, 2).max(axis=0) + margin).astype(int), [w, h]
            )
            # a continuous face: the mouth, jaw and chin from the warped sample, the rest from the
            # silence image, still (`Head.mouth_mask`); the cubic box then covers the whole mask,
            # and nothing outside it is sampled at all
            self._face = None
            if self.head.face == "continuous" or self.mode == "footage":
                mask = self.head.mouth_mask()
                rows_, cols_ = np.nonzero(mask > 0)
                lo = np.minimum(lo, [cols_.min(), rows_.min()])
                hi = np.maximum(hi, [cols_.max() + 1, rows_.max() + 1])
                base = jnp.asarray(np.asarray(self.head.image(_phones.SILENCE), np.float32) * 255.0)
                self._face = (jnp.asarray(mask)[..., None], base)
            self._mouth = (int(lo[1]), int(lo[0]), int(hi[1] - lo[1]), int(hi[0] - lo[0]))
            self._one_fields_prog = jax.jit(jax.vmap(self._one_fields))
            self._one_maps = jax.jit(jax.vmap(self._one_map))
            self._one_draw_prog = jax.jit(jax.vmap(self._one_draw))
            self._pair_fields_prog = jax.jit(jax.vmap(self._pair_fields))
            self._pair_maps = jax.jit(jax.vmap(self._maps))
            self._pair_draw_prog = jax.jit(jax.vmap(self._pair_draw))
            self._foot_fields_prog = jax.jit(jax.vmap(self._foot_fields))
            self._foot_maps = jax.jit(jax.vmap(self._foot_map))
            self._foot_still_prog = jax.jit(jax.vmap(self._foot_still))
            self._foot_take_prog = jax.jit(jax.vmap(self._foot_take))
            self._foot_behind_prog = jax.jit(jax.vmap(self._foot_behind))
            self._backs: OrderedDict[int, _Behind] = OrderedDict()
            self._backs_lock = threading.Lock()
            ys, xs = np.mgrid[0:h, 0:w]
            self._pixels = jnp.asarray(np.stack([xs, ys], axis=-1), jnp.float32)

    @property
    def _warps(self) -> bool:
        return self.mode in ("samples", "coarticulated", "paper", "linear")

    def _linear(self, v0, v1, weight):
        return (1 - weight) * self._points[v0] + weight * self._points[v1]

    def _map_fields(self, src, dst):
        return warp.map_fields(src, dst, self._anchors, None, shape=self._shape, options=self._options)

    def _maps(self, fields):
        return warp.maps_from_fields(fields, shape=self._shape, options=self._options)

    def _solve(self, v0, v1, weight, target):
        """The frame's RBF solve and small fields: both visemes onto the coarticulated shape, or
        onto the linear one (modes linear and paper)."""
        if not self._warps:
            return ()
        dest = target if self.mode in ("samples", "coarticulated") else self._linear(v0, v1, weight)
        both = jnp.concatenate([self._points[v0], self._points[v1]], axis=1)
        return self._map_fields(both, dest)

    def _one(self, v0, v1, weight, nearest, target, fields):
        """One frame: uint8 (H, W, 3), or in ``paper`` mode the float linear morph (0 … 255)."""
        if self.mode == "nearest":
            return self._images[nearest]
        img0, img1 = self._images[v0], self._images[v1]
        if self.mode == "crossfade":
            out = (1 - weight) * img0.astype(jnp.float32) + weight * img1.astype(jnp.float32)
            return _to_uint8(out)
        m0, m1 = self._maps(fields)
        out = morph.blend_warped(img0, img1, m0, m1, weight)
        return out if self.mode == "paper" else _to_uint8(out)

    # ---------------------------------------------------------------- the samples mode
    # Frames that show one sample (all of them, without a cross-fade) are made by programs for one
    # image: one solve, one map, one sampling; cross-faded frames by programs for two. The maps
    # are a program of their own: the cubic sampling reads each map sixteen times, and fused into
    # it XLA would compute the map again for every read. The real samples are sharp and each is
    # warped little, so the mouth's box is sampled cubically (`warp.sample_bicubic`), where
    # bilinear sampling would halve the finest detail; the frame around it bilinearly. The box
    # comes back as an output of its own and is pasted on the host: pasted in the program (a
    # dynamic-update-slice), XLA's CPU backend ran the pair 2× slower.

    def _sharp(self, image, coords):
        """(the whole frame sampled bilinearly, the mouth's box sampled cubically), floats; a
        continuous face's whole frame is its still silence image."""
        row, col, rows, cols = self._mouth
        box = coords[row : row + rows, col : col + cols]
        full = self._face[1] if self._face is not None else warp.sample_bilinear(image, coords)
        return full, warp.sample_bicubic(image, box)

    def _composed(self, full, box):
        """`full` and `box` (floats) as uint8, on the silence image outside the mouth's mask where
        the face is continuous."""
        if self._face is not None:  # `full` is the silence image already
            mask, base = self._face
            row, col, rows, cols = self._mouth
            m, b = mask[row : row + rows, col : col + cols], base[row : row + rows, col : col + cols]
            box = b + m * (box - b)
        return _to_uint8(full), _to_uint8(box)

    def _one_fields(self, a, target):
        return self._map_fields(self._points[a], target)

    def _one_map(self, fields):
        return self._maps(fields)[0]

    def _one_draw(self, a, coords):
        return self._composed(*self._sharp(self._images[a], coords))

    def _pair_fields(self, a, b, target):
        return self._map_fields(jnp.concatenate([self._points[a], self._points[b]], axis=1), target)

    def _pair_draw(self, a, b, weight, m0, m1):
        (full0, box0), (full1, box1) = self._sharp(self._images[a], m0), self._sharp(self._images[b], m1)
        return self._composed((1 - weight) * full0 + weight * full1, (1 - weight) * box0 + weight * box1)

    def _samples_chunk(self, a, b, weight, target):
        """Frames of one kind (one sample each, or two cross-faded), `chunk` of them."""
        if b is None:
            coords = self._one_maps(self._one_fields_prog(a, target))
            return self._one_draw_prog(a, coords)
        m0, m1 = self._pair_maps(self._pair_fields_prog(a, b, target))
        return self._pair_draw_prog(a, b, weight, m0, m1)

    def _samples_frames(self, p: Plan, window: int = 8 * CHUNK) -> Iterator[np.ndarray]:
        a, b, w = self.select(p)
        n = len(p.times)
        pair = (a != b) & (w > 0)
        # The first window is one chunk, so that the first frames reach a stream early; the later
        # ones are larger, so that few chunks are padded. Every frame is computed alone, so the
        # windows do not change the frames.
        starts = [0, *range(min(self.chunk, n), n, window)] if n else []
        for start, end in zip(starts, [*starts[1:], n], strict=True):
            span = np.arange(start, end)
            out: dict[int, np.ndarray] = {}
            pending = []
            for kind in (span[~pair[span]], span[pair[span]]):
                for k in range(0, len(kind), self.chunk):
                    idx = kind[k : k + self.chunk]
                    pad = np.concatenate([idx, np.full(self.chunk - len(idx), idx[-1])])
                    target = jnp.asarray(p.targets[pad])
                    one, two = jnp.asarray(a[pad].astype(np.int32)), jnp.asarray(b[pad].astype(np.int32))
                    if pair[idx[0]]:
                        frames = self._samples_chunk(one, two, jnp.asarray(w[pad]), target)
                    else:
                        frames = self._samples_chunk(one, None, None, target)
                    pending.append((idx, frames))
            row, col, rows, cols = self._mouth
            for idx, (full, box) in pending:
                full = np.array(full)
                full[:, row : row + rows, col : col + cols] = np.asarray(box)
                for i, f in zip(idx, full, strict=False):
                    out[int(i)] = f
            yield from (out[int(i)] for i in span)

    # ---------------------------------------------------------------- the footage mode
    def _foot_fields(self, src, dst):
        return warp.map_fields(src, dst, self._anchors, None, shape=self._shape, options=self._foot_options)

    def _foot_map(self, fields):
        return warp.maps_from_fields(fields, shape=self._shape, options=self._foot_options)[0]

    def _foot_mouth(self, video, inverse, coords):
        """A frame's mouth box (floats): the box's map (head layout) taken into the video frame by
        `inverse` (head layout → video frame) and sampled there once, bilinearly, as the
        stabilised crops of the recordings are made, so that its grain and blur are theirs."""
        row, col, rows, cols = self._mouth
        box = coords[row : row + rows, col : col + cols]
        return warp.sample_bilinear(video, box @ inverse[:2, :2].T + inverse[:2, 2])

    def _foot_still(self, video, inverse, coords):
        """A frame's mouth box (uint8) on the still silence image, through the mask."""
        return self._composed(self._face[1][:1, :1], self._foot_mouth(video, inverse, coords))[1]

    def _foot_behind(self, back, back_inverse):
        """A frame (uint8) of the background take, `back` taken into the head's layout by
        `back_inverse`, sampled once from its video frame as the stabilised crops are made."""
        coords = self._pixels @ back_inverse[:2, :2].T + back_inverse[:2, 2]
        return _to_uint8(warp.sample_bilinear(back, coords))

    def _foot_take(self, video, inverse, coords, behind):
        """A frame's mouth box (uint8): the chosen frame's mouth through the mask on `behind`, the
        background frame's box (uint8)."""
        row, col, rows, cols = self._mouth
        mouth = self._foot_mouth(video, inverse, coords)
        b = behind.astype(jnp.float32)
        m = self._face[0][row : row + rows, col : col + cols]
        return _to_uint8(b + m * (mouth - b))

    def _behind(self, back: int) -> _Behind:
        """Take `back`'s frames stabilised into the head's layout, made as they are needed."""
        with self._backs_lock:
            entry = self._backs.get(back)
            if entry is None:
                own = np.flatnonzero(self.head.footage.clip == back)
                h, w = self._shape
                frames = np.empty((len(own), h, w, 3), np.uint8)
                entry = self._backs[back] = _Behind(own, frames, np.zeros(len(own), bool))
                while len(self._backs) > BACKS:
                    self._backs.popitem(last=False)
            self._backs.move_to_end(back)
        return entry

    def _stabilised(self, entry: _Behind, local: np.ndarray) -> np.ndarray:
        """The frames `local` (indices of `entry.own`) of a background take, in the head's layout:
        those not yet made are made now, `chunk` at a time."""
        footage = self.head.footage
        with entry.lock:
            todo = np.unique(local[~entry.done[local]])
            for k in range(0, len(todo), self.chunk):
                part = todo[k : k + self.chunk]
                pad = np.concatenate([part, np.full(self.chunk - len(part), part[-1])])
                index = entry.own[pad]
                inverse = footage.inverses[index]
                made = self._foot_behind_prog(jnp.asarray(footage.frames(index)), jnp.asarray(inverse))
                entry.frames[part] = np.asarray(made)[: len(part)]
                entry.done[part] = True
        return entry.frames[local]

    def background(self, p: Plan, seed: int = 0, still: bool = False) -> int | None:
        """The ``footage`` mode's background take for `p` (an index of `Footage.videos`), drawn by
        `seed` and the plan; None where the face is the still silence image (`still`, or another
        mode)."""
        if self.mode != "footage" or still:
            return None
        said = int.from_bytes(
            hashlib.sha1(np.round(np.asarray(p.targets, np.float64), 1).tobytes()).digest()[:4]
        )
        rng = np.random.default_rng([int(seed), said, 5])
        whole = self._whole_takes()
        return int(whole[rng.integers(len(whole))])

    def _whole_takes(self) -> np.ndarray:
        """The takes tracked in every frame from their first tracked one to their last: behind the
        mouth, a take with a frame lost would jump over it (all takes where none is whole)."""
        if not hasattr(self, "_unbroken"):
            footage = self.head.footage
            last = np.r_[footage.clip[1:] != footage.clip[:-1], True]
            broken = np.unique(footage.clip[(footage.successors() < 0) & ~last])
            whole = np.setdiff1d(np.arange(len(footage.videos)), broken)
            self._unbroken = whole if len(whole) else np.arange(len(footage.videos))
        return self._unbroken

    def shown(self, p: Plan, seed: int = 0, still: bool = False) -> np.ndarray:
        """(T, n, 2) the shapes the frames of `p` show: its targets, in the ``footage`` mode moved
        into the background take's posture (`jaxtalk.head.Footage.posture`)."""
        return self._posed(p, self.background(p, seed, still))

    def _posed(self, p: Plan, take: int | None) -> np.ndarray:
        if take is None:
            return np.asarray(p.targets)
        return (np.asarray(p.targets) + self._lips_kept(self.head.footage.posture[take])).astype(np.float32)

    def _lips_kept(self, posture: np.ndarray) -> np.ndarray:
        """A take's posture as the targets are moved by it: the inner lips' upper and lower points
        (2.2 and 2.3, 2.6 and 2.8, 2.7 and 2.9) moved alike, by the mean of theirs, so that the
        mouth sits where the take's does but opens as the target does. A take that rests with its
        lips apart would otherwise part them at every /b/, /p/ and /m/."""
        names = self.head.point_names
        out = np.array(posture, np.float32)
        for upper, lower in (("2.2", "2.3"), ("2.6", "2.8"), ("2.7", "2.9")):
            if upper in names and lower in names:
                i, j = names.index(upper), names.index(lower)
                out[[i, j]] = 0.5 * (out[i] + out[j])
        return out

    def _footage_frames(self, p: Plan, seed: int, still: bool) -> Iterator[np.ndarray]:
        footage = self.head.footage
        n = len(p.times)
        back = self.background(p, seed, still)
        targets = self._posed(p, back)
        path = self._runs(p, targets, back)
        behind = None
        if back is not None:
            # the background take played through, and back where the utterance is longer
            entry = self._behind(back)
            own = np.arange(len(entry.own))
            cycle = np.concatenate([own, own[-2:0:-1]]) if len(own) > 2 else own
            behind = (entry, cycle[np.arange(n) % len(cycle)])
        # the takes the runs cut to, in the order they are first shown, decoded ahead of the frames
        takes = footage.clip[path]
        order, first = np.unique(takes, return_index=True)
        order = order[np.argsort(first)]
        first = np.sort(first)
        footage.prefetch(order[:AHEAD])
        row, col, rows, cols = self._mouth
        base = np.asarray(_to_uint8(self._face[1])) if back is None else None
        # the next chunk is dispatched (its takes decoded) while this one is computed
        pending = self._foot_chunk(path, targets, behind, 0) if n else None
        for a in range(0, n, self.chunk):
            current = pending
            footage.prefetch(order[np.searchsorted(first, a + self.chunk) :][:AHEAD])
            pending = self._foot_chunk(path, targets, behind, a + self.chunk) if a + self.chunk < n else None
            fulls, boxes = current
            boxes = np.asarray(boxes)
            fulls = [base] * len(boxes) if fulls is None else fulls
            for full, box in list(zip(fulls, boxes, strict=True))[: min(self.chunk, n - a)]:
                frame = np.array(full)
                frame[row : row + rows, col : col + cols] = box
                yield frame

    def _foot_chunk(self, path: np.ndarray, targets: np.ndarray, behind, a: int):
        """The chunk of frames from `a` dispatched: (whole frames of the background take, or None
        on the still face; mouth boxes, a device array). `behind`: the background take's
        `_Behind` and the frame of it behind each frame, or None."""
        footage = self.head.footage
        idx = np.arange(a, a + self.chunk).clip(max=len(path) - 1)  # pad the last chunk
        chosen = path[idx]
        inverse = footage.inverses[chosen]
        # each frame's outline by the ears goes where the face behind it has its own
        if behind is not None:
            entry, local = behind[0], behind[1][idx]
            ears = footage.outline[entry.own[local]]
        else:
            ears = np.broadcast_to(footage.outline_target, (len(idx), *footage.outline_target.shape))
        src = np.concatenate([footage.points[chosen], footage.outline[chosen]], axis=1)
        dst = np.concatenate([targets[idx], ears], axis=1)
        coords = self._foot_maps(
            self._foot_fields_prog(jnp.asarray(src, jnp.float32), jnp.asarray(dst, jnp.float32))
        )
        videos = jnp.asarray(footage.frames(chosen))
        if behind is None:
            return None, self._foot_still_prog(videos, jnp.asarray(inverse), coords)
        fulls = self._stabilised(entry, local)
        row, col, rows, cols = self._mouth
        boxes = jnp.asarray(fulls[:, row : row + rows, col : col + cols])
        return fulls, self._foot_take_prog(videos, jnp.asarray(inverse), coords, boxes)

    def _runs(self, p: Plan, targets: np.ndarray, back: int | None) -> np.ndarray:
        footage = self.head.footage
        prefer = None if back is None else footage.clip == back
        # inside a bilabial, or nearer its centre than the next viseme's (a /b/ shorter than a frame)
        lips = [_phones.VISEME_INDEX[b] for b in ("B", "P", "M")]
        w = np.asarray(p.weight)
        near = (np.isin(p.v0, lips) & (w < 0.5)) | (np.isin(p.v1, lips) & (w >= 0.5))
        closed = np.isin(p.nearest, lips) | near
        return _select.select_runs(
            footage.points, footage.successors(), targets, prefer=prefer, closed=closed, **self.selection
        )

    def _solve_fix(self, v0, v1, weight, target):
        return self._map_fields(self._linear(v0, v1, weight), target)

    def _correct(self, image, v0, v1, weight, target, fields):
        """The paper's further warp (§6.1) from the linear shape onto the coarticulated one."""
        (coords,) = self._maps(fields)
        return _to_uint8(warp.sample_bilinear(image, coords))

    def select(
        self, p: Plan, seed: int = 0, still: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples mode's (a, b, w) per frame: the two samples each frame blends and b's
        weight (`jaxtalk.render._select`); in the ``footage`` mode the footage frame of each frame
        (as a and b, w 0; `seed` and `still` as in `frames`); the plan's own visemes and weights in
        other modes."""
        if self.mode == "footage":
            back = self.background(p, seed, still)
            path = self._runs(p, self._posed(p, back), back)
            return path, path, np.zeros(len(path), np.float32)
        if self.mode != "samples":
            return p.v0, p.v1, p.weight
        costs = dict(self.selection)
        fade = costs.pop("fade", _select.FADE)
        path = _select.select(self._table, p.targets, (p.v0, p.v1, p.nearest), **costs)
        return _select.crossfade(path, fade)

    def _chunk(self, p: Plan, chosen, a: int):
        idx = np.arange(a, a + self.chunk).clip(max=len(p.times) - 1)  # pad the last chunk
        v0, v1, weight = (jnp.asarray(x[idx]) for x in chosen)
        target = jnp.asarray(p.targets[idx])
        fields = self._fields(v0, v1, weight, target)
        out = self._draw(v0, v1, weight, jnp.asarray(p.nearest[idx]), target, fields)
        if self.mode == "paper":
            out = self._fix(out, v0, v1, weight, target, self._fix_fields(v0, v1, weight, target))
        return out

    def living_frames(self, p: Plan, phones, fps: float, *, motion: bool = True, blinks: bool = True,
                      seed: int = 0, window: int = 8 * CHUNK):  # fmt: skip
        """The frames of `p` with the head's blinks and motion (`jaxtalk.living.living_frames`,
        `phones` the utterance's), and the `Animation`: what every way of rendering shows. A still
        head without blinks is a still face in the ``footage`` mode too; a background take blinks
        of its own, so none are composited on it."""
        from jaxtalk import living

        still = not motion and not blinks
        made = self.frames(p, window=window, seed=seed, still=still)
        blinks = blinks and self.background(p, seed, still) is None
        return living.living_frames(made, self.head.idle, phones, p.times, fps, motion=motion, blinks=blinks,
                                    seed=seed)  # fmt: skip

    def frames(
        self, p: Plan, *, window: int = 8 * CHUNK, seed: int = 0, still: bool = False
    ) -> Iterator[np.ndarray]:
        """uint8 (H, W, 3) frames of `p`, made `chunk` at a time.

        The next chunk is dispatched before this one is handed over, so that synthesis runs while
        the consumer (the video encoder) works. The ``samples`` mode makes the frames after the
        first chunk `window` at a time (the frames that show one sample, and those that cross-fade
        two, each in chunks of their own): a larger window pads fewer chunks, a smaller one hands
        frames over sooner (a live stream takes one chunk). The frames are the same either way.

        The ``footage`` mode shows its mouths on a background take drawn by `seed` (`background`),
        or with `still` on the still silence image.
        """
        if self.mode == "samples":
            yield from self._samples_frames(p, max(int(window), 1))
            return
        if self.mode == "footage":
            yield from self._footage_frames(p, seed, still)
            return
        n = len(p.times)
        chosen = self.select(p)
        pending = self._chunk(p, chosen, 0) if n else None
        for a in range(0, n, self.chunk):
            current = pending
            pending = self._chunk(p, chosen, a + self.chunk) if a + self.chunk < n else None
            yield from np.asarray(current)[: min(self.chunk, n - a)]


@dataclasses.dataclass(eq=False)
class _Behind:
    """A background take's frames stabilised into the head's layout (`Synthesiser._behind`):
    `own`, its footage frames; `frames`, those of them made, where `done`."""

    own: np.ndarray
    frames: np.ndarray
    done: np.ndarray
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)
