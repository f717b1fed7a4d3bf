"""Build a head and lip tracks from ordinary video of a person speaking, with transcripts.

For every video: read the frames and the audio, force-align the transcript (pocketsphinx, phones
with times), track the face in every frame (dlib), stabilise (a smoothed similarity onto a
reference layout) and express the 22 points in the crop.

**Choosing the viseme frames.** Every occurrence of a phone contributes one frame: the frame
nearest its acoustic centre, except for the phones whose articulation has an apex the centre can
miss at 25 fps (phones last 2–3 frames): bilabials take the most closed frame within the phone,
open vowels the most open, rounded vowels the narrowest mouth, spread vowels the widest. Frames
where the eyes are closed (a blink: eye aspect ratio under 75 % of the clip's median) or less open
than usual (under `EYES_TYPICAL` of the corpus' median: lids half down, or a clip where the speaker
looks down) are never used, since the whole image is shown and the eyes would droop whenever such a
viseme is, nor are clips whose colour (white balance) differs from the corpus' usual one
(`consistent_colour`). Nor, where a phone has enough other occurrences, are frames in which the
head is turned or tilted away from its usual pose: the outline by the ears (`OUTLINE`) more than
`POSE_TYPICAL` pixels (RMS) from its corpus median, after stabilisation. Stabilising on the eyes
and nose cannot undo a turn of the head, so a viseme from such a frame moves the ears, hair and jaw
line, and the cross-dissolve between two visemes shows both outlines. What is left of the turn is
then warped away: each viseme image is warped so that its outline by the ears lands on the usual
one, its 22 points and the anchors kept in place (`pose_normalised_crop`). For each phone the
chosen frame is then the *medoid* of its occurrences' shapes: the smallest summed distance (over
the 22 points) to all the others, the most typical lip shape of that phone in the corpus. Silence
takes the medoid of the pause frames whose lips are closed (inner-lip gap under 5 % of mouth
width). Phones the corpus never says get no image: they borrow from their viseme class when the
head is used.

**One background.** Each viseme is a frame of its own sentence, so its hair, the background at its
edges and the shoulders sit a little differently in each, and every cross-dissolve between two
visemes made them flicker (most of the frame-to-frame change away from the mouth). So only the
face is taken from the viseme's own frame: the convex hull of dlib's jaw line and eyebrows, grown
by `FACE_MARGIN` pixels, and the neck below the jaw; the rest (hair, background, shoulders) is the
silence frame's, with a `FACE_FEATHER`-pixel soft edge in between (`face_mask`,
`shared_background`). The seam runs through the forehead below the hairline, the blue background
beside the cheeks and the collar beside the neck, where the frames agree; it never crosses the jaw
line, which moves with the mouth.

**Lip tracks** (the training data of `fitting`): one ``<id>.npz`` per video in the tracks folder,
with ``points`` (T, 22, 2) float32 crop coordinates (NaN where the face was lost), ``times`` (T,)
seconds of each frame, ``tracked`` (T,) bool, ``phones`` / ``phone_start`` / ``phone_end`` (the
forced alignment), ``words`` / ``word_start`` / ``word_end``, and ``size`` (the crop side); plus
``index.json`` listing them with the tracked fraction of each.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from jaxtalk import phones as _phones
from jaxtalk.capture import tracking
from jaxtalk.capture.clips import SEEK_BEFORE as SEEK_BEFORE
from jaxtalk.capture.clips import Clip as Clip
from jaxtalk.capture.clips import audio_stretch, video_audio
from jaxtalk.capture.clips import clip_audio as clip_audio
from jaxtalk.capture.clips import clip_frames as clip_frames
from jaxtalk.capture.clips import eye_aspect_ratio as eye_aspect_ratio
from jaxtalk.capture.clips import read_frames as read_frames
from jaxtalk.features import inner_gap_ratio, mouth_width
from jaxtalk.head import Head

#: dlib's landmarks whose convex hull is the face a viseme keeps from its own frame: the jaw line
#: (0–16) and the eyebrows (17–26).
FACE = np.arange(27)
#: How far the kept face reaches beyond that hull, and the width of the soft edge after it (pixels
#: of a 256² crop; scaled with the crop size).
FACE_MARGIN = 8.0
FACE_FEATHER = 10.0


@dataclasses.dataclass(frozen=True)
class Segment:
    """A stretch of a longer video that says one sentence (one-take capture,
    `jaxtalk.capture.script`): the builder takes it as a clip of its own.

    `start`, `end`: seconds in the video (the clip starts at the frame nearest `start`, and its
    audio with it); `name`: the clip's name (the tracks' file name).
    """

    path: Path
    transcript: str
    start: float
    end: float
    name: str


#: dlib's outline landmarks by the ears (0–2 and 14–16): the jaw's hinge, which opening the mouth
#: hardly moves, so that where they sit in the crop tells the head's pose (turn, tilt) apart from
#: the speech.
OUTLINE = (0, 1, 2, 14, 15, 16)

#: Frames over which `process_clip` smooths dlib's points (zero phase, `tracking.smooth_zero_phase`).
SMOOTHING = 3

#: Rounds of congealing of the first head's samples before they refine the lips (`build_head`'s
#: `refine`; `jaxtalk.capture.refine.Refiner.congeal`).
CONGEAL = 2

#: The default `lips` of `process_clip` and `build_head`: (redness, darkness) of `tracking.mouth_is_open`.
CAVITY = (tracking.CAVITY_REDNESS, tracking.CAVITY_DARKNESS)


def process_clip(
    path: Path | Segment,
    transcript: str,
    tracker: tracking.Tracker,
    reference,
    size: int,
    lips: tuple[float, float] | None = CAVITY,
) -> tuple[Clip, np.ndarray]:
    """Align, track and stabilise one video, or a `Segment` of one (`transcript` is then the
    segment's); the first clip fixes the `reference` layout.

    `lips`: the (redness, darkness) thresholds with which closed inner lips are found from the
    pixels (`tracking.refine_inner_lips`), or None to keep dlib's inner-lip landmarks as they are.
    """
    from jaxtalk.speech import forced, read_audio

    segment = path if isinstance(path, Segment) else None
    if segment is not None:
        path = Path(segment.path)
        _, fps = read_frames(path, 0, 1)
        first = round(segment.start * fps)
        frames, fps = read_frames(path, first, max(1, round((segment.end - segment.start) * fps)))
        audio, rate = video_audio(str(path), path.stat().st_mtime)
        piece = audio_stretch(audio, rate, first, len(frames), fps)
        utt = forced.align(piece, rate, segment.transcript, source=segment.name)
        name = segment.name
    else:
        first = 0
        frames, fps = read_frames(path)
        audio, rate = read_audio(path)
        utt = forced.align(audio, rate, transcript, source=path.name)
        name = path.stem
    landmarks, found = tracker.track(frames)
    if not found.any():
        raise ValueError(f"{path}: no face found in any of its {len(frames)} frames")
    if reference is None:
        first = int(np.flatnonzero(found)[0])
        reference = tracking.reference_layout(landmarks[first, list(tracking.RIGID)], size)
    mats = tracking.stabilising_transforms(landmarks, found, reference)
    pts = np.full((len(frames), 22, 2), np.nan)
    outline = np.full((len(frames), len(OUTLINE), 2), np.nan)
    raw = tracking.fdp_points(landmarks)
    raw = tracking.smooth_zero_phase(raw, found, SMOOTHING)
    crops = {}
    for i in np.flatnonzero(found):
        pts[i] = tracking.apply(mats[i], raw[i])
        outline[i] = tracking.apply(mats[i], landmarks[i, list(OUTLINE)])
        if lips is not None or tracker.refiner is not None:
            crops[i] = tracking.crop(frames[i], mats[i], size)
        if lips is not None:  # the inner lips from the pixels, where dlib's landmarks cannot close them
            pts[i] = tracking.refine_inner_lips(crops[i], pts[i], redness=lips[0], darkness=lips[1])
    refined = None
    if tracker.refiner is not None:  # then by analysis-by-synthesis, from there
        pts, refined = refine_points(pts, found, crops.__getitem__, tracker.refiner)
    times = np.arange(len(frames)) / fps
    ear = eye_aspect_ratio(landmarks)
    eyes_open = found & (ear >= 0.75 * np.nanmedian(ear[found]))
    colour = np.mean([f.reshape(-1, 3).mean(0) for f in frames[:: max(1, len(frames) // 8)]], axis=0)
    ear = np.where(found, ear, np.nan)
    clip = Clip(
        name,
        path,
        times,
        pts,
        found,
        eyes_open,
        ear,
        outline,
        colour,
        mats,
        utt.phones,
        utt.words,
        fps,
        landmarks,
        tracker.descriptor(frames[int(np.flatnonzero(found)[0])]),
        first,
        refined,
    )
    return clip, reference


def refine_points(points: np.ndarray, tracked: np.ndarray, crop_of, refiner):
    """A clip's lip points (T, 22, 2) refined by `refiner` (a `jaxtalk.capture.refine.Refiner`) on
    its tracked frames, whose stabilised crops `crop_of(i)` gives, their frame numbers telling it
    which are neighbours: the new points and the (T,) mask of the frames refined (the others keep
    their points)."""
    idx = np.flatnonzero(tracked)
    out, kept = points.copy(), np.zeros(len(points), bool)
    if idx.size:
        done = refiner.refine(np.stack([crop_of(i) for i in idx]), points[idx], frames=idx)
        out[idx], kept[idx] = done.points, done.ok
    return out, kept


def refine_clips(clips: list[Clip], refiner, size: int, *, progress: bool = False) -> list[Clip]:
    """Every clip with its lip points refined (`refine_points`), from its video read again."""
    out = []
    for k, c in enumerate(clips):
        frames = clip_frames(c)
        points, refined = refine_points(
            c.points, c.tracked, lambda i, f=frames, c=c: tracking.crop(f[i], c.matrices[i], size), refiner
        )
        out.append(dataclasses.replace(c, points=points, refined=refined))
        if progress:
            print(f"\rrefined {k + 1}/{len(clips)} {c.name}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return out


def refinement_report(clips: list[Clip]) -> dict:
    """The build report's ``refinement``: how many tracked frames were refined, and, per clip, the
    frames that kept dlib's points because the refinement could not fit them."""
    tracked = sum(int(c.tracked.sum()) for c in clips)
    refined = sum(int(c.refined.sum()) for c in clips if c.refined is not None)
    kept = {c.name: np.flatnonzero(c.tracked & ~c.refined).tolist() for c in clips if c.refined is not None}
    return {
        "tracked_frames": tracked,
        "refined_frames": refined,
        "refined_fraction": refined / tracked if tracked else 0.0,
        "kept_dlib": {name: frames for name, frames in kept.items() if frames},
    }


_APEX = {
    **{p: ("min", "gap") for p in ("B", "P", "M")},
    **{p: ("max", "gap") for p in ("AA", "AE", "AH", "AY", "AW")},
    **{p: ("min", "width") for p in ("UW", "OW", "UH", "OY", "W")},
    **{p: ("max", "width") for p in ("IY", "EY")},
}


def centre_frames(clip: Clip, *, apex: bool = False) -> list[tuple[str, int]]:
    """(phone, frame) for every phone: the tracked frame nearest its centre, or with `apex` the
    apex frame within the phone for the phones of `_APEX` (see the module docstring)."""
    out = []
    for p in clip.phones:
        i = round(p.centre * clip.fps)
        if apex and p.label in _APEX:
            lo = max(0, int(np.floor(p.start * clip.fps)))
            hi = min(len(clip.times), int(np.ceil(p.end * clip.fps)) + 1)
            span = [k for k in range(lo, hi) if clip.tracked[k]]
            if span:
                how, what = _APEX[p.label]
                pts = clip.points[span]
                value = inner_gap_ratio(pts) if what == "gap" else mouth_width(pts)
                i = span[int(np.argmin(value) if how == "min" else np.argmax(value))]
        if 0 <= i < len(clip.times) and clip.tracked[i]:
            out.append((p.label, i))
    return out


def consistent_colour(clips: list[Clip], tolerance: float = 25.0) -> np.ndarray:
    """Which clips share the corpus' usual colour: mean RGB within `tolerance` (0–255 units) of the
    median clip. Visemes from a session with another white balance would flash when shown."""
    colours = np.stack([c.colour for c in clips])
    dist = np.linalg.norm(colours - np.median(colours, axis=0), axis=1)
    return dist <= tolerance


#: A viseme frame's eyes are at least this open, as a fraction of the corpus' median eye aspect
#: ratio. The default head's visemes had four under 0.85 (EH 0.72, AW 0.77, AH 0.79, AO 0.82):
#: half-closed lids, shown whenever the viseme is.
EYES_TYPICAL = 0.9


#: A viseme frame's outline by the ears (`OUTLINE`) lies within this many pixels (RMS, in the
#: crop) of its corpus median, unless fewer than `POSE_CANDIDATES` of the phone's occurrences do
#: (then the `POSE_CANDIDATES` nearest the usual pose compete). On GRID s1 the deviation is mostly
#: a clip's (per-clip means 3–8 px, 1 px within a clip); the median frame is 5.2 px off, the 25th
#: percentile 3.8 px.
POSE_TYPICAL = 3.0
POSE_CANDIDATES = 5


def usual_outline(clips: list[Clip], usable: np.ndarray | None = None) -> np.ndarray | None:
    """The (6, 2) median of the `OUTLINE` points over the tracked frames of the `usable` clips
    (all by default): the head's usual pose. None where no frame is tracked."""
    usable = np.ones(len(clips), bool) if usable is None else usable
    pooled = [c.outline[c.tracked] for c, ok in zip(clips, usable, strict=True) if ok]
    pooled = [o for o in pooled if len(o)]
    return np.median(np.concatenate(pooled), axis=0) if pooled else None


def pose_deviation(
    clips: list[Clip], usable: np.ndarray | None = None, usual: np.ndarray | None = None
) -> list[np.ndarray]:
    """Per clip, (T,) RMS distance in pixels of each frame's `OUTLINE` points from the `usual`
    outline (default: `usual_outline` of the `usable` clips); NaN where the face was lost."""
    median = usual_outline(clips, usable) if usual is None else usual
    if median is None:
        return [np.full(len(c.times), np.nan) for c in clips]
    return [np.sqrt(((c.outline - median) ** 2).sum(-1).mean(-1)) for c in clips]


def pose_normalised_crop(
    frame: np.ndarray, matrix: np.ndarray, size: int, points, outline, usual, anchors
) -> np.ndarray:
    """The stabilised crop of `frame` (as `tracking.crop`), also warped so that its `outline`
    lands on the `usual` one while the 22 `points` and the `anchors` stay where they are.

    One resampling of the frame: the RBF warp's backward map (crop → crop, dense) is composed with
    the crop's own similarity before sampling. Removes what is left of a turned head by the ears,
    where a similarity from the eyes and nose cannot reach.
    """
    from skimage.transform import warp

    from jaxtalk.warp import sampling_map

    src = np.concatenate([points, outline]).astype(np.float32)
    dst = np.concatenate([points, usual]).astype(np.float32)
    xy = np.asarray(sampling_map((size, size), src, dst, anchors=anchors, grid=1), np.float64)
    inv = np.linalg.inv(matrix)
    fx = xy[..., 0] * inv[0, 0] + xy[..., 1] * inv[0, 1] + inv[0, 2]
    fy = xy[..., 0] * inv[1, 0] + xy[..., 1] * inv[1, 1] + inv[1, 2]
    coords = np.stack([fy, fx])
    channels = [warp(frame[..., k], coords, order=1, mode="edge", preserve_range=True) for k in range(3)]
    return np.clip(np.stack(channels, axis=-1) + 0.5, 0, 255).astype(np.uint8)


def face_mask(landmarks: np.ndarray, shape: tuple[int, int], *, margin: float = FACE_MARGIN,
              feather: float = FACE_FEATHER) -> np.ndarray:  # fmt: skip
    """(H, W) weights in [0, 1] of a viseme's own pixels against the shared background.

    1 on the face: the convex hull of the `FACE` landmarks (dlib's 68, in crop coordinates) grown
    by `margin` pixels, and the neck: the strip between the jaw at landmarks 4 and 12 (level with
    the mouth) grown by `margin` at the sides, from their height down to the bottom of the image.
    The weight then falls to 0 over `feather` pixels.
    """
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import ConvexHull
    from skimage.draw import polygon

    height, width = shape
    face = np.asarray(landmarks, np.float64)[FACE]
    hull = face[ConvexHull(face).vertices]
    inside = np.zeros(shape, bool)
    rr, cc = polygon(hull[:, 1], hull[:, 0], shape)
    inside[rr, cc] = True
    weight = np.clip(1.0 - (distance_transform_edt(~inside) - margin) / feather, 0.0, 1.0)
    left, right = landmarks[4], landmarks[12]
    rows = np.arange(height)[:, None]
    cols = np.arange(width)[None, :]
    below = np.clip((rows - max(left[1], right[1])) / feather + 0.5, 0.0, 1.0)
    across = np.clip(
        (np.minimum(cols - (left[0] - margin), right[0] + margin - cols)) / feather + 0.5, 0.0, 1.0
    )
    return np.maximum(weight, below * across)


def shared_background(
    image: np.ndarray, landmarks: np.ndarray, background: np.ndarray, *, margin: float | None = None,
    feather: float | None = None,
) -> np.ndarray:  # fmt: skip
    """`image` (H, W, 3) uint8 with everything outside its `face_mask` taken from `background`.

    `margin` and `feather` default to `FACE_MARGIN` and `FACE_FEATHER` scaled to the image's size
    (they are given for a 256-pixel-high crop).
    """
    scale = image.shape[0] / 256.0
    margin = FACE_MARGIN * scale if margin is None else margin
    feather = FACE_FEATHER * scale if feather is None else feather
    m = face_mask(landmarks, image.shape[:2], margin=margin, feather=feather)[..., None]
    out = m * image.astype(np.float64) + (1.0 - m) * background.astype(np.float64)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def _skin(landmarks: np.ndarray, points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the face (`face_mask` at full weight) without the mouth (the box of the 22 lip
    and chin points, grown by 6 px), whose teeth and cavity are not the face's colour."""
    inside = face_mask(landmarks, shape, margin=0.0, feather=1.0) >= 1.0
    lo = np.floor(points.min(axis=0) - 6).astype(int)
    hi = np.ceil(points.max(axis=0) + 6).astype(int)
    inside[max(lo[1], 0) : hi[1], max(lo[0], 0) : hi[0]] = False
    return inside


def skin_colour(
    image: np.ndarray, landmarks: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """The CIE Lab mean and standard deviation (3,) of `image`'s skin (`_skin`: the face without
    the mouth), or None where too little of it shows."""
    from skimage.color import rgb2lab

    own = _skin(landmarks, points, image.shape[:2])
    if own.sum() < 100:
        return None
    lab = rgb2lab(image)[own]
    return lab.mean(axis=0), lab.std(axis=0)


def matched_colour(
    image: np.ndarray, landmarks: np.ndarray, points: np.ndarray, target: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, list[float]]:
    """`image` (H, W, 3) uint8 with its face brought to the `target` skin colour (Lab mean and
    standard deviation, as `skin_colour` gives; `usual_skin`: the recordings' usual one).

    The sentences a head's samples come from are lit and white-balanced a little differently, so
    its face changes colour from one sample to the next. Each channel of CIE Lab is moved to the
    target's mean and standard deviation, measured on the skin (`_skin`: the face without the
    mouth), and the change is applied to the face (`face_mask`), fading out with it.

    **Returns:** the image and the shift of the skin's mean Lab (L, a, b) that was removed.
    """
    from skimage.color import lab2rgb, rgb2lab

    own = skin_colour(image, landmarks, points)
    if own is None:
        return image, [0.0, 0.0, 0.0]
    mu, sd = own[0], own[1] + 1e-6
    mu_r, sd_r = target
    lab = rgb2lab(image)
    moved = (lab - mu) * (sd_r / sd) + mu_r
    weight = face_mask(landmarks, image.shape[:2])[..., None]
    out = lab2rgb(weight * moved + (1.0 - weight) * lab) * 255.0
    return np.clip(out + 0.5, 0, 255).astype(np.uint8), [round(float(v), 2) for v in mu - mu_r]


def usual_skin(
    clips: list[Clip], usable: np.ndarray, size: int, per_clip: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """The recordings' usual skin colour: the median over the `usable` clips (`consistent_colour`)
    of the skin's Lab mean and standard deviation (`skin_colour`) in `per_clip` tracked frames of
    each, stabilised as the head's images are. Every face of the head is matched to it, so that
    the head looks like a typical recording of the speaker rather than like one of them."""
    means, sds = [], []
    for clip, ok in zip(clips, usable, strict=True):
        tracked = np.flatnonzero(clip.tracked) if ok and clip.landmarks is not None else []
        if len(tracked) == 0:
            continue
        frames = clip_frames(clip)
        for i in tracked[np.linspace(0, len(tracked) - 1, per_clip).round().astype(int)]:
            crop = tracking.crop(frames[i], clip.matrices[i], size)
            stats = skin_colour(crop, tracking.apply(clip.matrices[i], clip.landmarks[i]), clip.points[i])
            if stats is not None:
                means.append(stats[0])
                sds.append(stats[1])
    if not means:
        raise ValueError("no tracked frame shows enough skin to measure the face's colour")
    return np.median(means, axis=0), np.median(sds, axis=0)


def _spread(shapes: np.ndarray, k: int) -> list[int]:
    """Up to `k` typical shapes of one phone that span its variation, the medoid first.

    k-medoids: seeded with the medoid and then, one at a time, the shape farthest from those
    chosen; then each shape is assigned to its nearest seed and every seed but the first moves to
    its cluster's medoid, a few rounds. The 10 % of shapes farthest from the medoid (mistracked
    frames among them) never seed a cluster where there are ten or more.
    """
    flat = shapes.reshape(len(shapes), -1)
    d = np.sqrt(((flat[:, None, :] - flat[None, :, :]) ** 2).sum(-1))
    first = int(np.argmin(d.sum(1)))
    if k <= 1 or len(shapes) == 1:
        return [first]
    allowed = np.ones(len(shapes), bool)
    if len(shapes) >= 10:
        allowed = d[first] <= np.quantile(d[first], 0.9)
    chosen = [first]
    while len(chosen) < min(k, int(allowed.sum())):
        far = np.where(allowed, d[:, chosen].min(axis=1), -1.0)
        chosen.append(int(np.argmax(far)))
    for _ in range(5):
        nearest = np.argmin(d[:, chosen], axis=1)
        moved = [first]
        for c in range(1, len(chosen)):
            members = np.flatnonzero((nearest == c) & allowed)
            if len(members) == 0:
                moved.append(chosen[c])
                continue
            best = members[np.argmin(d[np.ix_(members, members)].sum(1))]
            moved.append(int(best) if int(best) not in moved else chosen[c])
        if moved == chosen:
            break
        chosen = moved
    return chosen


def choose_samples(
    clips: list[Clip], *, usable: np.ndarray | None = None, pose: list[np.ndarray] | None = None,
    samples: int = 1,
) -> dict[str, list[tuple[int, int]]]:  # fmt: skip
    """phone → up to `samples` (clip index, frame index) pairs, its medoid frame first (see the
    module docstring) and then frames that span the phone's other shapes (`_spread`).

    `usable` (`consistent_colour`) and `pose` (`pose_deviation`) are computed when not given.
    """
    cands: dict[str, list[tuple[int, int]]] = {}
    usable = consistent_colour(clips) if usable is None else usable
    ratios = [c.eye_ratio[c.tracked] for c, ok in zip(clips, usable, strict=True) if ok]
    typical = float(np.nanmedian(np.concatenate(ratios))) if ratios else 0.0
    pose = pose_deviation(clips, usable) if pose is None else pose
    for ci, clip in enumerate(clips):
        if not usable[ci]:
            continue
        for label, fi in centre_frames(clip, apex=True):
            if not clip.eyes_open[fi] or not clip.eye_ratio[fi] >= EYES_TYPICAL * typical:
                continue
            if label == _phones.SILENCE and inner_gap_ratio(clip.points[fi]) >= 0.05:
                continue
            cands.setdefault(label, []).append((ci, fi))
    chosen = {}
    for label, items in cands.items():
        off = np.array([pose[ci][fi] for ci, fi in items])
        if np.sum(off <= POSE_TYPICAL) >= POSE_CANDIDATES:
            items = [it for it, d in zip(items, off, strict=True) if d <= POSE_TYPICAL]
        else:
            items = [items[k] for k in np.argsort(off, kind="stable")[:POSE_CANDIDATES]]
        shapes = np.stack([clips[ci].points[fi] for ci, fi in items])
        # silence shows one face: its samples would only differ in how the mouth rests
        k = 1 if label == _phones.SILENCE else samples
        chosen[label] = [items[i] for i in _spread(shapes, k)]
    return chosen


def choose_visemes(
    clips: list[Clip], *, usable: np.ndarray | None = None, pose: list[np.ndarray] | None = None
) -> dict[str, tuple[int, int]]:
    """phone → (clip index, frame index) of its medoid frame (`choose_samples`' first)."""
    return {label: items[0] for label, items in choose_samples(clips, usable=usable, pose=pose).items()}


def quality(clips: list[Clip]) -> dict:
    """Figures the issue asks for: tracked fraction, closure at B/P/M, opening at AA/AE.

    Measured twice: at the frame nearest each phone's acoustic centre (the issue's definition),
    and at the apex frame within the phone (what viseme selection uses).
    """
    total = sum(len(c.times) for c in clips)
    tracked = sum(int(c.tracked.sum()) for c in clips)
    report = {"frames": total, "tracked_fraction": tracked / total if total else 0.0}
    for key, apex in (("centre", False), ("apex", True)):
        closed, opened = [], []
        for c in clips:
            for label, fi in centre_frames(c, apex=apex):
                r = float(inner_gap_ratio(c.points[fi]))
                if label in ("B", "P", "M"):
                    closed.append(r < 0.10)
                elif label in ("AA", "AE"):
                    opened.append(r >= 0.10)
        report[f"bpm_closed_fraction_{key}"] = float(np.mean(closed)) if closed else None
        report[f"aa_ae_open_fraction_{key}"] = float(np.mean(opened)) if opened else None
        report["bpm_occurrences"] = len(closed)
        report["aa_ae_occurrences"] = len(opened)
    return report


def write_tracks(clips: list[Clip], folder: Path, size: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    index = []
    for c in clips:
        np.savez_compressed(
            folder / f"{c.name}.npz",
            points=c.points.astype(np.float32),
            times=c.times,
            tracked=c.tracked,
            phones=np.array([p.label for p in c.phones]),
            phone_start=np.array([p.start for p in c.phones]),
            phone_end=np.array([p.end for p in c.phones]),
            words=np.array([w.label for w in c.words]),
            word_start=np.array([w.start for w in c.words]),
            word_end=np.array([w.end for w in c.words]),
            size=np.array(size),
            **({} if c.refined is None else {"refined": c.refined}),
        )
        index.append({"name": c.name, "frames": len(c.times), "tracked_fraction": float(c.tracked.mean())})
    (folder / "index.json").write_text(json.dumps({"size": size, "clips": index}, indent=1) + "\n")


def build_head(
    sources: Iterable[tuple[Path, str]],
    *,
    size: int = 256,
    name: str = "head",
    source: str = "",
    licence: str = "",
    attribution: str = "",
    tracks: Path | None = None,
    progress: bool = False,
    lips: tuple[float, float] | None = CAVITY,
    normalise_pose: bool = True,
    share_background: bool = True,
    samples: int = 1,
    match_colour: bool = True,
    allow_mixed: bool = False,
    strict: bool = False,
    refine: bool = False,
) -> tuple[Head, dict]:
    """Build a `Head` from (video, transcript) pairs; optionally write the lip tracks.

    `lips` as in `process_clip`. `normalise_pose`: warp each viseme's outline by the ears onto the
    usual one (`pose_normalised_crop`); False keeps the plain stabilised crops. `share_background`:
    take the hair, background and shoulders of every viseme from the silence frame
    (`shared_background`); False keeps each frame whole. `samples`: how many real frames to keep
    per phone (`choose_samples`; the first is the viseme image). `match_colour`: bring every
    sample's face to the colour of the silence frame's (`matched_colour`). `allow_mixed`: accept
    videos of other people than the first video's (`same_person`). `strict`: a critical viseme
    class without a sample of its own (`coverage`) is a `ValueError`, not a warning. `refine`:
    build the head twice, the second time from lip points refined by analysis-by-synthesis
    against the first head's samples, congealed (`jaxtalk.capture.refine`, `CONGEAL` rounds);
    the tracks are the refined points too, and frames the refinement cannot fit keep dlib's
    (the report's ``refinement`` lists them).

    **Returns:** the head and the quality report (`quality`, with the `coverage`).
    """
    tracker = tracking.Tracker()
    clips, reference, failures = process_clips(sources, None, size, lips, progress=progress, tracker=tracker,
                                               allow_mixed=allow_mixed)  # fmt: skip
    options = dict(size=size, name=name, source=source, licence=licence, attribution=attribution, lips=lips,
                   normalise_pose=normalise_pose, share_background=share_background, samples=samples,
                   match_colour=match_colour, allow_mixed=allow_mixed, strict=strict)  # fmt: skip
    if refine:
        from jaxtalk.capture.refine import Refiner

        first, _ = _assemble(clips, reference, failures, tracker, first_pass=True, **options)
        clips = refine_clips(clips, Refiner(first, congeal=CONGEAL), size, progress=progress)
    head, report = _assemble(clips, reference, failures, tracker, **options)
    report["refinement"] = refinement_report(clips) if refine else None
    if tracks is not None:
        write_tracks(clips, Path(tracks), size)
    return head, report


def _assemble(clips, reference, failures, tracker, *, size, name, source, licence, attribution, lips,
              normalise_pose, share_background, samples, match_colour, allow_mixed, strict,
              first_pass=False) -> tuple[Head, dict]:  # fmt: skip
    """`build_head` from its tracked clips: the samples chosen, cropped and matched, the head and
    its report. A `first_pass` (the references of `refine`) says nothing and measures no living
    face."""
    usable = consistent_colour(clips)  # computed once: the selection, the warp and the report use them
    usual = usual_outline(clips, usable)
    pose = pose_deviation(clips, usable, usual)
    chosen = choose_samples(clips, usable=usable, pose=pose, samples=samples)
    if _phones.SILENCE not in chosen:
        raise ValueError("no closed-mouth pause frame found for the silence viseme")
    covered = coverage(clips, chosen)
    for cls in covered["missing_critical"]:
        members = ", ".join(_phones.VISEME_CLASSES[cls])
        why = (f"no {cls} viseme of its own ({members}): the head borrows "
               f"{_phones.borrow(_phones.VISEME_CLASSES[cls][0], chosen)} for them; record, for example, "
               f"{COVER[cls]!r}")  # fmt: skip
        if strict:
            raise ValueError(f"{why} (--strict)")
        if not first_pass:
            print(f"warning: {why}", file=sys.stderr)
    crops: dict[tuple[str, int], np.ndarray] = {}
    shapes: dict[tuple[str, int], np.ndarray] = {}
    by_clip: dict[int, list[tuple[tuple[str, int], int]]] = {}
    for label, items in chosen.items():
        for k, (ci, fi) in enumerate(items):
            by_clip.setdefault(ci, []).append(((label, k), fi))
    anchors = _anchors(reference, size)
    for ci, items in by_clip.items():
        frames = clip_frames(clips[ci])
        for key, fi in items:
            c = clips[ci]
            shapes[key] = tracking.separate_inner_lips(c.points[fi]).astype(np.float32)
            if normalise_pose and usual is not None:
                crop = pose_normalised_crop(
                    frames[fi], c.matrices[fi], size, shapes[key], c.outline[fi], usual, anchors
                )
            else:
                crop = tracking.crop(frames[fi], c.matrices[fi], size)
            crops[key] = crop
    background, colour = {}, {}
    silence = crops[(_phones.SILENCE, 0)]
    target = usual_skin(clips, usable, size) if match_colour else None
    for key, crop in crops.items():
        if not (share_background or match_colour):
            continue
        landmarks = tracker.landmarks(np.ascontiguousarray(crop))
        if landmarks is None:  # keep the frame as it is rather than guess where its face is
            if not first_pass:
                print(f"warning: {key[0]} sample {key[1]}: no face found in its crop; kept as it is",
                      file=sys.stderr)  # fmt: skip
            continue
        if target is not None:
            crop, colour[key] = matched_colour(crop, landmarks, shapes[key], target)
        if share_background and key != (_phones.SILENCE, 0):
            crop = shared_background(crop, landmarks, silence)
            background[key] = "silence"
        crops[key] = crop
    images = {label: crops[(label, 0)] for label in chosen}
    points = {label: shapes[(label, 0)] for label in chosen}
    extra = {
        label: [(crops[(label, k)], shapes[(label, k)]) for k in range(1, len(items))]
        for label, items in chosen.items()
        if len(items) > 1
    }
    images = {label: crop.astype(np.float32) / 255.0 for label, crop in images.items()}
    living = None
    try:
        from jaxtalk.capture import living as _living

        living = None if first_pass else _living.measure(clips, size)
    except ValueError as err:  # too few frames for a motion model: the head is still, and says why
        print(f"warning: no blinks or head motion: {err}", file=sys.stderr)
    head = Head(name=name, images=images, points=points, anchors=anchors, source=source, licence=licence,
                attribution=attribution, samples=extra, idle=living, face="continuous")  # fmt: skip
    head.validate(name)
    report = quality(clips)
    report["idle"] = living.stats if living is not None else None
    report["visemes"] = {
        label: [
            {
                "clip": clips[ci].name,
                "frame": fi,
                "pose_px": round(float(pose[ci][fi]), 2),
                "background": background.get((label, k), "own"),
                "colour_shift": colour.get((label, k)),
            }
            for k, (ci, fi) in enumerate(items)
        ]
        for label, items in sorted(chosen.items())
    }
    report["samples_per_phone"] = samples
    report["missing_phones"] = [p for p in _phones.VISEMES if p not in chosen]
    report["inner_lips"] = "dlib" if lips is None else {"redness": lips[0], "darkness": lips[1]}
    report["pose_normalised"] = normalise_pose
    report["shared_background"] = share_background
    report["colour_target"] = None if target is None else [[round(float(v), 3) for v in t] for t in target]
    report["skipped"] = failures
    report["coverage"] = covered
    report["same_person"] = (
        [round(same_person(clips[0], c), 3) for c in clips[1:]] if allow_mixed is False else None
    )
    report["clips_with_other_colour"] = [c.name for c, ok in zip(clips, usable, strict=True) if not ok]
    return head, report


def process_clips(sources: Iterable[tuple[str | Path, str]], reference, size: int, lips, *,
                  progress: bool = False, tracker: tracking.Tracker | None = None,
                  allow_mixed: bool = False) -> tuple[list[Clip], np.ndarray, list[str]]:  # fmt: skip
    """`process_clip` of every (video, transcript) pair: the clips, the reference layout (the
    first clip's, unless `reference` is given) and the failures. A video that fails is skipped
    with a warning (when there are others: one video's error is the caller's error, said once);
    none usable is a `ValueError` that says why.

    Every clip's face must be the first clip's person (`same_person`): another person is a
    `ValueError` naming the video, unless `allow_mixed`.
    """
    tracker = tracking.Tracker() if tracker is None else tracker
    clips: list[Clip] = []
    failures = []
    sources = list(sources)
    for k, item in enumerate(sources):
        if isinstance(item, Segment):
            path, transcript, what = Path(item.path), item.transcript, item
            where = f"{path} ({item.start:.2f}–{item.end:.2f} s)"
        else:
            path, transcript = Path(item[0]), item[1]
            what, where = path, str(path)
        try:
            clip, reference = process_clip(what, transcript, tracker, reference, size, lips)
        except ValueError as err:
            failures.append(str(err) if str(path) in str(err) else f"{where}: {err}")
            if len(sources) > 1:
                print(f"warning: skipped {err}", file=sys.stderr)
            continue
        if clips and not allow_mixed:
            same_person(clips[0], clip)
        lost = np.flatnonzero(~clip.tracked)
        if lost.size:
            print(f"warning: {where}: face lost in frames {lost.tolist()} (marked missing)", file=sys.stderr)
        clips.append(clip)
        if progress:
            print(f"\r{k + 1}/{len(sources)} {Path(path).name}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    if not clips:
        raise ValueError("no usable video: " + "; ".join(failures))
    return clips, reference, failures


#: The viseme classes a head must have of its own: without them it cannot close its lips, touch
#: the lip with the teeth, open the mouth or round the lips.
CRITICAL = ("bilabial", "labiodental", "open vowel", "rounded vowel")
#: A sentence that covers each critical class, to suggest when a build lacks it.
COVER = {
    "bilabial": "Bob may pay a big bill by May.",
    "labiodental": "Five fine vans have a view.",
    "open vowel": "My father had a cup and a cow.",
    "rounded vowel": "Two old boys saw a good book.",
}


def coverage(clips: list[Clip], chosen: dict) -> dict:
    """What a build covers: per phone of the inventory, how often the videos say it and how many
    samples the head keeps, and for a phone without its own image the viseme it borrows (and its
    class); and the `CRITICAL` classes with no sample of their own."""
    said: dict[str, int] = {}
    for c in clips:
        for p in c.phones:
            said[p.label] = said.get(p.label, 0) + 1
    phones = {}
    for p in _phones.VISEMES:
        entry = {"occurrences": said.get(p, 0), "samples": len(chosen.get(p, []))}
        if p not in chosen:
            borrowed = _phones.borrow(p, chosen)
            entry |= {"borrows": borrowed, "from_class": _phones.CLASS_OF[borrowed]}
        phones[p] = entry
    missing = [cls for cls in CRITICAL if not any(p in chosen for p in _phones.VISEME_CLASSES[cls])]
    return {"phones": phones, "missing_critical": missing,
            "borrowed": sorted(p for p in _phones.VISEMES if p not in chosen)}  # fmt: skip


def face_distance(first: Clip, other: Clip) -> float:
    """The Euclidean distance between two clips' face descriptors (NaN where one has none)."""
    if first.descriptor is None or other.descriptor is None:
        return float("nan")
    return float(np.linalg.norm(first.descriptor - other.descriptor))


def same_person(first: Clip, other: Clip) -> float:
    """The distance between two clips' face descriptors; a `ValueError` naming `other`'s video when
    it is `tracking.SAME_PERSON` or more (another person: a head mixing two faces changes face
    from viseme to viseme)."""
    d = face_distance(first, other)
    if d >= tracking.SAME_PERSON:
        raise ValueError(
            f"{other.path}: not the person of {first.path} (face descriptors {d:.2f} apart; the same "
            f"person is under {tracking.SAME_PERSON}); give --allow-mixed to build from both"
        )
    return d


def measure_idle(sources: Iterable[tuple[str | Path, str]], head: Head, *, progress: bool = False,
                 allow_mixed: bool = False):  # fmt: skip
    """The blinks and head motion (`jaxtalk.living.Idle`) of the speaker of `head`, measured on
    (video, transcript) pairs: tracked and stabilised onto the head's own layout (its first eight
    anchors are the reference points), as `build_head` does."""
    from jaxtalk.capture import living as _living

    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    size = head.size[0]
    clips, _, _ = process_clips(sources, reference, size, None, progress=progress, allow_mixed=allow_mixed)
    return _living.measure(clips, size, progress=progress)


def _anchors(reference: np.ndarray, size: int, per_side: int = 5) -> np.ndarray:
    """Rigid reference points (eye corners, nose bridge) and points along the crop border."""
    from jaxtalk.warp import border_anchors

    border = np.asarray(border_anchors(size, size, per_side=per_side), np.float64)
    return np.concatenate([reference, border]).astype(np.float32)


def footage_of(clips: list[Clip]):
    """The `jaxtalk.head.Footage` of tracked `clips` (tracked onto a head's layout, as
    `measure_footage` does): every tracked frame by reference, with its points and outline by the
    ears, and each take's posture."""
    from jaxtalk.head import Footage

    parts: dict[str, list] = {k: [] for k in ("clip", "frame", "matrices", "points", "outline")}
    videos, first, rest = [], [], []
    for c in clips:
        finite = np.isfinite(c.points).all(axis=(1, 2)) & np.isfinite(c.outline).all(axis=(1, 2))
        tracked = np.flatnonzero(c.tracked & finite)
        if len(tracked) == 0:
            continue
        parts["clip"].append(np.full(len(tracked), len(videos)))
        parts["frame"].append(tracked)
        parts["matrices"].append(c.matrices[tracked])
        parts["points"].append(c.points[tracked])
        parts["outline"].append(c.outline[tracked])
        # the take's rest: its frames before and after the speech (GRID's pauses), else all of it
        spoken = [p for p in c.phones if p.label != _phones.SILENCE]
        t = c.times[tracked]
        still = (
            (t < spoken[0].start - 0.04) | (t > spoken[-1].end + 0.04) if spoken else np.ones(len(t), bool)
        )
        rest.append(c.points[tracked][still if still.sum() >= 3 else slice(None)].mean(axis=0))
        videos.append(Path(c.path).resolve())
        first.append(c.first_frame)
    if not videos:
        raise ValueError("no tracked frame to keep as footage")
    fps = float(np.median([c.fps for c in clips]))
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    # the takes' usual outline: the head's images were warped onto the corpus' usual one
    # (`pose_normalised_crop`), which the median over these frames estimates
    usual = np.median(cat["outline"], axis=0)
    posture = np.asarray(rest) - np.mean(rest, axis=0)
    return Footage(tuple(videos), np.asarray(first, np.int64), fps, cat["clip"].astype(np.int64),
                   cat["frame"].astype(np.int64), cat["matrices"].astype(np.float32),
                   cat["points"].astype(np.float32), cat["outline"].astype(np.float32),
                   usual.astype(np.float32), posture.astype(np.float32))  # fmt: skip


def measure_footage(sources: Iterable[tuple[str | Path, str]], head: Head, *, progress: bool = False,
                    allow_mixed: bool = False):  # fmt: skip
    """The footage (`footage_of`) of (video, transcript) pairs for `head`: tracked and stabilised
    onto the head's own layout (its first eight anchors are the reference points)."""
    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    clips, _, _ = process_clips(sources, reference, head.size[0], CAVITY, progress=progress,
                                allow_mixed=allow_mixed)  # fmt: skip
    return footage_of(clips)
