"""The blinks and head motion of a speaker, measured on the clips a head is built from: what
`jaxtalk.living` replays (``idle.npz``).

**Blinks.** dlib's eye landmarks give each frame's eye aspect ratio; a blink is a dip under 75 %
of the clip's median that reaches under 60 %, widened to the frames under 90 % around it, and
lasting at most 0.6 s (`jaxtalk.living.blink_events`).
The rate counts every blink (those cut by a clip's ends too) over the tracked time; the durations
are those of the blinks seen whole. Up to `KEEP` of those, spread over the durations (the one
whose eyes close the most from each of `KEEP` runs of them sorted by duration), are kept as
sequences of the eye region of the stabilised crop, from the open frame before to the open frame
after. The region and its soft mask come from the corpus' median eye and brow landmarks in the
crop: each eye's outline with the lid up to 70 % of the way to the brow, grown and feathered, and
nothing far below the eyes' lower lids, far above the mouth.

**Head motion.** Each clip's stabilising transforms (frame → crop, already smoothed with zero
phase) give its pose relative to its mean (`jaxtalk.living.motion_params`, about the nose tip), and
an autoregressive model is fitted to them, apart for rest and speech frames. The corpus' own
figures (RMS translation and rotation, power in 0–1 Hz and 1–4 Hz, and the correlation of the
motion with the speech energy) are stored with the model, for `benchmarks/living.py`.

**Posture.** Each clip's mean feature points over its rest frames (tracked, in silence, more
than `REST_GAP` frames from speech and from any blink; at least `REST_MIN` of them), less the mean
over the clips: how that take held the mouth (`jaxtalk.living.posture`). A take further from the
clips' median than `POSTURE_OUTLIER` times the typical take (at least 1 px) is left out: a
tracking fault, not a posture.
"""

from __future__ import annotations

import numpy as np

from jaxtalk import living
from jaxtalk.capture import tracking

#: How many blink sequences a head keeps.
KEEP = 16
#: The eye and brow landmarks of dlib's 68 (each side: eye, brow).
EYES = ((np.arange(36, 42), np.arange(17, 22)), (np.arange(42, 48), np.arange(22, 27)))
#: The blink mask: each eye's outline with its upper lid raised `LID` of the way to the brow, grown
#: by `GROW` and feathered over `FEATHER` pixels (of a 256² crop). With a smaller mask the rendered
#: face's open eye shows at the closing lids' edges, and dlib reads the blink as shallower.
LID = 0.7
GROW = 6.0
FEATHER = 5.0
#: Order of the autoregressive motion model.
ORDER = 3
#: The posture's rest frames: more than `REST_GAP` frames from speech and blinks, at least
#: `REST_MIN` of them in a clip; a clip further from the clips' median than `POSTURE_OUTLIER` × the
#: median distance (at least 1 px) is left out.
REST_GAP, REST_MIN, POSTURE_OUTLIER = 2, 5, 3.0


def eye_mask(landmarks: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) soft weights of the eyes and their lids for crop-space `landmarks` (68, 2)."""
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import ConvexHull
    from skimage.draw import polygon

    scale = shape[0] / 256.0
    inside = np.zeros(shape, bool)
    for eye, brow in EYES:
        e, b = landmarks[eye], landmarks[brow]
        lid = e[[1, 2]] + LID * (b[[1, 3]] - e[[1, 2]])  # the upper lid, raised towards the brow
        pts = np.concatenate([e, lid])
        hull = pts[ConvexHull(pts).vertices]
        rr, cc = polygon(hull[:, 1], hull[:, 0], shape)
        inside[rr, cc] = True
    grow, feather = GROW * scale, FEATHER * scale
    return np.clip(1.0 - (distance_transform_edt(~inside) - grow) / feather, 0.0, 1.0)


def _clearest(durations: np.ndarray, depth: np.ndarray, keep: int) -> np.ndarray:
    """Indices of `keep` blinks spread over the `durations`: the events sorted by duration, split
    into `keep` runs of about equal size, and from each the one whose eyes close the most."""
    order = np.argsort(durations, kind="stable")
    runs = np.array_split(order, min(keep, len(order)))
    return np.array([run[np.argmin(depth[run])] for run in runs if len(run)])


def speech_energy(audio: np.ndarray, rate: int, times: np.ndarray) -> np.ndarray:
    """RMS of the audio in 40 ms windows centred on each frame time."""
    a = np.asarray(audio, np.float64)
    if a.ndim == 2:
        a = a.mean(axis=1)
    half = int(0.02 * rate)
    out = np.zeros(len(times))
    for k, t in enumerate(times):
        c = int(t * rate)
        seg = a[max(0, c - half) : c + half]
        out[k] = np.sqrt(np.mean(seg**2)) if len(seg) else 0.0
    return out


def measure(clips, size: int, *, progress: bool = False) -> living.Idle:
    """The `jaxtalk.living.Idle` of a speaker from processed clips (`clips.Clip`, with their
    landmarks); the blink frames are read again from the clips' videos."""
    import sys

    from jaxtalk.capture.clips import clip_audio, clip_frames, eye_aspect_ratio

    if not clips:
        raise ValueError("idle: no clips to measure")
    fps = float(np.median([c.fps for c in clips]))
    crop_marks = []
    events = []  # (clip index, onset, offset)
    depth = []  # each event's lowest eye aspect ratio, over its clip's median
    partial = 0
    tracked_seconds = 0.0
    for ci, c in enumerate(clips):
        found = c.tracked
        tracked_seconds += found.sum() / c.fps
        ear = eye_aspect_ratio(c.landmarks)
        done, cut = living.blink_events(np.where(found, ear, np.nan), found, c.fps)
        partial += cut
        events += [(ci, on, off) for on, off in done]
        median = np.median(ear[found])
        depth += [float(ear[on : off + 1].min() / median) for on, off in done]
        for i in np.flatnonzero(found)[::5]:
            crop_marks.append(tracking.apply(c.matrices[i], c.landmarks[i]))
    marks = np.median(np.stack(crop_marks), axis=0)
    pivot = marks[30]  # the nose tip
    shape = (size, size)

    blinks = None
    if events:
        mask = eye_mask(marks, shape)
        rows, cols = np.flatnonzero(mask.max(axis=1) > 0), np.flatnonzero(mask.max(axis=0) > 0)
        box = (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
        durations = np.array([(off - on + 1) / clips[ci].fps for ci, on, off in events])
        keep = _clearest(durations, np.array(depth), KEEP)
        by_clip: dict[int, list[int]] = {}
        for k in keep:
            by_clip.setdefault(events[k][0], []).append(int(k))
        kept: dict[int, np.ndarray] = {}
        for n, (ci, ks) in enumerate(sorted(by_clip.items())):
            c = clips[ci]
            frames = clip_frames(c)
            for k in ks:
                _, on, off = events[k]
                seq = [tracking.crop(frames[i], c.matrices[i], size)[box[0] : box[1], box[2] : box[3]]
                       for i in range(on - 1, off + 2)]  # fmt: skip
                kept[k] = np.stack(seq)
            if progress:
                print(f"\rblinks: {n + 1}/{len(by_clip)} clips", end="", file=sys.stderr, flush=True)
        if progress:
            print(file=sys.stderr)
        sequences = tuple(kept[int(k)] for k in keep)
        minutes = tracked_seconds / 60.0
        y0, y1, x0, x1 = box
        blinks = living.Blinks(sequences, box, mask[y0:y1, x0:x1].astype(np.float32),
                             (len(events) + partial) / minutes, durations, fps)  # fmt: skip

    series, speech, energy, speed = [], [], [], []
    for c in clips:
        params = living.motion_params(c.matrices, c.tracked, pivot)
        sp = living.speech_mask(c.phones, c.times)
        series.append(params)
        speech.append(sp)
        try:
            audio, rate = clip_audio(c)
        except ValueError:
            continue
        e, v = nodding(params, audio, rate, c.times)
        energy.append(e)
        speed.append(v)
    motion = living.fit_motion(series, speech, order=ORDER, pivot=pivot, fps=fps)
    posture = take_posture(clips, events)
    stats = {"fps": fps, "clips": len(clips), "tracked_minutes": tracked_seconds / 60.0}
    stats |= motion_stats(series, fps)
    if blinks is not None:
        stats |= {"blink_rate": blinks.rate, "blink_mean_duration": float(np.mean(blinks.durations)),
                  "blinks_complete": len(events), "blinks_cut": partial}  # fmt: skip
    if energy:
        stats["energy_correlation"] = energy_correlation(energy, speed)
    if posture is not None:
        stats["posture_takes"] = len(posture)
        stats["posture_rms_px"] = float(np.sqrt((posture**2).sum(-1).mean()))
    return living.Idle(blinks, motion, shape, stats, posture)


def take_posture(clips, events) -> np.ndarray | None:
    """(N, n, 2) float32: the posture of each take (module docstring) of processed `clips`, whose
    blinks are `events` ((clip, onset, offset) frames); None with fewer than two takes at rest."""
    from scipy.ndimage import binary_dilation

    means = []
    for ci, c in enumerate(clips):
        busy = living.speech_mask(c.phones, c.times)
        for k, on, off in events:
            if k == ci:
                busy[max(on, 0) : off + 1] = True
        rest = ~binary_dilation(busy, iterations=REST_GAP) & c.tracked
        rest &= np.all(np.isfinite(c.points), axis=(1, 2))
        if rest.sum() >= REST_MIN:
            means.append(c.points[rest].mean(axis=0))
    if len(means) < 2:
        return None
    means = np.stack(means)
    away = np.sqrt(((means - np.median(means, axis=0)) ** 2).sum(-1).mean(-1))
    keep = away <= POSTURE_OUTLIER * max(float(np.median(away)), 1.0)
    if keep.sum() < 2:
        return None
    return (means[keep] - means[keep].mean(axis=0)).astype(np.float32)


def nodding(params: np.ndarray, audio: np.ndarray, rate: int, times: np.ndarray):
    """The speech energy (`speech_energy`) and the head's nodding speed, |Δdy| and |Δθ| per frame
    ((n, 2)), at the frames where the speed is known, of one clip's `motion_params`."""
    e = speech_energy(audio, rate, times)
    v = np.abs(np.diff(params[:, [1, 2]], axis=0, prepend=np.nan))
    ok = np.all(np.isfinite(v), axis=1)
    return e[ok], v[ok]


def energy_correlation(energy: list[np.ndarray], speed: list[np.ndarray]) -> dict:
    """Pearson's r of the pooled speech energy with each nodding speed (`nodding` of every clip)."""
    e, v = np.concatenate(energy), np.concatenate(speed)
    return {name: float(np.corrcoef(e, v[:, j])[0, 1]) for j, name in enumerate(("dy_speed", "theta_speed"))}


def motion_stats(series: list[np.ndarray], fps: float) -> dict:
    """RMS translation (px, of the pivot's displacement), RMS rotation (degrees) and the mean
    power of the translation (dx² + dy², px²) and of the rotation (deg²) in 0–1 Hz and 1–4 Hz,
    over clips of (T, 4) `motion_params` (each clip's own mean removed, NaN frames dropped)."""
    trans, rot, p_trans, p_rot = [], [], [], []
    for x in series:
        x = x[np.all(np.isfinite(x), axis=1)]
        if len(x) < 8:
            continue
        x = x - x.mean(axis=0)
        trans.append((x[:, 0] ** 2 + x[:, 1] ** 2).mean())
        deg = np.degrees(x[:, 2])
        rot.append((deg**2).mean())
        p_trans.append(living.band_power(x[:, 0], fps) + living.band_power(x[:, 1], fps))
        p_rot.append(living.band_power(deg, fps))
    p_trans, p_rot = np.mean(p_trans, axis=0), np.mean(p_rot, axis=0)
    return {
        "rms_translation": float(np.sqrt(np.mean(trans))),
        "rms_rotation_deg": float(np.sqrt(np.mean(rot))),
        "translation_power_0_1": float(p_trans[0]),
        "translation_power_1_4": float(p_trans[1]),
        "rotation_power_0_1": float(p_rot[0]),
        "rotation_power_1_4": float(p_rot[1]),
    }
