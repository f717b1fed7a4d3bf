"""A talking head: one image per viseme, its 22 feature points, fixed anchors, and the shape model.

**The head format** is a folder:

- ``head.toml`` — the manifest: ``name``, ``source``, ``licence``, ``attribution``,
  ``image_size = [width, height]``, ``point_names`` (the 22 MPEG-4 FDP ids, in order, see
  `jaxtalk.features`), and ``anchors = [[x, y], …]``: points that stay fixed while speaking (eye
  corners, nose, image border).
- ``<PHONE>.png`` — one RGB image per viseme, named by ARPAbet phone (``AA.png`` … ``Z.png``)
  plus ``SIL.png`` for silence. A head may lack some phones: they borrow from their viseme class
  (`jaxtalk.phones.borrow`), but every phone must be covered.
- ``points.json`` — ``{"point_names": [...], "visemes": {"AA": [[x, y], …22], …}}``: the feature
  points of each image, (x, y) pixel coordinates (x = column, y = row).
- ``coarticulation.npz`` (optional) — coarticulation parameters fitted to this head's lip tracks
  (`jaxtalk.coarticulation.FittedParams`, written by ``python -m fitting``); the renderer uses them
  unless told otherwise.
- ``samples.json`` and ``samples/`` (optional) — more real frames of each phone, for the
  renderer's ``samples`` mode (unit selection): ``{"format": 1, "samples": {"AA": [{"image":
  "samples/AA-1.jpg", "points": [[x, y], …22]}, …], …}}``. A phone's viseme image (``AA.png``) is
  always its sample 0; ``samples.json`` lists the others, of phones that have their own image, each
  an RGB image of the head's size (JPEG or PNG) with its 22 points. A head without the file has one
  sample per viseme. ``samples-appearance.npy`` (optional, written with them) caches
  `Head.sample_appearance`, which the renderer's unit selection reads.
- ``idle.npz`` (optional) — the speaker's blinks and head motion, measured on the recordings the
  head was built from (`jaxtalk.idle`, written by ``python -m jaxtalk.capture idle`` and
  ``capture build``); without it the head neither blinks nor moves.

`Head.load` validates everything and fails with a `HeadError` naming the file. The PCA shape
model (paper §5) is fitted on load from the visemes' points.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np

from jaxtalk import _font, features
from jaxtalk import idle as _idle
from jaxtalk import phones as _phones
from jaxtalk.coarticulation import FittedParams
from jaxtalk.shape import ShapeModel

MANIFEST = "head.toml"
POINTS = "points.json"
PARAMS = "coarticulation.npz"
SAMPLES = "samples.json"
SAMPLES_FORMAT = 1
APPEARANCE = "samples-appearance.npy"
#: Feature points closer than this (px) count as coincident.
MIN_SEPARATION = 0.5


class HeadError(ValueError):
    """A head folder that fails validation; the message names the file."""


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
    - `idle`: the speaker's blinks and head motion (`jaxtalk.idle.Idle`), or None.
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
    idle: _idle.Idle | None = None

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
            p: [(_to_uint8(resize(img / 255.0, (size, new_w), anti_aliasing=True)), pt * np.float32(s))
                for img, pt in items]
            for p, items in self.samples.items()
        }  # fmt: skip
        idle = self.idle.resized(s) if self.idle is not None else None
        return dataclasses.replace(
            self, images=images, points=points, anchors=anchors, samples=samples, idle=idle
        )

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
            images.append(_to_uint8(self.images[phone]))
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
    def load(cls, path: str | Path, *, fitted: bool = True) -> Head:
        """Load and validate a head folder (see the module docstring).

        With `fitted=False` its ``coarticulation.npz`` is not read: what refitting a head needs,
        since a rebuilt head's parameter file belongs to its old shape model and is refused.
        """

        folder = Path(path)
        if not folder.is_dir():
            what = "a file, not a folder" if folder.exists() else "no such directory"
            raise HeadError(f"{folder}: not a head folder ({what})")
        manifest_path = folder / MANIFEST
        if not manifest_path.is_file():
            raise HeadError(f"{manifest_path}: missing manifest")
        try:
            manifest = tomllib.loads(manifest_path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise HeadError(f"{manifest_path}: not valid TOML ({err})") from None
        for key in ("name", "image_size", "point_names", "anchors"):
            if key not in manifest:
                raise HeadError(f"{manifest_path}: missing key {key!r}")
        names = tuple(str(n) for n in manifest["point_names"])
        if len(names) < 3 or len(set(names)) != len(names):
            raise HeadError(f"{manifest_path}: point_names must be at least 3 distinct names, got {names}")
        try:
            width, height = (int(v) for v in manifest["image_size"])
            anchors = np.asarray(manifest["anchors"], dtype=np.float32).reshape(-1, 2)
            if not (1 <= width <= 100_000 and 1 <= height <= 100_000):
                raise ValueError("image_size out of range")
        except (TypeError, ValueError, OverflowError):
            raise HeadError(
                f"{manifest_path}: image_size must be [width, height] and anchors [[x, y], …]"
            ) from None
        points_path = folder / POINTS
        if not points_path.is_file():
            raise HeadError(f"{points_path}: missing points file")
        try:
            data = json.loads(points_path.read_text(encoding="utf-8"))
            raw = data["visemes"]
        except (ValueError, KeyError, TypeError) as err:
            raise HeadError(f"{points_path}: not a points file ({type(err).__name__}: {err})") from None
        if not isinstance(raw, dict):
            raise HeadError(f"{points_path}: not a points file (visemes must map each phone to its points)")
        images: dict[str, np.ndarray] = {}
        pts: dict[str, np.ndarray] = {}
        for phone, p in raw.items():
            if phone not in _phones.VISEME_INDEX:
                raise HeadError(f"{points_path}: unknown phone {phone!r}; expected ARPAbet phones or SIL")
            try:
                arr = np.asarray(p, dtype=np.float32)
            except (ValueError, TypeError, OverflowError):
                raise HeadError(f"{points_path}: {phone} has points that are not [x, y] numbers") from None
            if arr.shape != (len(names), 2):
                raise HeadError(
                    f"{points_path}: {phone} has points of shape {arr.shape}, expected ({len(names)}, 2)"
                )
            img = _read_image(folder / f"{phone}.png", (height, width), f"image for viseme {phone}")
            images[phone] = (
                (img.astype(np.float32) / 255.0) if img.dtype == np.uint8 else img.astype(np.float32)
            )
            pts[phone] = arr
        samples = (
            _load_samples(folder, names, (height, width), images) if (folder / SAMPLES).is_file() else {}
        )
        idle = None
        if (folder / _idle.IDLE).is_file():
            try:
                idle = _idle.load(folder / _idle.IDLE, (height, width))
            except ValueError as err:
                raise HeadError(str(err)) from None
        params = None
        if fitted and (folder / PARAMS).is_file():
            try:
                params = FittedParams.load(folder / PARAMS)
            except ValueError as err:
                raise HeadError(str(err)) from None
        head = cls(
            name=str(manifest["name"]),
            images=images,
            points=pts,
            anchors=anchors,
            point_names=names,
            source=str(manifest.get("source", "")),
            licence=str(manifest.get("licence", "")),
            attribution=str(manifest.get("attribution", "")),
            path=folder,
            fitted=params,
            samples=samples,
            idle=idle,
        )
        head.validate(points_path)
        if samples and (folder / APPEARANCE).is_file():
            cached = np.load(folder / APPEARANCE)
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
        """Write the head folder format (see the module docstring); the folder is created."""
        import imageio.v3 as iio

        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        h, w = self.size

        def q(s: str) -> str:
            return json.dumps(s, ensure_ascii=False)

        anchors = ",\n  ".join(f"[{x:.2f}, {y:.2f}]" for x, y in np.asarray(self.anchors, np.float64))
        manifest = "\n".join(
            [
                f"name = {q(self.name)}",
                f"source = {q(self.source)}",
                f"licence = {q(self.licence)}",
                f"attribution = {q(self.attribution)}",
                f"image_size = [{w}, {h}]",
                "point_names = [" + ", ".join(q(n) for n in self.point_names) + "]",
                f"anchors = [\n  {anchors},\n]",
                "",
            ]
        )
        (folder / MANIFEST).write_text(manifest, encoding="utf-8")
        visemes = {p: np.round(np.asarray(self.points[p], np.float64), 2).tolist() for p in self.phones}
        (folder / POINTS).write_text(
            json.dumps({"point_names": list(self.point_names), "visemes": visemes}, indent=1) + "\n",
            encoding="utf-8",
        )
        for p in self.phones:
            img = np.clip(np.asarray(self.images[p]) * 255 + 0.5, 0, 255).astype(np.uint8)
            iio.imwrite(folder / f"{p}.png", img)
        if self.samples:
            (folder / "samples").mkdir(exist_ok=True)
            listing = {}
            for p in self.phones:
                entries = []
                for k, (img, pt) in enumerate(self.samples.get(p, []), start=1):
                    name = f"samples/{p}-{k}.jpg"
                    iio.imwrite(folder / name, np.asarray(img, np.uint8), quality=95, subsampling=0)
                    entries.append(
                        {"image": name, "points": np.round(np.asarray(pt, np.float64), 2).tolist()}
                    )
                if entries:
                    listing[p] = entries
            (folder / SAMPLES).write_text(
                json.dumps({"format": SAMPLES_FORMAT, "samples": listing}, indent=1) + "\n", encoding="utf-8"
            )
            np.save(folder / APPEARANCE, self.sample_appearance().astype(np.float32))
        if self.fitted is not None:
            self.fitted.save(folder / PARAMS)
        if self.idle is not None:
            self.idle.save(folder / _idle.IDLE)


def sample_appearance(images: np.ndarray, points: np.ndarray, anchors=None, *, margin: int = 8,
                      chunk: int = 32) -> np.ndarray:  # fmt: skip
    """(S, S) mean squared differences (0–255) of uint8 images (S, H, W, 3) in the box around
    their points (S, n, 2) plus `margin` pixels, at half resolution, every image first warped
    from its points onto their mean (with the fixed `anchors`)."""
    from jaxtalk import warp

    pts = np.asarray(points, np.float64)
    h, w = images.shape[1:3]
    mean = pts.mean(axis=0)
    lo = np.clip(np.floor(mean.min(axis=0) - margin).astype(int), 0, None)
    hi = np.minimum(np.ceil(mean.max(axis=0) + margin).astype(int), [w, h])
    boxes = []
    for a in range(0, len(images), chunk):
        take = np.arange(a, a + chunk).clip(max=len(images) - 1)  # one batch size: one compile
        part = np.asarray(images[take], np.float32) / 255.0
        src = pts[take].astype(np.float32)
        dst = np.broadcast_to(mean.astype(np.float32), src.shape)
        out = np.asarray(warp.warp_batch(part, src, dst, anchors=anchors))[: len(images) - a]
        boxes.append(255.0 * out[:, lo[1] : hi[1], lo[0] : hi[0]].astype(np.float64))
    box = np.concatenate(boxes)
    rows, cols = box.shape[1] // 2 * 2, box.shape[2] // 2 * 2
    half = box[:, :rows, :cols].reshape(len(box), rows // 2, 2, cols // 2, 2, 3).mean(axis=(2, 4))
    flat = half.reshape(len(box), -1)
    sq = (flat**2).sum(axis=1)
    return np.maximum(sq[:, None] + sq[None, :] - 2.0 * flat @ flat.T, 0.0) / flat.shape[1]


def _to_uint8(image: np.ndarray) -> np.ndarray:
    """A [0, 1] float image as uint8, rounded (uint8 images as they are)."""
    if image.dtype == np.uint8:
        return image
    return np.clip(np.round(np.asarray(image) * 255.0), 0, 255).astype(np.uint8)


def _read_image(path: Path, size: tuple[int, int], what: str) -> np.ndarray:
    """The RGB image at `path`, of (height, width) `size`; a `HeadError` names the file."""
    import imageio.v3 as iio

    if not path.is_file():
        raise HeadError(f"{path}: missing {what}")
    try:
        img = iio.imread(path)
    except Exception as err:
        raise HeadError(f"{path}: unreadable image ({err})") from None
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    if img.shape[:2] != size:
        raise HeadError(
            f"{path}: size {img.shape[1]}×{img.shape[0]}, expected {size[1]}×{size[0]} (image_size)"
        )
    return img


def _load_samples(folder: Path, names, size: tuple[int, int], images: dict) -> dict:
    """The samples of ``samples.json`` (see the module docstring); a `HeadError` names the file."""

    path = folder / SAMPLES
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        listing = data["samples"]
        version = int(data.get("format", 0))
    except (ValueError, KeyError, TypeError) as err:
        raise HeadError(f"{path}: not a samples file ({type(err).__name__}: {err})") from None
    if version != SAMPLES_FORMAT:
        raise HeadError(f"{path}: format {version}, expected {SAMPLES_FORMAT}")
    if not isinstance(listing, dict):
        raise HeadError(f"{path}: 'samples' must map phones to lists of samples")
    out: dict[str, list] = {}
    for phone, entries in listing.items():
        if phone not in images:
            raise HeadError(f"{path}: samples for {phone!r}, which has no viseme image of its own")
        if not isinstance(entries, list):
            raise HeadError(f"{path}: {phone}: expected a list of samples")
        for k, entry in enumerate(entries, start=1):
            where = f"{path}: {phone} sample {k}"
            try:
                pts = np.asarray(entry["points"], np.float32)
                file = folder / str(entry["image"])
            except (KeyError, TypeError, ValueError):
                raise HeadError(f"{where}: expected {{'image': …, 'points': [[x, y], …]}}") from None
            if pts.shape != (len(names), 2):
                raise HeadError(f"{where}: points of shape {pts.shape}, expected ({len(names)}, 2)")
            img = _to_uint8(_read_image(file, size, f"image of {phone} sample {k}"))
            out.setdefault(phone, []).append((np.ascontiguousarray(img), pts))
    return out


def default_head_path() -> Path:
    """The head shipped with jaxtalk (built from GRID speaker s1)."""
    return Path(__file__).parent / "data" / "heads" / "grid-s1"


def load_default(*, fitted: bool = True) -> Head:
    """The shipped head (`Head.load` of `default_head_path`)."""
    return Head.load(default_head_path(), fitted=fitted)


def contact_sheet(head: Head, *, columns: int = 8, scale: float = 1.0) -> np.ndarray:
    """Every viseme of `head` with its points drawn and its phone written, as one RGB uint8 image."""
    from skimage import draw

    h, w = head.size
    th, tw = int(h * scale), int(w * scale)
    label_h = 18
    rows = int(np.ceil(len(_phones.VISEMES) / columns))
    sheet = np.full((rows * (th + label_h), columns * tw, 3), 255, np.uint8)
    from skimage.transform import resize

    for k, phone in enumerate(_phones.VISEMES):
        r, c = divmod(k, columns)
        own = phone in head.images
        img = resize(head.image(phone), (th, tw), anti_aliasing=True) if scale != 1 else head.image(phone)
        tile = (np.clip(img, 0, 1) * 255).astype(np.uint8).copy()
        for x, y in head.shape(phone) * scale:
            rr, cc = draw.disk((y, x), max(1.5, 2 * scale), shape=tile.shape[:2])
            tile[rr, cc] = (255, 220, 0)
        for x, y in head.anchors * scale:
            rr, cc = draw.disk((y, x), max(1.5, 2 * scale), shape=tile.shape[:2])
            tile[rr, cc] = (0, 200, 255)
        y0, x0 = r * (th + label_h), c * tw
        sheet[y0 + label_h : y0 + label_h + th, x0 : x0 + tw] = tile
        text = phone if own else f"{phone}<{head.viseme_for(phone)}"
        _font.draw_text(sheet, text, x0 + 3, y0 + 3, (0, 0, 0) if own else (150, 150, 150))
    return sheet


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxtalk.head show PATH --out sheet.png``: a contact sheet of a head's visemes."""
    import sys

    from jaxtalk import _cli, _io

    parser = _cli.Parser(prog="python -m jaxtalk.head", description=main.__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="draw the visemes of a head with their points, labelled")
    show.add_argument("path", nargs="?", default=None, help="head folder (default: the shipped head)")
    show.add_argument("--out", "-o", required=True, help="PNG to write")
    show.add_argument("--scale", type=float, default=0.5, help="size of each tile relative to the head")
    show.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = parser.parse_args(argv)
    if not args.out.lower().endswith(".png"):
        parser.error(f"--out: expected a .png file name, got {args.out!r}")
    try:
        head = Head.load(args.path) if args.path else load_default()
        _io.write_png(args.out, contact_sheet(head, scale=args.scale), overwrite=args.force)
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {len(head.phones)} visemes of {head.name!r} ({head.size[1]}×{head.size[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
