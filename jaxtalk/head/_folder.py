"""The head folder format (described in `jaxtalk.head`): its files, read and checked one by one
(`read`), and written (`write`). A `HeadError` names the file that is wrong."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from jaxtalk import living as _living
from jaxtalk import phones as _phones
from jaxtalk.coarticulation import FittedParams
from jaxtalk.head import _footage

MANIFEST = "head.toml"
POINTS = "points.json"
PARAMS = "coarticulation.npz"
SAMPLES = "samples.json"
SAMPLES_FORMAT = 1
APPEARANCE = "samples-appearance.npy"
#: How a head's samples mode composes a frame (``face`` in the manifest): "whole" shows each
#: chosen sample's whole face; "continuous" takes the mouth, jaw and chin from the sample and the
#: rest of the face from the silence image, one still source (`jaxtalk.head.Head.mouth_mask`).
FACES = ("whole", "continuous")
#: Feature points closer than this (px) count as coincident.
MIN_SEPARATION = 0.5


class HeadError(ValueError):
    """A head folder that fails validation; the message names the file."""


def to_uint8(image: np.ndarray) -> np.ndarray:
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
            img = to_uint8(_read_image(file, size, f"image of {phone} sample {k}"))
            out.setdefault(phone, []).append((np.ascontiguousarray(img), pts))
    return out


def read(
    path: str | Path, *, fitted: bool = True, footage: bool = True
) -> tuple[dict, Path, np.ndarray | None]:
    """A head folder's contents, checked file by file: the `Head`'s fields, the points file (where
    the head's own checks say what is wrong) and the cached sample distances (None without them).
    `fitted`, `footage`: read ``coarticulation.npz`` and ``footage.npz`` too."""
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
    face = manifest.get("face", "whole")
    if face not in FACES:
        raise HeadError(f"{manifest_path}: face must be one of {', '.join(FACES)}, got {face!r}")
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
        images[phone] = (img.astype(np.float32) / 255.0) if img.dtype == np.uint8 else img.astype(np.float32)
        pts[phone] = arr
    samples = _load_samples(folder, names, (height, width), images) if (folder / SAMPLES).is_file() else {}
    idle = None
    if (folder / _living.IDLE).is_file():
        try:
            idle = _living.load(folder / _living.IDLE, (height, width))
        except ValueError as err:
            raise HeadError(str(err)) from None
        if idle.posture is not None and idle.posture.shape[1] != len(names):
            raise HeadError(
                f"{folder / _living.IDLE}: posture_offsets: offsets of {idle.posture.shape[1]} points, "
                f"the head has {len(names)}"
            )
    kept = None
    if footage and (folder / _footage.FOOTAGE).is_file():
        try:
            kept = _footage.load(folder / _footage.FOOTAGE, len(names))
        except ValueError as err:
            raise HeadError(str(err)) from None
    params = None
    if fitted and (folder / PARAMS).is_file():
        try:
            params = FittedParams.load(folder / PARAMS)
        except ValueError as err:
            raise HeadError(str(err)) from None
    cached = np.load(folder / APPEARANCE) if samples and (folder / APPEARANCE).is_file() else None
    fields = dict(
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
        face=str(face),
        footage=kept,
    )
    return fields, points_path, cached


def write(head, path: str | Path) -> None:
    """Write `head` (a `Head`) in the folder format (see `jaxtalk.head`); the folder is created."""
    import imageio.v3 as iio

    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    h, w = head.size

    def q(s: str) -> str:
        return json.dumps(s, ensure_ascii=False)

    anchors = ",\n  ".join(f"[{x:.2f}, {y:.2f}]" for x, y in np.asarray(head.anchors, np.float64))
    manifest = "\n".join(
        [
            f"name = {q(head.name)}",
            f"source = {q(head.source)}",
            f"licence = {q(head.licence)}",
            f"attribution = {q(head.attribution)}",
            f"image_size = [{w}, {h}]",
            "point_names = [" + ", ".join(q(n) for n in head.point_names) + "]",
            f"anchors = [\n  {anchors},\n]",
            *([f"face = {q(head.face)}"] if head.face != "whole" else []),
            "",
        ]
    )
    (folder / MANIFEST).write_text(manifest, encoding="utf-8")
    visemes = {p: np.round(np.asarray(head.points[p], np.float64), 2).tolist() for p in head.phones}
    (folder / POINTS).write_text(
        json.dumps({"point_names": list(head.point_names), "visemes": visemes}, indent=1) + "\n",
        encoding="utf-8",
    )
    for p in head.phones:
        img = np.clip(np.asarray(head.images[p]) * 255 + 0.5, 0, 255).astype(np.uint8)
        iio.imwrite(folder / f"{p}.png", img)
    if head.samples:
        (folder / "samples").mkdir(exist_ok=True)
        listing = {}
        for p in head.phones:
            entries = []
            for k, (img, pt) in enumerate(head.samples.get(p, []), start=1):
                # losslessly: the frames have been compressed once already, by the recording, and a
                # second lossy step (JPEG, even at quality 95) is what most gives the mouth away
                name = f"samples/{p}-{k}.webp"
                iio.imwrite(folder / name, np.asarray(img, np.uint8), extension=".webp", lossless=True)
                entries.append({"image": name, "points": np.round(np.asarray(pt, np.float64), 2).tolist()})
            if entries:
                listing[p] = entries
        (folder / SAMPLES).write_text(
            json.dumps({"format": SAMPLES_FORMAT, "samples": listing}, indent=1) + "\n", encoding="utf-8"
        )
        np.save(folder / APPEARANCE, head.sample_appearance().astype(np.float32))
    if head.fitted is not None:
        head.fitted.save(folder / PARAMS)
    if head.idle is not None:
        head.idle.save(folder / _living.IDLE)
    if head.footage is not None:
        head.footage.save(folder / _footage.FOOTAGE)
