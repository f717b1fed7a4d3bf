"""Frame synthesis: the compiled, vmapped programs that turn a `Plan` into uint8 frames."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk import morph, warp
from jaxtalk.head import Head
from jaxtalk.render import _select
from jaxtalk.render._plan import Plan

MODES = ("samples", "coarticulated", "paper", "linear", "crossfade", "nearest")
CHUNK = 16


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
    visemes; `selection` holds its costs.
    """

    head: Head
    mode: str = "coarticulated"
    kernel: str = "imq"
    grid: int | str = "auto"
    chunk: int = CHUNK
    selection: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        if self.kernel not in warp.KERNELS:
            raise ValueError(f"kernel: expected one of {', '.join(warp.KERNELS)}, got {self.kernel!r}")
        if self.mode == "samples":
            images, points, _ = self.head.stack_samples()
            self._table = _select.SampleTable.create(
                images, points, self.head.sample_rows(), self.head.anchors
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
        self._anchors = jnp.asarray(self.head.anchors, jnp.float32)
        self._fields = jax.jit(jax.vmap(self._solve))
        self._draw = jax.jit(jax.vmap(self._one))
        self._fix_fields = jax.jit(jax.vmap(self._solve_fix))
        self._fix = jax.jit(jax.vmap(self._correct))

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
        if self.mode == "samples":
            # the real samples are sharp and each is warped little: cubic sampling in the exact
            # region (the mouth) keeps their detail, where bilinear sampling would halve it
            out = (1 - weight) * self._sharp(img0, m0) + weight * self._sharp(img1, m1)
            return _to_uint8(out)
        out = morph.blend_warped(img0, img1, m0, m1, weight)
        return out if self.mode == "paper" else _to_uint8(out)

    def _sharp(self, image, coords):
        region = self._options.region
        if region is None:
            return warp.sample_bicubic(image, coords)
        return warp.sample_sharp_inside(image, coords, (*region.origin, region.rows, region.cols))

    def _solve_fix(self, v0, v1, weight, target):
        return self._map_fields(self._linear(v0, v1, weight), target)

    def _correct(self, image, v0, v1, weight, target, fields):
        """The paper's further warp (§6.1) from the linear shape onto the coarticulated one."""
        (coords,) = self._maps(fields)
        return _to_uint8(warp.sample_bilinear(image, coords))

    def select(self, p: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples mode's (a, b, w) per frame: the two samples each frame blends and b's
        weight (`jaxtalk.render._select`); the plan's own visemes and weights in other modes."""
        if self.mode != "samples":
            return p.v0, p.v1, p.weight
        path = _select.select(self._table, p.targets, (p.v0, p.v1, p.nearest), **self.selection)
        return _select.crossfade(path)

    def _chunk(self, p: Plan, chosen, a: int):
        idx = np.arange(a, a + self.chunk).clip(max=len(p.times) - 1)  # pad the last chunk
        v0, v1, weight = (jnp.asarray(x[idx]) for x in chosen)
        target = jnp.asarray(p.targets[idx])
        fields = self._fields(v0, v1, weight, target)
        out = self._draw(v0, v1, weight, jnp.asarray(p.nearest[idx]), target, fields)
        if self.mode == "paper":
            out = self._fix(out, v0, v1, weight, target, self._fix_fields(v0, v1, weight, target))
        return out

    def frames(self, p: Plan) -> Iterator[np.ndarray]:
        """uint8 (H, W, 3) frames of `p`, made `chunk` at a time.

        The next chunk is dispatched before this one is handed over, so that synthesis runs while
        the consumer (the video encoder) works.
        """
        n = len(p.times)
        chosen = self.select(p)
        pending = self._chunk(p, chosen, 0) if n else None
        for a in range(0, n, self.chunk):
            current = pending
            pending = self._chunk(p, chosen, a + self.chunk) if a + self.chunk < n else None
            yield from np.asarray(current)[: min(self.chunk, n - a)]
