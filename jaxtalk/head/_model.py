"""The head: its viseme images and samples, their points, the anchors, the shape model, and the
checks a head must pass (`Head.validate`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxtalk import features
from jaxtalk import living as _living
from jaxtalk import phones as _phones
from jaxtalk.coarticulation import FittedParams
from jaxtalk.head import _folder
from jaxtalk.head._appearance import sample_appearance
from jaxtalk.head._folder import APPEARANCE, PARAMS, HeadError, to_uint8
from jaxtalk.head._footage import Footage
from jaxtalk.shape import ShapeModel

#: Feature points closer than this (px) count as coincident.
MIN_SEPARATION = 0.5
#: `Head.mouth_mask`'s full-weight margin around the lips and chin, and its fade, at 256 px high
#: (both scale with the head's height). The margin takes in the skin around the mouth up to the
#: nostrils: shown from the still silence image, that skin froze beside a moving mouth (no camera
#: grain changing from frame to frame, the lips' neighbours not moving with them), which the
#: realism benchmark's change features read at once; from the sample it moves as a recording's
#: does, and no more (docs/benchmarks.md).
MASK_GROW, MASK_FEATHER = 24.0, 12.0
#: How far beyond the outer eye corners `Head.mouth_mask` reaches for the jaw line, as a share of
#: the distance between them.
JAW_REACH = 0.15
#: `Head.mouth_mask` leaves out the places where the samples' outline moves: where, over the
#: samples, the share that disagree with the silence image on being skin reaches this (blurred by
#: `OUTLINE_BLUR` px at 256 px high). There the neck's side, the collar and the background come
#: from the silence image, still. The cut fades over `OUTLINE_FADE` px (at 256 px high).
OUTLINE_SHARE, OUTLINE_BLUR, OUTLINE_FADE = 0.15, 2.0, 3.0


@dataclasses.dataclass(frozen=True)
class Head:
    """A loaded, validated head.

    **Fields:**

    - `name`, `source`, `licence`, `attribution`: from the manifest.
    - `images`: phone → (H, W, 3) float32 image in [0, 1].
    - `points`: phone → (22, 2) float32 feature points.
    - `anchors`: (m, 2) float32 fixed points.
    - `point_names`: the FDP ids of the points.
    - `fitted`: fitted coarticulation parameters (`FittedParams`) shipped with the head, or None.
    - `samples`: phone → further real frames of it, a list of `(image, points)` pairs: (H, W, 3)
      uint8 and (22, 2) float32 (the viseme image is sample 0 and is not listed).
    - `idle`: the speaker's blinks and head motion (`jaxtalk.living.Idle`), or None.
    - `face`: "whole" (the samples mode shows each chosen sample's whole face) or "continuous"
      (only the mouth, jaw and chin come from the chosen sample, inside `mouth_mask`; the rest of
      the face is the silence image's, still).
    - `footage`: every tracked frame of the head's takes, by reference (`jaxtalk.head.Footage`,
      the ``footage`` mode), or None.
    """

    name: str
    images: dict[str, np.ndarray]
    points: dict[str, np.ndarray]
    anchors: np.ndarray
    point_names: tuple[str, ...] = features.FDP_IDS
    source: str = ""
    licence: str = ""
    attribution: str = ""
    path: Path | None = None
    fitted: FittedParams | None = None
    samples: dict[str, list[tuple[np.ndarray, np.ndarray]]] = dataclasses.field(default_factory=dict)
    idle: _living.Idle | None = None
    face: str = "whole"
    footage: Footage | None = None

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) of every image."""
        first = next(iter(self.images.values()))
        return first.shape[0], first.shape[1]

    @property
    def phones(self) -> tuple[str, ...]:
        """The phones that have their own image, in `jaxtalk.phones.VISEMES` order."""
        return tuple(p for p in _phones.VISEMES if p in self.images)

    def viseme_for(self, phone: str) -> str:
        """The phone whose image shows `phone` (itself, or one of its class)."""
        return _phones.borrow(phone, self.images)

    def image(self, phone: str) -> np.ndarray:
        return self.images[self.viseme_for(phone)]

    def shape(self, phone: str) -> np.ndarray:
        return self.points[self.viseme_for(phone)]

    @property
    def shape_model(self) -> ShapeModel:
        """PCA over the viseme shapes keeping 99 % of the variance (paper §5), cached."""
        cached = self.__dict__.get("_shape_model")
        if cached is None:
            samples = np.stack([self.points[p].reshape(-1) for p in self.phones]).astype(np.float64)
            cached = ShapeModel.fit(samples, variance=0.99)
            object.__setattr__(self, "_shape_model", cached)
        return cached

    def resized(self, size: int) -> Head:
        """The head scaled so that its images are `size` pixels high (aspect kept); downscaling only.

        Raises `HeadError` for a size the head cannot give (larger than its images, or < 32).
        """
        from skimage.transform import resize

        h, w = self.size
        if size == h:
            return self
        if not 32 <= size <= h:
            raise HeadError(f"size: the head {self.name!r} gives 32 … {h} pixels, not {size}")
        s = size / h
        new_w = round(w * s)
        images = {
            p: resize(img, (size, new_w), anti_aliasing=True).astype(np.float32)
            for p, img in self.images.items()
        }
        points = {p: (pt * s).astype(np.float32) for p, pt in self.points.items()}
        anchors = np.clip(self.anchors * s, 0, [new_w - 1, size - 1]).astype(np.float32)
        samples = {
            p: [(to_uint8(resize(img / 255.0, (size, new_w), anti_aliasing=True)), pt * np.float32(s))
                for img, pt in items]
            for p, items in self.samples.items()
        }  # fmt: skip
        idle = self.idle.resized(s) if self.idle is not None else None
        footage = self.footage.resized(s) if self.footage is not None else None
        return dataclasses.replace(
            self, images=images, points=points, anchors=anchors, samples=samples, idle=idle, footage=footage
        )

    def mouth_mask(
        self, *, grow: float | None = None, feather: float | None = None, jaw: bool = True,
        outline: bool = True,
    ) -> np.ndarray:  # fmt: skip
        """(H, W) float32 weights in [0, 1]: where a frame of a ``continuous`` face shows the chosen
        sample (1) rather than the silence image (0).

        The region is the convex hull of the lip and chin points of every viseme and sample (so
        every opening of the mouth and drop of the jaw lies inside it), grown by `grow` pixels at
        full weight, then fading to 0 over `feather` more with a smoothstep (defaults:
        `MASK_GROW` and `MASK_FEATHER`, scaled to the head's height), half as far sideways: the
        seam runs over skin and neck, which look alike in every sample, and not along the jaw
        line.

        With `outline`, the mask then leaves out where the samples' outline moves
        (`outline_motion`): the neck's sides, the collar and the background beside them sit a
        little differently in every sample (the body turns under the stabilised face), so shown
        from the sample they jumped at every change of sample. The lips and chin stay inside, and
        only the part of the region joined to them is kept.
        """
        from scipy import ndimage

        h, w = self.size
        grow = MASK_GROW * h / 256.0 if grow is None else float(grow)
        feather = MASK_FEATHER * h / 256.0 if feather is None else float(feather)
        pts = [self.stack_points().reshape(-1, 2)]
        pts += [np.asarray(p, np.float64) for items in self.samples.values() for _, p in items]
        pts = np.concatenate(pts).astype(np.float64)
        # the lips and chin of every viseme and sample, and the pixels they round to
        mouth = ndimage.binary_dilation(_hull(pts, (h, w)))
        if jaw and len(self.anchors) >= 8:
            # the jaw line, from the chin's corners up to below the cheekbones, moves with the jaw:
            # it comes from the sample too, the region reaching out beside the outer eye corners
            # (the first and fourth anchors) at the height of the mouth's corners
            eyes = np.asarray(self.anchors[[0, 3]], np.float64)
            span = eyes[1, 0] - eyes[0, 0]
            corners = self.stack_points()[:, [2, 3]].reshape(-1, 2)
            level = float(corners[:, 1].min())
            pts = np.concatenate([pts, [[eyes[0, 0] - JAW_REACH * span, level],
                                        [eyes[1, 0] + JAW_REACH * span, level]]])  # fmt: skip
        hull = _hull(pts, (h, w))
        # sideways the region grows half as far: the jaw line by the cheeks lies close beside the
        # chin's corners, and it must come from one image, the silence image
        outside = ndimage.distance_transform_edt(~hull, sampling=(1.0, 2.0))
        x = np.clip((outside - grow) / max(feather, 1e-6), 0.0, 1.0)
        weight = 1.0 - _smoothstep(x)
        if outline:
            weight = self._without_outline(weight, mouth)
        return weight.astype(np.float32)

    def outline_motion(self) -> np.ndarray:
        """(H, W) float32 in [0, 1]: how often the samples' outline moves past each pixel, the
        share of the samples (`stack_samples`) that disagree with the silence image on being
        skin there, blurred by `OUTLINE_BLUR` px. Skin is told by warmth, (R + G) / 2 − B: the
        lips, skin and beard are warm, a blue or grey background and a dark collar are not (a
        background as warm as skin shows no outline here, and then nothing is left out)."""
        from scipy import ndimage

        cached = self.__dict__.get("_outline")
        if cached is None:
            images, _, _ = self.stack_samples()
            silence = _skin(to_uint8(self.images[_phones.SILENCE]))
            total = np.zeros(self.size, np.float64)
            for img in images:
                total += np.abs(_skin(img) - silence)
            sigma = OUTLINE_BLUR * self.size[0] / 256.0
            cached = ndimage.gaussian_filter(total / len(images), sigma).astype(np.float32)
            object.__setattr__(self, "_outline", cached)
        return cached

    def _without_outline(self, weight: np.ndarray, mouth: np.ndarray) -> np.ndarray:
        """`weight` without the moving outline (`mouth_mask`); `mouth` (H, W) bool holds the lips
        and chin, which stay at full weight: the cut fades in over `OUTLINE_FADE` px outside
        them, and each cut edge fades over as much."""
        from scipy import ndimage

        fade = OUTLINE_FADE * self.size[0] / 256.0
        beyond = ndimage.distance_transform_edt(~mouth)  # 0 on the lips and chin
        # the cut reaches `OUTLINE_FADE` px further in, so that its seam runs over the neck, which
        # is skin in both, rather than along an outline that only one of them shows there
        size = 2 * round(fade) + 1
        motion = ndimage.maximum_filter(self.outline_motion(), size=size)
        keep = np.maximum(1.0 - motion / OUTLINE_SHARE, 1.0 - beyond / fade).clip(0, 1)
        # only the part joined to the mouth: what lies beyond the outline (the collar, the
        # background) would otherwise still come from the sample, an island by the seam
        parts, _ = ndimage.label((weight > 0.02) & (keep > 0.5))
        joined = np.isin(parts, np.unique(parts[mouth & (parts > 0)])) & (parts > 0)
        x = np.clip(ndimage.distance_transform_edt(joined) / fade, 0.0, 1.0)
        return np.minimum(weight, np.where(mouth, 1.0, _smoothstep(x))) * keep

    def stack_points(self) -> np.ndarray:
        """Points (40, 22, 2) of every viseme in `VISEMES` order, borrowed ones filled in."""
        return np.stack([self.shape(p) for p in _phones.VISEMES])

    def stack(self) -> tuple[np.ndarray, np.ndarray]:
        """Images (40, H, W, 3) and points (40, 22, 2) of every viseme in `VISEMES` order,
        borrowed images filled in: the arrays the renderer indexes by viseme."""
        return np.stack([self.image(p) for p in _phones.VISEMES]), self.stack_points()

    def stack_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every sample of every viseme with its own image: uint8 images (S, H, W, 3), points
        (S, 22, 2) and the viseme row (index into `VISEMES`) of each (S,). The first S₀ = the number
        of own visemes are the viseme images themselves, in `VISEMES` order; the rest follow by
        phone. Borrowed visemes have no samples of their own (see `sample_rows`)."""
        images, points, rows = [], [], []
        for phone in self.phones:
            images.append(to_uint8(self.images[phone]))
            points.append(self.points[phone])
            rows.append(_phones.VISEME_INDEX[phone])
        for phone in self.phones:
            for img, pt in self.samples.get(phone, []):
                images.append(img)
                points.append(pt)
                rows.append(_phones.VISEME_INDEX[phone])
        return np.stack(images), np.stack(points).astype(np.float32), np.asarray(rows, np.int32)

    def sample_rows(self) -> list[np.ndarray]:
        """For every viseme in `VISEMES` order, the indices (into `stack_samples`) of the samples
        that show it: its own, or those of the viseme it borrows."""
        _, _, rows = self.stack_samples_index()
        return [np.flatnonzero(rows == _phones.VISEME_INDEX[self.viseme_for(p)]) for p in _phones.VISEMES]

    def sample_appearance(self) -> np.ndarray:
        """(S, S) how different the samples of `stack_samples` look: the mean squared difference
        (0–255) of their mouth regions (the box of all their points plus 8 px, at half
        resolution), both warped onto the samples' mean shape, so that what is compared is what a
        warp cannot change (teeth, tongue, shading). Cached in the head folder by `save`."""
        cached = self.__dict__.get("_appearance")
        if cached is None:
            images, points, _ = self.stack_samples()
            cached = sample_appearance(images, points, self.anchors)
            object.__setattr__(self, "_appearance", cached)
        return cached

    def stack_samples_index(self) -> tuple[int, int, np.ndarray]:
        """(number of samples, number of own visemes, viseme row of each sample) without stacking
        the images."""
        rows = [_phones.VISEME_INDEX[p] for p in self.phones]
        rows += [_phones.VISEME_INDEX[p] for p in self.phones for _ in self.samples.get(p, [])]
        return len(rows), len(self.phones), np.asarray(rows, np.int32)

    # ------------------------------------------------------------------------------ IO

    @classmethod
    def load(cls, path: str | Path, *, fitted: bool = True, footage: bool = True) -> Head:
        """Load and validate a head folder (see `jaxtalk.head`).

        With `fitted=False` its ``coarticulation.npz`` is not read: what refitting a head needs,
        since a rebuilt head's parameter file belongs to its old shape model and is refused. With
        `footage=False` its ``footage.npz`` is not read (what keeping the footage again needs).
        """
        fields, points_path, cached = _folder.read(path, fitted=fitted, footage=footage)
        head = cls(**fields)
        head.validate(points_path)
        folder, params = head.path, head.fitted
        if cached is not None:
            n = head.stack_samples_index()[0]
            if cached.shape != (n, n) or not np.all(np.isfinite(cached)):
                raise HeadError(f"{folder / APPEARANCE}: expected finite ({n}, {n}) distances of the samples")
            object.__setattr__(head, "_appearance", cached)
        if params is not None:
            try:
                params.for_shape_model(head.shape_model, head.size, where=str(folder / PARAMS))
            except ValueError as err:
                raise HeadError(str(err)) from None
        return head

    def validate(self, where: Path | str = "head") -> None:
        """Check sizes, points inside the images, no coincident points, every phone covered."""
        if not self.images:
            raise HeadError(f"{where}: no visemes")
        h, w = self.size
        # the anchors first: the distances below take them in, and a huge one would overflow there
        if self.anchors.size and not np.all(np.isfinite(self.anchors)):
            raise HeadError(f"{where}: anchors are not finite numbers")
        if self.anchors.size and (
            self.anchors.min() < 0 or self.anchors[:, 0].max() > w - 1 or self.anchors[:, 1].max() > h - 1
        ):
            raise HeadError(f"{where}: anchors outside the {w}×{h} images")
        shapes = [(phone, p) for phone, p in self.points.items()]
        shapes += [(f"{phone} sample {k + 1}", pt) for phone, items in self.samples.items()
                   for k, (_, pt) in enumerate(items)]  # fmt: skip
        for phone, p in shapes:
            if not np.all(np.isfinite(p)):
                raise HeadError(f"{where}: {phone} has non-finite points")
            if p.min() < 0 or p[:, 0].max() > w - 1 or p[:, 1].max() > h - 1:
                raise HeadError(f"{where}: {phone} has points outside its {w}×{h} image")
            allp = np.concatenate([p, self.anchors]) if len(self.anchors) else p
            d = np.sqrt(((allp[:, None] - allp[None]) ** 2).sum(-1)) + np.eye(len(allp)) * 1e9
            i, j = np.unravel_index(np.argmin(d), d.shape)
            if d[i, j] < MIN_SEPARATION:
                names = [*self.point_names, *[f"anchor {k}" for k in range(len(self.anchors))]]
                raise HeadError(f"{where}: {phone} has coincident points {names[i]} and {names[j]}")
        for phone in _phones.VISEMES:
            try:
                _phones.borrow(phone, self.images)
            except ValueError:
                raise HeadError(
                    f"{where}: no viseme covers {phone} "
                    f"(neither it nor its class {_phones.CLASS_OF[phone]!r})"
                ) from None

    def save(self, path: str | Path) -> None:
        """Write the head folder format (see `jaxtalk.head`); the folder is created."""
        _folder.write(self, path)


def _hull(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the convex hull of `points` (n, 2)."""
    from scipy.spatial import ConvexHull
    from skimage.draw import polygon

    corners = points[ConvexHull(points).vertices]
    inside = np.zeros(shape, bool)
    inside[polygon(corners[:, 1], corners[:, 0], shape)] = True
    return inside


def _skin(image: np.ndarray) -> np.ndarray:
    """(H, W) in [0, 1]: how skin-like each pixel of a uint8 image is, by its warmth."""
    rgb = image.astype(np.float32)
    warmth = (rgb[..., 0] + rgb[..., 1]) / 2.0 - rgb[..., 2]
    return _smoothstep(np.clip((warmth - 10.0) / 25.0, 0.0, 1.0))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """3x² − 2x³ of `x` in [0, 1]: 0 to 1 with zero slope at both ends."""
    return x * x * (3.0 - 2.0 * x)


def default_head_path() -> Path:
    """The head shipped with jaxtalk (built from GRID speaker s1)."""
    return Path(__file__).parents[1] / "data" / "heads" / "grid-s1"


def load_default(*, fitted: bool = True) -> Head:
    """The shipped head (`Head.load` of `default_head_path`)."""
    return Head.load(default_head_path(), fitted=fitted)
