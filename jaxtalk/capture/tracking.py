"""Face tracking and stabilisation: dlib's 68 landmarks → the 22 MPEG-4 points, in a fixed crop.

Conventions as in the engine: points are (x, y) pixel coordinates; frames (H, W, 3) uint8 here
(video IO), float only when they enter the engine.

**From dlib's 68 landmarks to the 22 feature points** (dlib indices are 0-based, in the usual
iBUG 300-W layout; "left" is the subject's, on the image's right):

| FDP | meaning | dlib landmark(s) |
|---|---|---|
| 8.1 | outer upper lip, middle | 51 |
| 8.2 | outer lower lip, middle | 57 |
| 8.3 | outer lip, left corner | 54 |
| 8.4 | outer lip, right corner | 48 |
| 8.5 | outer upper lip, left midpoint | 53 |
| 8.6 | outer upper lip, right midpoint | 49 |
| 8.7 | outer lower lip, left midpoint | mean of 55, 56 |
| 8.8 | outer lower lip, right midpoint | mean of 58, 59 |
| 8.9 | upper lip, left peak | 52 |
| 8.10 | upper lip, right peak | 50 |
| 2.2 | inner upper lip, middle | 62 |
| 2.3 | inner lower lip, middle | 66 |
| 2.4 | inner lip, left corner | 64 |
| 2.5 | inner lip, right corner | 60 |
| 2.6 | inner upper lip, left midpoint | 63 |
| 2.7 | inner upper lip, right midpoint | 61 |
| 2.8 | inner lower lip, left midpoint | 65 |
| 2.9 | inner lower lip, right midpoint | 67 |
| 2.1 | bottom of the chin | 8 |
| 2.10 | chin boss | 57 + 0.65·(8 − 57), on the line from lower lip to chin |
| 2.11 | chin, left corner | 10 |
| 2.12 | chin, right corner | 6 |

**Rigid points** for stabilisation and anchors: the eye corners (36, 39, 42, 45) and the nose
bridge (27–30). A similarity transform from each frame's rigid points to a reference layout is
smoothed over time with a zero-phase filter (so it cannot lag) and each frame is resampled into a
square crop of the lower face and head, eyes at 28 % of its height, 40 % of its width apart.
"""

from __future__ import annotations

import numpy as np

#: dlib landmark (or pair averaged, or chin-boss rule) for each FDP, in `jaxtalk.features` order.
_SINGLE = {0: 51, 1: 57, 2: 54, 3: 48, 4: 53, 5: 49, 8: 52, 9: 50, 10: 62, 11: 66, 12: 64, 13: 60,
           14: 63, 15: 61, 16: 65, 17: 67, 18: 8, 20: 10, 21: 6}  # fmt: skip
_PAIRS = {6: (55, 56), 7: (58, 59)}
RIGID = (36, 39, 42, 45, 27, 28, 29, 30)
#: Inner-lip point pairs (upper, lower) that meet when the lips close: kept this far apart (px).
INNER_PAIRS = ((10, 11), (14, 16), (15, 17))
MIN_LIP_GAP = 1.5


def fdp_points(landmarks: np.ndarray) -> np.ndarray:
    """The 22 feature points from dlib's 68 landmarks, (…, 68, 2) → (…, 22, 2)."""
    lm = np.asarray(landmarks, np.float64)
    out = np.zeros((*lm.shape[:-2], 22, 2))
    for k, i in _SINGLE.items():
        out[..., k, :] = lm[..., i, :]
    for k, (a, b) in _PAIRS.items():
        out[..., k, :] = 0.5 * (lm[..., a, :] + lm[..., b, :])
    out[..., 19, :] = lm[..., 57, :] + 0.65 * (lm[..., 8, :] - lm[..., 57, :])
    return out


def separate_inner_lips(points: np.ndarray, gap: float = MIN_LIP_GAP) -> np.ndarray:
    """Push closed inner-lip pairs apart to `gap` px (vertically, about their midpoint).

    Closed lips put the upper and lower inner points on top of each other; coincident control
    points make the RBF system singular (paper eq. 3 gives r = 0), so they are kept a hair apart.
    """
    p = np.array(points, np.float64, copy=True)
    for up, lo in INNER_PAIRS:
        d = p[..., lo, 1] - p[..., up, 1]
        mid = 0.5 * (p[..., lo, 1] + p[..., up, 1])
        close = d < gap
        p[..., up, 1] = np.where(close, mid - gap / 2, p[..., up, 1])
        p[..., lo, 1] = np.where(close, mid + gap / 2, p[..., lo, 1])
    return p


#: A frame's mouth is open where, on the column through the inner-lip midpoints, something between
#: the lips is markedly less red than the lips (the mouth cavity, teeth, tongue) or markedly darker.
CAVITY_REDNESS = 0.05
CAVITY_DARKNESS = 0.36


def mouth_is_open(
    crop: np.ndarray,
    points: np.ndarray,
    *,
    redness: float = CAVITY_REDNESS,
    darkness: float = CAVITY_DARKNESS,
) -> bool | None:
    """Whether the stabilised `crop` shows an open mouth between the lips of `points` (22, 2).

    dlib's inner-lip landmarks sit on the inner edge of the lips' red margin even when the lips
    are pressed together, so its inner-lip gap never closes (at the centres of B, P and M its
    median gap is 8 % of the mouth width). The pixels tell: on the column through the inner-lip
    midpoints, the band between the inner-lip points of an open mouth holds the cavity — much
    less red than the lips, ``(R − G) / (R + G + B)`` lower by `redness`, or darker by `darkness`
    of the lips' luminance — and that of a closed mouth holds only lip.
    Thresholds from 84 B/P/M and AA/AE centre frames of 40 GRID s1 clips: 91 % of the closed
    and all of the open ones classified right. None when the points give no usable column.
    """
    img = np.asarray(crop, np.float64)
    p = np.asarray(points, np.float64)
    if not np.all(np.isfinite(p)):
        return None
    x = int(np.round(0.5 * (p[10, 0] + p[11, 0])))
    y_out_up, y_in_up, y_in_lo, y_out_lo = p[0, 1], p[10, 1], p[11, 1], p[1, 1]
    if not (2 <= x < img.shape[1] - 2 and 0 <= y_out_up and y_out_lo < img.shape[0]):
        return None
    column = img[:, x - 2 : x + 3].mean(axis=1)
    luma = column @ np.array([0.299, 0.587, 0.114])
    red = (column[:, 0] - column[:, 1]) / (column.sum(axis=1) + 1.0)
    upper = np.arange(int(y_out_up + 0.3 * (y_in_up - y_out_up)), int(y_in_up - 1) + 1)
    lower = np.arange(int(y_in_lo + 1), int(y_out_lo - 0.3 * (y_out_lo - y_in_lo)) + 1)
    band = np.arange(int(np.floor(y_in_up - 2)), int(np.ceil(y_in_lo + 2)) + 1)
    if len(upper) == 0 or len(lower) == 0 or len(band) == 0:
        return None
    lips = np.concatenate([upper, lower])
    lip_luma, lip_red = np.median(luma[lips]), np.median(red[lips])
    darker = (lip_luma - luma[band].min()) / max(lip_luma, 1.0)
    less_red = lip_red - red[band].min()
    return bool(less_red >= redness or darker >= darkness)


def close_inner_lips(points: np.ndarray, gap: float = MIN_LIP_GAP) -> np.ndarray:
    """Bring every inner-lip pair to `gap` px apart about its midpoint: the lips of a closed mouth."""
    p = np.array(points, np.float64, copy=True)
    for up, lo in INNER_PAIRS:
        mid = 0.5 * (p[..., lo, 1] + p[..., up, 1])
        p[..., up, 1] = mid - gap / 2
        p[..., lo, 1] = mid + gap / 2
    return p


def refine_inner_lips(
    crop: np.ndarray,
    points: np.ndarray,
    *,
    redness: float = CAVITY_REDNESS,
    darkness: float = CAVITY_DARKNESS,
) -> np.ndarray:
    """`points` with the inner lips closed where `mouth_is_open` finds no cavity in `crop`: each
    pair `MIN_LIP_GAP` apart (as `separate_inner_lips` keeps every head's visemes)."""
    if mouth_is_open(crop, points, redness=redness, darkness=darkness) is False:
        return close_inner_lips(points)
    return np.asarray(points, np.float64)


#: dlib's threshold on the distance between face descriptors: under it, the same person (its
#: model's documented accuracy on LFW is 99.38 % at this threshold).
SAME_PERSON = 0.6


#: dlib's 68 landmarks of the mirrored face: landmark i of a frame flipped left to right is
#: landmark MIRROR[i] of the frame (jaw, brows, nose, eyes and lips each reversed about the middle).
MIRROR = (
    tuple(range(16, -1, -1)) + tuple(range(26, 16, -1)) + (27, 28, 29, 30) + (35, 34, 33, 32, 31)
    + (45, 44, 43, 42, 47, 46) + (39, 38, 37, 36, 41, 40)
    + (54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55) + (64, 63, 62, 61, 60, 67, 66, 65)
)  # fmt: skip

#: Shifts (px) of the detector's box at which the predictor runs, averaged with its run on the
#: mirrored frame (`Tracker`).
BOX_SHIFTS = ((0, 0), (3, 0), (-3, 0), (0, 3), (0, -3))


class Tracker:
    """dlib's frontal face detector and 68-point shape predictor (model from face-recognition-models).

    **Averaged landmarks.** dlib's predictor starts from a mean shape placed in the detector's box
    and returns whole pixels, so its answer moves with the box: on GRID s1 its inner-lip gap
    changes by 0.6 px (standard deviation; the gap's own is 2.6 px) when the box moves by 3 px,
    and by 0.7 px on the mirrored frame. With `average` (the default), each frame's landmarks are
    the mean of the predictor's runs at the `BOX_SHIFTS` and on the mirrored frame (`MIRROR`),
    at 1.4× the time of one run (18 against 13 ms a frame of GRID's 360 × 288 video). Fitted to
    such tracks and measured against them, the lip opening's correlation rises by 0.01 on held-out
    sentences (docs/benchmarks.md).

    **Refined lips.** With `refine`, the lip points of every stabilised crop are refined by
    analysis-by-synthesis against a head's own samples (`jaxtalk.capture.refine`; `refine_lips`,
    and `jaxtalk.capture.build.process_clip` with such a tracker): True takes the default head's
    (its speaker's crops only), or give a `Head` or a `Refiner`. A frame the refinement cannot
    fit keeps dlib's points and is flagged.
    """

    def __init__(self, *, average: bool = True, refine=None) -> None:
        try:
            import dlib
            import face_recognition_models
        except ImportError as err:
            raise RuntimeError(
                "face tracking needs the capture extra: pip install 'jaxtalk[capture]' "
                "(dlib-bin and face-recognition-models)"
            ) from err
        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(face_recognition_models.pose_predictor_model_location())
        self._dlib = dlib
        self._recogniser = None
        self.average = bool(average)
        self.refiner = _refiner(refine)

    def refine_lips(self, crops: np.ndarray, points: np.ndarray, *, frames=None):
        """`Refiner.refine` of the stabilised `crops` (n, H, W, 3) and their points (n, 22, 2)
        (`frames`: their frame numbers): a `Refined` (its `ok` False where dlib's points were
        kept). Needs `refine`."""
        if self.refiner is None:
            raise ValueError("refine_lips: this Tracker was made without refine")
        return self.refiner.refine(crops, points, frames=frames)

    def landmarks(self, frame: np.ndarray, *, previous=None) -> np.ndarray | None:
        """(68, 2) landmarks of the largest face in `frame`, or None if no face is found.

        The detector is tried on the frame; if it finds nothing and a face was found in the
        previous frame, it is tried again with one upsampling (small or blurred faces).
        """
        frame = np.ascontiguousarray(frame)
        faces = self._detector(frame, 0)
        if not faces and previous is not None:
            faces = self._detector(frame, 1)
        if not faces:
            return None
        box = max(faces, key=lambda r: r.width() * r.height())
        if not self.average:
            return self._shape(frame, box)
        rect = self._dlib.rectangle
        runs = [
            self._shape(frame, rect(box.left() + dx, box.top() + dy, box.right() + dx, box.bottom() + dy))
            for dx, dy in BOX_SHIFTS
        ]
        right = frame.shape[1] - 1
        mirrored = self._shape(
            np.ascontiguousarray(frame[:, ::-1]),
            rect(right - box.right(), box.top(), right - box.left(), box.bottom()),
        )
        mirrored[:, 0] = right - mirrored[:, 0]
        runs.append(mirrored[list(MIRROR)])
        return np.mean(runs, axis=0)

    def _shape(self, frame: np.ndarray, box) -> np.ndarray:
        return np.array([[p.x, p.y] for p in self._predictor(frame, box).parts()], np.float64)

    def descriptor(self, frame: np.ndarray) -> np.ndarray | None:
        """dlib's 128-number face descriptor of the largest face in `frame` (its ResNet model from
        face-recognition-models), or None if no face is found. Two frames of one person are
        usually under `SAME_PERSON` apart (Euclidean), of two people over it."""
        frame = np.ascontiguousarray(frame)
        faces = self._detector(frame, 0) or self._detector(frame, 1)
        if not faces:
            return None
        if self._recogniser is None:
            import face_recognition_models

            self._recogniser = self._dlib.face_recognition_model_v1(
                face_recognition_models.face_recognition_model_location()
            )
        box = max(faces, key=lambda r: r.width() * r.height())
        shape = self._predictor(frame, box)
        return np.asarray(self._recogniser.compute_face_descriptor(frame, shape), np.float64)

    def track(self, frames) -> tuple[np.ndarray, np.ndarray]:
        """Landmarks of every frame: (T, 68, 2) (NaN where lost) and the (T,) found mask."""
        out, found, prev = [], [], None
        for frame in frames:
            lm = self.landmarks(np.ascontiguousarray(frame), previous=prev)
            found.append(lm is not None)
            out.append(lm if lm is not None else np.full((68, 2), np.nan))
            prev = lm
        return np.stack(out), np.array(found, bool)


def _refiner(refine):
    """`Tracker`'s `refine` as a `Refiner`, or None."""
    if refine is None or refine is False:
        return None
    from jaxtalk.capture.refine import Refiner
    from jaxtalk.head import Head, load_default

    if refine is True:
        return Refiner(load_default())
    if isinstance(refine, Head):
        return Refiner(refine)
    if isinstance(refine, Refiner):
        return refine
    raise ValueError(f"refine: expected True, a Head or a Refiner, got {type(refine).__name__}")


def smooth_zero_phase(x: np.ndarray, found: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over time of the found frames (zero phase: no lag), NaN elsewhere.

    `width` is odd; near gaps and ends the window shrinks to the frames available.
    """
    x = np.asarray(x, np.float64)
    out = np.full_like(x, np.nan)
    half = width // 2
    t = len(x)
    for i in np.flatnonzero(found):
        # symmetric window (as many frames each side), so the average cannot shift in time
        k = min(half, i, t - 1 - i)
        lo, hi = i - k, i + k + 1
        ok = found[lo:hi]
        out[i] = x[lo:hi][ok].mean(axis=0)
    return out


def reference_layout(rigid: np.ndarray, size: int) -> np.ndarray:
    """Place a rigid-point configuration (8, 2) in a size × size crop: eye corners level, the outer
    corners 40 % of the width apart, their midpoint at (50 %, 28 %)."""
    from skimage.transform import SimilarityTransform

    outer_r, outer_l = rigid[0], rigid[3]  # 36 (subject's right, image left) and 45
    target = np.array([[0.30 * size, 0.28 * size], [0.70 * size, 0.28 * size]])
    t = SimilarityTransform.from_estimate(np.stack([outer_r, outer_l]), target)
    return t(rigid)


def stabilising_transforms(
    landmarks: np.ndarray, found: np.ndarray, reference: np.ndarray, *, width: int = 5
):
    """Per-frame similarity transforms (as 3×3 matrices, frame → crop), smoothed with zero phase.

    **Returns:** (T, 3, 3) matrices, NaN for frames where the face was lost.
    """
    from skimage.transform import SimilarityTransform

    params = np.full((len(landmarks), 4), np.nan)
    for i in np.flatnonzero(found):
        t = SimilarityTransform.from_estimate(landmarks[i, list(RIGID)], reference)
        m = t.params
        params[i] = (m[0, 0], m[1, 0], m[0, 2], m[1, 2])  # a = s cos θ, b = s sin θ, tx, ty
    params = smooth_zero_phase(params, found, width)
    mats = np.full((len(landmarks), 3, 3), np.nan)
    a, b, tx, ty = params.T
    mats[:, 0, 0], mats[:, 0, 1], mats[:, 0, 2] = a, -b, tx
    mats[:, 1, 0], mats[:, 1, 1], mats[:, 1, 2] = b, a, ty
    mats[:, 2] = (0, 0, 1)
    return mats


def apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 3×3 similarity to (…, 2) points."""
    p = np.asarray(points, np.float64)
    return p @ matrix[:2, :2].T + matrix[:2, 2]


def crop(frame: np.ndarray, matrix: np.ndarray, size: int) -> np.ndarray:
    """Resample `frame` into the size × size crop given by the frame → crop `matrix` (bilinear)."""
    from skimage.transform import AffineTransform, warp

    inv = AffineTransform(matrix=np.linalg.inv(matrix))
    out = warp(frame, inv, output_shape=(size, size), order=1, mode="edge", preserve_range=True)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
