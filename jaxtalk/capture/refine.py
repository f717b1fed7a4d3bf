"""Lips tracked by analysis-by-synthesis: the renderer's warp run backwards.

dlib answers in whole pixels, and its answer moves with the detector's box. The renderer warps a
real sample of the mouth onto any shape with a pure, differentiable JAX program; run backwards, it
tracks: the refined shape of a frame is the one whose rendering matches the frame.

For each frame, from the tracker's points `p0` (22, 2) in a stabilised crop:

- **Reference**: the head's sample (viseme images and samples) whose lips are nearest `p0`'s,
  after their centroids are put together.
- **Shape**: ``p(θ) = m + s · (p0 + Σ cᵢ eᵢ − m) + t``, with the head's principal components
  ``eᵢ`` (`Head.shape_model`), a scale ``s`` and a shift ``t`` about the centroid ``m`` of `p0`'s
  lips, and a gain and bias for the reference's light.
- **Error**: over a grid of pixels round `p0`'s lips, the reference warped onto ``p(θ)`` (the
  backward RBF map of `jaxtalk.warp.warp_rbf`, the renderer's kernel and anchors) against the
  frame, through a Cauchy loss (`ROBUST`, in grey levels), so that teeth, tongue and highlights
  the reference does not show weigh little; plus the shape prior ``Σ (cᵢ / σᵢ)²`` times `prior`.
- **Solve**: optimistix's Levenberg–Marquardt, batched over frames (`jax.vmap`).

A frame whose error at the end of its steps stays above `max_cost`, or whose shape moves further
than `max_move` pixels from `p0`, keeps `p0`, and is flagged (`Refined.ok`). A solve that runs out
of steps keeps its last iterate: the error, not convergence, says whether it fits.
"""

from __future__ import annotations

import copy
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxtalk.warp import evaluate, sample_bilinear, warp_rbf

#: The lip points (outer and inner), in `jaxtalk.features` order: the shape the error looks at.
LIPS = tuple(range(18))
#: The pixel grid of the error: rows × columns over the lips' box, grown by `MARGIN` (of the
#: crop's side) on every side.
GRID = (24, 40)
MARGIN = 0.03
#: Where a frame's reference comes from: its nearest sample, or a linear model of all samples'
#: shape-free textures.
REFERENCES = ("appearance", "nearest")
#: The shape-free textures: rows × columns over the mean lips' box (grown by `MARGIN`); and the
#: share of their variance the appearance model keeps.
TEXTURE = (30, 50)
TEXTURE_VARIANCE = 0.95
#: Frames refined at once (a batch is padded to it, so that one program serves every call).
BATCH = 32
#: Luminance weights of the grey the error compares.
GREY = (0.299, 0.587, 0.114)
#: Cauchy scale of the photometric residuals (in [0, 1] grey levels).
ROBUST = 0.06
#: The largest mean robust error per residual of a frame whose refinement is kept, by reference.
#: The appearance model fits real GRID s1 frames of its speaker to at most 0.06 (median 0.023), a
#: hand over the mouth to 0.2 and a frame blurred by 8 px to 0.11.
MAX_COST = {"appearance": 0.08, "nearest": 0.12}


@dataclasses.dataclass(frozen=True)
class Refined:
    """The refinement of a batch of frames: `points` (n, 22, 2), `ok` (n,) whether each frame's
    refinement was kept (else its points are the tracker's), `cost` (n,) the mean robust error
    per residual at the end, `moved` (n,) the largest move of a lip point (px)."""

    points: np.ndarray
    ok: np.ndarray
    cost: np.ndarray
    moved: np.ndarray


def _check(name: str, value, low: float, high: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v >= low and (high is None or v <= high)):
        span = f"{low:g} … {high:g}" if high is not None else f"at least {low:g}"
        raise ValueError(f"{name}: expected a number {span}, got {value!r}")
    return v


class Refiner:
    """Analysis-by-synthesis refinement of lip points against a head's own samples (module
    docstring).

    **Arguments:**

    - `head`: the `jaxtalk.head.Head` whose samples are the references (its crops must be the
      frames' crops: the same speaker, size and stabilisation).
    - `prior`: the weight of the shape prior (0: none).
    - `steps`: Levenberg–Marquardt's most steps.
    - `max_cost`, `max_move`: a frame whose mean robust error per residual ends above `max_cost`
      (default: `MAX_COST`'s for the reference),
      or whose lip points move more than `max_move` px, keeps the tracker's points.
    - `reference`: ``"appearance"`` (a linear model of all samples' shape-free textures) or
      ``"nearest"`` (each frame's nearest sample).
    - `without`: indices of the head's samples (viseme images first, then each phone's samples,
      in `jaxtalk.phones.VISEMES` order) to leave out, to measure on frames made from them.
    - `congeal`: rounds of `congeal` first: the samples' own points refined against each other,
      so that the references agree with their pixels (two rounds move the lips 0.6, then 0.2 px).
    - `temporal`: the weight (per px², against the photometric error's) of a second solve's pull
      of each frame's lips toward the mean of its neighbours' first solves (`refine`'s `frames`
      says which are neighbours); 0: none.
    """

    def __init__(
        self,
        head,
        *,
        reference: str = "appearance",
        prior: float = 1.0,
        steps: int = 12,
        max_cost: float | None = None,
        max_move: float = 4.0,
        without: tuple[int, ...] = (),
        congeal: int = 0,
        temporal: float = 0.0,
    ) -> None:
        if reference not in REFERENCES:
            raise ValueError(f"reference: expected one of {', '.join(REFERENCES)}, got {reference!r}")
        self.reference = reference
        self.prior = _check("prior", prior, 0.0)
        self.steps = int(_check("steps", steps, 1, 1000))
        self.max_cost = MAX_COST[reference] if max_cost is None else _check("max_cost", max_cost, 0.0)
        self.max_move = _check("max_move", max_move, 0.0)
        self.temporal = _check("temporal", temporal, 0.0)
        self.size = head.size
        self.anchors = np.asarray(head.anchors, np.float32)
        images, points = [], []
        for phone in head.phones:
            images.append(np.clip(np.asarray(head.images[phone]) * 255.0 + 0.5, 0, 255).astype(np.uint8))
            points.append(head.points[phone])
            for img, pts in head.samples.get(phone, []):
                images.append(np.asarray(img, np.uint8))
                points.append(pts)
        keep = np.setdiff1d(np.arange(len(images)), np.asarray(without, int))
        if len(keep) < 2:
            raise ValueError(f"without: leaves {len(keep)} of {len(images)} samples; at least 2 are needed")
        self.images = np.stack(images)[keep]
        self.points = np.asarray(points, np.float32)[keep]
        self.margin = MARGIN * max(self.size)
        self.model = lip_model(self.points)
        self._appearance = None
        if isinstance(congeal, bool) or not isinstance(congeal, int) or not 0 <= congeal <= 10:
            raise ValueError(f"congeal: expected a whole number of rounds 0 … 10, got {congeal!r}")
        for _ in range(congeal):
            self.congeal()

    def subset(self, keep) -> Refiner:
        """This refiner with only the references `keep` (indices into its `images` and `points`)."""
        keep = np.asarray(keep, int)
        other = copy.copy(self)
        other.images, other.points = self.images[keep], self.points[keep]
        other.model, other._appearance = lip_model(other.points), None
        return other

    def congeal(self, folds: int = 5) -> np.ndarray:
        """One round of congealing the references' own points: each fifth of the samples is refined
        against the rest, so that their labels (dlib's) agree with what their pixels show. Returns
        how far each sample's lips moved (px); the refiner then uses the new points."""
        order = np.random.default_rng(0).permutation(len(self.points))
        new = self.points.astype(np.float64).copy()
        for part in np.array_split(order, folds):
            rest = np.setdiff1d(np.arange(len(self.points)), part)
            new[part] = self.subset(rest).refine(self.images[part], self.points[part]).points
        moved = np.abs(new - self.points)[:, list(LIPS)].max(axis=(1, 2))
        self.points = new.astype(np.float32)
        self.model, self._appearance = lip_model(self.points), None
        return moved

    @property
    def appearance(self):
        """The linear appearance model of the samples' shape-free textures (`appearance_model`)."""
        if self._appearance is None:
            self._appearance = appearance_model(self.images, self.points, self.anchors, self.margin)
        return self._appearance

    # -------------------------------------------------------------------------------- choices

    def nearest(self, points: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
        """(n,) the reference of each frame: the sample whose lips, centred, are nearest;
        `exclude` (n,) a reference each frame may not take (to measure on the head's own samples)."""
        p = np.asarray(points, np.float64)[:, LIPS]
        r = self.points[:, LIPS].astype(np.float64)
        p = p - p.mean(axis=1, keepdims=True)
        r = r - r.mean(axis=1, keepdims=True)
        d = ((p[:, None] - r[None]) ** 2).sum(axis=(2, 3))
        if exclude is not None:
            d[np.arange(len(p)), np.asarray(exclude)] = np.inf
        return np.argmin(d, axis=1)

    def grid(self, points: np.ndarray) -> np.ndarray:
        """(n, rows·cols, 2) the pixels of each frame's error: a grid over its lips' box."""
        p = np.asarray(points, np.float64)[:, LIPS]
        lo = p.min(axis=1) - self.margin
        hi = p.max(axis=1) + self.margin
        u = (np.arange(GRID[1]) + 0.5) / GRID[1]
        v = (np.arange(GRID[0]) + 0.5) / GRID[0]
        uu, vv = np.meshgrid(u, v)
        unit = np.stack([uu.ravel(), vv.ravel()], axis=-1)
        return (lo[:, None] + unit[None] * (hi - lo)[:, None]).astype(np.float32)

    # -------------------------------------------------------------------------------- solving

    def _batches(self, crops, p0, exclude, targets, weights):
        parts = [
            self._solve(crops[i : i + BATCH], p0[i : i + BATCH], exclude, i, targets[i : i + BATCH],
                        weights[i : i + BATCH])
            for i in range(0, len(p0), BATCH)
        ]  # fmt: skip
        return tuple(np.concatenate(x) for x in zip(*parts, strict=True))

    def _solve(self, crops, p0, exclude, offset, targets, weights):
        """One batch of at most `BATCH` frames, padded to `BATCH` (one compiled program for all)."""
        n = len(p0)
        pad = BATCH - n
        crops = np.concatenate([crops, np.repeat(crops[-1:], pad, axis=0)])
        p0 = np.concatenate([p0, np.repeat(p0[-1:], pad, axis=0)])
        targets = np.concatenate([targets, np.repeat(targets[-1:], pad, axis=0)])
        weights = np.concatenate([weights, np.zeros(pad)])
        if exclude is not None:
            exclude = np.asarray(exclude)[offset : offset + n]
            exclude = np.concatenate([exclude, np.repeat(exclude[-1:], pad)])
        grid = self.grid(p0)
        # the solve runs in JAX's default float: float32, or float64 where x64 is on (optimistix's
        # damping takes that dtype, and every array must share it)
        f = jnp.asarray(0.0).dtype

        def arr(x):
            return jnp.asarray(x, f)

        mean, comps, sd, perp = self.model
        model = (arr(mean), arr(comps), arr(sd), arr(perp))
        if self.reference == "nearest":
            ref = self.nearest(p0, exclude)
            out, cost = _solve(
                jnp.asarray(crops),
                arr(p0),
                jnp.asarray(self.images[ref]),
                arr(self.points[ref]),
                arr(grid),
                model,
                arr(self.anchors),
                arr(self.prior),
                arr(targets),
                arr(weights),
                self.steps,
            )
        else:
            out, cost = _solve_appearance(
                jnp.asarray(crops),
                arr(p0),
                tuple(arr(a) for a in self.appearance),
                model,
                arr(self.prior),
                arr(targets),
                arr(weights),
                self.steps,
            )
        return np.asarray(out)[:n], np.asarray(cost)[:n]

    def refine(self, crops, points, *, exclude=None, frames=None) -> Refined:
        """Refine `points` (n, 22, 2) against the stabilised `crops` (n, H, W, 3) uint8.

        `frames` (n,): the frames' numbers in their video, so that with `temporal` a frame whose
        previous and next frames are among them is drawn toward their first solves' mean."""
        crops = np.asarray(crops)
        given = np.asarray(points, np.float64)
        p0 = given.astype(np.float32)
        if crops.ndim != 4 or crops.shape[1:3] != self.size or crops.shape[3] != 3:
            want = f"(n, {self.size[0]}, {self.size[1]}, 3)"
            raise ValueError(f"crops: expected {want} uint8 frames, got {crops.shape}")
        if p0.shape != (len(crops), self.points.shape[1], 2):
            raise ValueError(f"points: expected ({len(crops)}, {self.points.shape[1]}, 2), got {p0.shape}")
        if not np.isfinite(p0).all():
            raise ValueError("points: expected finite points (frames without a face have none to refine)")
        if len(crops) == 0:
            return Refined(given, np.zeros(0, bool), np.zeros(0), np.zeros(0))
        targets, weights = np.zeros((len(p0), len(LIPS), 2), np.float32), np.zeros(len(p0))
        solved, cost = self._batches(crops, p0, exclude, targets, weights)
        if self.temporal > 0 and frames is not None:
            frames = np.asarray(frames, int)
            if frames.shape != (len(p0),):
                raise ValueError(f"frames: expected ({len(p0)},) frame numbers, got {frames.shape}")
            inner = np.flatnonzero((frames[2:] - frames[:-2] == 2) & (frames[1:-1] - frames[:-2] == 1)) + 1
            lips = solved[:, LIPS]
            targets[inner] = 0.5 * (lips[inner - 1] + lips[inner + 1])
            weights[inner] = self.temporal
            solved, cost = self._batches(crops, p0, exclude, targets, weights)
        out = given.copy()  # only the lips move; the other points are kept as given
        out[:, LIPS] = solved[:, LIPS]
        moved = np.abs(out[:, LIPS] - p0[:, LIPS]).max(axis=(1, 2))
        ok = np.isfinite(cost) & (cost <= self.max_cost) & (moved <= self.max_move)
        final = np.where(ok[:, None, None], out, given)  # a frame not fitted keeps its points exactly
        return Refined(final, ok, cost, moved)


def lip_model(points: np.ndarray, variance: float = 0.98):
    """PCA of the lips' shapes with their centroid removed: (mean (18, 2), components (k, 18, 2),
    their standard deviations (k,), and the standard deviation per coordinate of what they leave
    out); the prior that keeps a refined shape a shape these lips make."""
    lips = np.asarray(points, np.float64)[:, LIPS]
    lips = lips - lips.mean(axis=1, keepdims=True)
    flat = lips.reshape(len(lips), -1)
    mean = flat.mean(axis=0)
    _, s, vt = np.linalg.svd(flat - mean, full_matrices=False)
    var = s**2 / max(len(flat) - 1, 1)
    k = int(np.searchsorted(np.cumsum(var) / var.sum(), variance) + 1)
    rest = var[k:].sum() / max(flat.shape[1] - k, 1)
    perp = float(np.sqrt(max(rest, 1e-4)))
    # padded with components of zero (whose residuals are zero) to a size of `_bucket`'s, so that
    # the solve's program is compiled once for models of about as many components
    size = _bucket(k)
    comps = np.zeros((size, flat.shape[1]), np.float32)
    comps[:k] = vt[:k]
    sd = np.ones(size, np.float32)
    sd[:k] = np.sqrt(var[:k])
    return mean.reshape(-1, 2).astype(np.float32), comps.reshape(size, -1, 2), sd, perp


def _bucket(k: int) -> int:
    """The padded size of `k` components: the next power of two, at least 8."""
    return max(8, 1 << max(int(k) - 1, 0).bit_length())


def _cauchy(r: jax.Array) -> jax.Array:
    """Residuals whose squares are the Cauchy loss log(1 + r²): r·√(log1p(u)/u), u = r², which is
    1 as u → 0."""
    u = r * r
    return r * jnp.sqrt(jnp.where(u < 1e-6, 1.0 - 0.5 * u, jnp.log1p(u) / jnp.maximum(u, 1e-6)))


def _moved(delta: jax.Array, p0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The lip points ``p0``'s plus `delta`'s first 36 entries, and the whole shape with them."""
    lips = p0[jnp.array(LIPS)] + delta[: len(LIPS) * 2].reshape(-1, 2)
    return lips, p0.at[jnp.array(LIPS)].set(lips)


def _prior(lips: jax.Array, model, prior) -> jax.Array:
    """The shape prior's residuals: the lips' centred shape in the lip model's standard deviations,
    and what the model leaves out in its per-coordinate spread."""
    mean, comps, sd, perp = model
    y = (lips - jnp.mean(lips, axis=0) - mean).ravel()
    flat = comps.reshape(comps.shape[0], -1)
    a = flat @ y
    return jnp.sqrt(prior) * jnp.concatenate([a / sd, (y - flat.T @ a) / perp])


def _temporal(lips: jax.Array, target: jax.Array, weight) -> jax.Array:
    """The pull toward the neighbours' mean `target` (px, times √`weight`; 0 without)."""
    return jnp.sqrt(weight) * (lips - target).ravel()


def residuals(delta, p0, frame_values, ref_image, ref_points, grid, model, anchors, prior, target, weight):
    """One frame's robust photometric residuals (rows·cols) and its shape prior, for lip points
    ``p0 + delta`` (`delta`: (18·2 + 2,), the lip points' moves, then the light's gain and bias)."""
    n = len(LIPS) * 2
    lips, shape = _moved(delta, p0)
    rbf = warp_rbf(ref_points, shape, anchors=anchors, kernel="imq")
    coords = evaluate(rbf, grid)
    rendered = sample_bilinear(ref_image, coords) @ jnp.asarray(GREY, coords.dtype) / 255.0
    r = (jnp.exp(delta[n]) * rendered + delta[n + 1] - frame_values) / ROBUST
    return jnp.concatenate([_cauchy(r), _prior(lips, model, prior), _temporal(lips, target, weight)])


def _fit(fn, args, size: int, unknowns: int, p, steps: int):
    """One frame's Levenberg–Marquardt solve of `fn` (residuals, of which the first `size` are
    photometric) from zero: its shape, and the mean robust error per photometric residual."""
    import lineax as lx
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=1e-3, atol=1e-4, linear_solver=lx.Normal(lx.Cholesky()))
    sol = optx.least_squares(
        fn, solver, jnp.zeros(unknowns, p.dtype), args=args, max_steps=steps, throw=False
    )
    r = fn(sol.value, args)[:size]
    return _moved(sol.value, p)[1], jnp.mean(r * r)


@functools.partial(jax.jit, static_argnums=(10,))
def _solve(crops, p0, ref_images, ref_points, grids, model, anchors, prior, targets, weights, steps):
    def one(crop, p, ref_image, ref_pts, grid, target, weight):
        values = sample_bilinear(crop, grid) @ jnp.asarray(GREY, grid.dtype) / 255.0
        args = (p, values, ref_image, ref_pts, grid, model, anchors, prior, target, weight)
        return _fit(lambda d, a: residuals(d, *a), args, grid.shape[0], len(LIPS) * 2 + 2, p, steps)

    return jax.vmap(one)(crops, p0, ref_images, ref_points, grids, targets, weights)


def texture_grid(points: np.ndarray, margin: float) -> np.ndarray:
    """The `TEXTURE` grid over `points`' lips' box grown by `margin`: (rows·cols, 2) pixel
    coordinates."""
    lips = np.asarray(points, np.float64)[list(LIPS)]
    lo, hi = lips.min(axis=0) - margin, lips.max(axis=0) + margin
    v = (np.arange(TEXTURE[0]) + 0.5) / TEXTURE[0]
    u = (np.arange(TEXTURE[1]) + 0.5) / TEXTURE[1]
    uu, vv = np.meshgrid(u, v)
    return (lo + np.stack([uu.ravel(), vv.ravel()], axis=-1) * (hi - lo)).astype(np.float32)


def appearance_model(images: np.ndarray, points: np.ndarray, anchors: np.ndarray, margin: float):
    """A linear model of the samples' shape-free textures, and the warp that places it on a shape.

    Every sample is warped onto the samples' mean shape (the renderer's backward RBF map) and read
    in grey on the `TEXTURE` grid over its lips: their mean and principal components keeping
    `TEXTURE_VARIANCE`. Where a grid point lands on a frame whose lips have the shape ``S`` is the
    RBF map with its centres on the mean shape and the anchors, which is linear in ``S``: the grid
    point plus ``weights @ (S − mean shape)``, with `weights` fixed; so a candidate shape costs a
    small product, not a solve.

    **Returns:** (grid (N, 2), mean shape (22, 2), weights (N, 22), mean texture (N,),
    components (m, N), each one standard deviation).
    """
    mean_shape = np.asarray(points, np.float64).mean(axis=0).astype(np.float32)
    xy = texture_grid(mean_shape, margin)
    anchors = jnp.asarray(anchors, jnp.float32)
    tex = np.stack([
        np.asarray(_texture(jnp.asarray(i), jnp.asarray(p, jnp.float32), jnp.asarray(mean_shape),
                            jnp.asarray(xy), anchors))
        for i, p in zip(images, points, strict=True)
    ])  # fmt: skip
    mean = tex.mean(axis=0)
    _, s, vt = np.linalg.svd(tex - mean, full_matrices=False)
    var = s**2
    m = int(np.searchsorted(np.cumsum(var) / var.sum(), TEXTURE_VARIANCE) + 1)
    # scaled to one standard deviation, and padded with zero components (whose coefficients the
    # unit prior holds at 0) to `_bucket`'s size: one compiled solve for models of about as many
    comps = np.zeros((_bucket(m), tex.shape[1]))
    comps[:m] = vt[:m] * (s[:m, None] / np.sqrt(max(len(tex) - 1, 1)))

    # the forward map mean shape → S at the grid: linear in S (fixed centres), one column a point
    # (each point moved by a pixel in x, all in one program)
    moved = np.repeat(mean_shape[None], len(mean_shape) + 1, axis=0)
    moved[np.arange(1, len(moved)), np.arange(len(mean_shape)), 0] += 1.0
    placed = _place(jnp.asarray(moved), jnp.asarray(mean_shape), jnp.asarray(xy), anchors)
    placed = np.asarray(placed, np.float64)
    weights = (placed[1:, :, 0] - placed[0, :, 0]).T
    return (xy, mean_shape, weights.astype(np.float32), mean.astype(np.float32), comps.astype(np.float32))


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, None, None, None))
def _place(shape, mean_shape, xy, anchors):
    """Where the grid `xy` over the mean shape lands on a frame whose points are `shape`."""
    return evaluate(warp_rbf(shape, mean_shape, anchors=anchors, kernel="imq"), xy)


@jax.jit
def _texture(image, pts, mean_shape, xy, anchors):
    """`image`'s grey on the grid `xy` over the mean shape, its lips `pts` warped onto it."""
    rbf = warp_rbf(pts, mean_shape, anchors=anchors, kernel="imq")
    return sample_bilinear(image, evaluate(rbf, xy)) @ jnp.asarray(GREY, xy.dtype) / 255.0


def appearance_residuals(delta, p0, crop_grey, app, model, prior, target, weight):
    """As `residuals`, with the appearance model's texture (``delta``'s last m entries its
    coefficients) read where the grid lands on the frame for lip points ``p0 + delta``."""
    xy, mean_shape, weights, mean_tex, comps_tex = app
    n = len(LIPS) * 2
    lips, shape = _moved(delta, p0)
    seen = sample_bilinear(crop_grey, xy + weights @ (shape - mean_shape))[:, 0]
    model_tex = mean_tex + delta[n + 2 :] @ comps_tex
    r = (jnp.exp(delta[n]) * model_tex + delta[n + 1] - seen) / ROBUST
    # the texture's coefficients are in standard deviations: a unit prior keeps it a texture of these lips
    return jnp.concatenate(
        [_cauchy(r), _prior(lips, model, prior), delta[n + 2 :], _temporal(lips, target, weight)]
    )


@functools.partial(jax.jit, static_argnums=(7,))
def _solve_appearance(crops, p0, app, model, prior, targets, weights, steps):
    unknowns = len(LIPS) * 2 + 2 + app[4].shape[0]

    def one(crop, p, target, weight):
        grey = (crop.astype(p.dtype) @ jnp.asarray(GREY, p.dtype) / 255.0)[..., None]
        args = (p, grey, app, model, prior, target, weight)
        return _fit(lambda d, a: appearance_residuals(d, *a), args, app[0].shape[0], unknowns, p, steps)

    return jax.vmap(one)(crops, p0, targets, weights)
