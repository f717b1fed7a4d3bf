"""Lip tracking against known shapes, and on real video: dlib, dlib averaged, and the
analysis-by-synthesis refinement (`jaxtalk.capture.refine.Refiner`).

**Known shapes.** Every sample of the default head is held out once: its viseme images and
samples split at random into folds of about `--held-out` (`--folds N` takes the first N), each
fold left out of the refiner's references while its samples are warped by the renderer's own warp
onto known shapes: for each, `--frames` frames moving smoothly from the sample's points to a
shape drawn from the head's shape model (0.3 standard deviations a mode). They are given what
GRID's video does to a face: the crop is brought down to the video's own scale (`SOURCE_SCALE`),
noise of 2 levels is added, the frames are coded as one MPEG-1 video at GRID's bit rate for that
area (`BIT_RATE` bits a pixel a second) through ffmpeg and decoded, and brought back up. dlib (one
run), dlib averaged (the default `Tracker`), and the refinement starting from the averaged points
are scored against the known points, pooled over the folds: inner- and outer-lip RMSE (px), the
mean absolute error of the inner-lip gap, and over each sample's frames as a sequence the inner
lips' motion error and motion gain (`Pooled.table`), which no error in the samples' labels moves.

**Still frames.** Where the truth is still: each held-out sample shown for `STILL` frames without
a move, degraded as above (fresh noise on every frame, one MPEG-1 video), then tracked. The
jitter (as on real video, below) is then the tracker's own, with no lip moving under it; the
refinement's references leave the held-out samples out.

**Real video** (``--grid``, GRID s1's folder): the first `--clips` of the fit's held-out sentences,
stabilised onto the head's layout as the builder does: still-frame jitter (the RMS move of the 18
lip points from one frame to the next over frames 2–20 of the leading silence, in the crop's
pixels), whether B, P and M close (the inner gap at their centre frames, as a share of the mouth
width, against AA and AE), and how often the gap agrees with the cavity check
(`tracking.mouth_is_open`); and the same for the averaged tracker's and the congealed
refinement's points smoothed over `build.SMOOTHING` frames, as the builder smooths dlib's.

    python benchmarks/tracking.py [--held-out 24] [--frames 8] [--grid ../shared/data/grid_s1] [--clips 8]
                                  [--folds N] [--real-only | --still-only | --known-only]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np
from skimage.filters import gaussian
from skimage.transform import resize

from jaxtalk import features
from jaxtalk.capture import tracking
from jaxtalk.capture.refine import Refiner
from jaxtalk.head import load_default
from jaxtalk.warp import warp_image

#: The default head's crops are about twice the size of the face in GRID's 360 × 288 video.
SOURCE_SCALE = 0.5
#: GRID's video: about 990 kb/s for 360 × 288 pixels at 25 fps.
BIT_RATE = 990e3 / (360 * 288)
INNER, OUTER = slice(10, 18), slice(0, 10)
#: Frames of each still sequence: the jitter is measured over frames 2–20, as on real video.
STILL = 22


def degrade(frames: np.ndarray, rng: np.random.Generator, folder: Path) -> np.ndarray:
    """`frames` (n, H, W, 3) uint8 as GRID's camera and coder would give them."""
    n, h, w, _ = frames.shape
    small = (round(h * SOURCE_SCALE) // 2 * 2, round(w * SOURCE_SCALE) // 2 * 2)
    low = np.stack([resize(f / 255.0, small, anti_aliasing=True) for f in frames])
    low = np.clip(low * 255 + rng.normal(0, 2.0, low.shape), 0, 255).astype(np.uint8)
    import subprocess

    import imageio_ffmpeg

    exe = imageio_ffmpeg.get_ffmpeg_exe()
    path = folder / "degraded.mpg"
    rate = int(BIT_RATE * small[0] * small[1])
    size = f"{small[1]}x{small[0]}"
    raw = ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", size]
    code = ["-c:v", "mpeg1video", "-b:v", str(rate), "-pix_fmt", "yuv420p", str(path)]
    quiet = [exe, "-v", "error"]
    subprocess.run([*quiet, "-y", *raw, "-r", "25", "-i", "-", *code], input=low.tobytes(), check=True)
    out = subprocess.run([*quiet, "-i", str(path), *raw[:4], "-"], capture_output=True, check=True)
    coded = np.frombuffer(out.stdout, np.uint8).reshape(-1, small[0], small[1], 3)[:n]
    up = np.stack([gaussian(resize(f / 255.0, (h, w), order=1), sigma=0.5, channel_axis=-1) for f in coded])
    return np.clip(up * 255 + 0.5, 0, 255).astype(np.uint8)


def score(points: np.ndarray, truth: np.ndarray, ok: np.ndarray) -> str:
    inner, outer = rmse(points, truth, ok, INNER), rmse(points, truth, ok, OUTER)
    gap = np.mean(np.abs(features.inner_gap(points[ok]) - features.inner_gap(truth[ok])))
    return f"{inner:9.3f} {outer:9.3f} {gap:9.3f}"


def rmse(points: np.ndarray, truth: np.ndarray, ok: np.ndarray, which: slice = INNER) -> float:
    """RMS distance (px) of the points `which` (the inner lips by default) in the frames `ok`."""
    return float(np.sqrt(np.mean(np.sum((points[ok][:, which] - truth[ok][:, which]) ** 2, axis=-1))))


def made_frames(refiner: Refiner, held, head, args, rng) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the references `held`, each moving over `args.frames` frames from its points to a
    shape drawn from the head's model, degraded as GRID's video; and their known points."""
    import tempfile

    model = head.shape_model
    modes = np.asarray(model.components).reshape(model.n_components, -1, 2)
    sd = np.sqrt(np.asarray(model.variances))
    frames, truth = [], []
    for i in held:
        src = refiner.points[i].astype(np.float64)
        goal = src + np.tensordot(rng.normal(size=len(sd)) * sd * 0.3, modes, axes=1)
        for k in range(args.frames):
            dst = src + (goal - src) * (k + 1) / args.frames
            img = np.asarray(warp_image(refiner.images[i] / 255.0, src, dst, anchors=head.anchors))
            frames.append(np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8))
            truth.append(dst)
    with tempfile.TemporaryDirectory() as tmp:
        return degrade(np.stack(frames), rng, Path(tmp)), np.asarray(truth, np.float64)


def dlib_rows(seen: np.ndarray) -> dict:
    rows = {}
    for name, average in (("dlib, one run", False), ("dlib, averaged (default)", True)):
        tracker = tracking.Tracker(average=average)
        t0 = time.perf_counter()
        found = [tracker.landmarks(f) for f in seen]
        fps = len(seen) / (time.perf_counter() - t0)
        ok = np.array([f is not None for f in found])
        pts = np.array([tracking.fdp_points(f) if f is not None else np.full((22, 2), np.nan) for f in found])
        rows[name] = (pts, ok, fps)
    return rows


def refined_row(refiner: Refiner, seen, start, found) -> tuple:
    refiner.refine(seen[found][:2], start[found][:2])  # compiled
    t0 = time.perf_counter()
    out = refiner.refine(seen[found], start[found])
    fps = found.sum() / (time.perf_counter() - t0)
    pts = start.copy()
    pts[found] = out.points
    return pts, found.copy(), fps


AVERAGED = "dlib, averaged (default)"


class Pooled:
    """Rows of the known-shape tables pooled over the folds: each row's points and whether the
    tracker found the face, the known points, and the frames' and seconds' totals."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {}
        self.truth: list[np.ndarray] = []
        self.folds: list[dict[str, float]] = []

    def add(self, rows: dict, truth: np.ndarray) -> None:
        both = np.all([ok for _, ok, _ in rows.values()], axis=0)
        self.truth.append(truth)
        for name, (pts, ok, fps) in rows.items():
            entry = self.rows.setdefault(name, [[], [], 0, 0.0])
            entry[0].append(pts)
            entry[1].append(ok)
            entry[2] += int(ok.sum())
            entry[3] += ok.sum() / fps
        self.folds.append({name: rmse(pts, truth, both) for name, (pts, _, _) in rows.items()})

    def table(self, ratio_of: str, frames: int) -> None:
        """The pooled table, and `ratio_of`'s inner-lip RMSE over the averaged tracker's, by fold.

        Beside the errors, each held-out sample's `frames` frames as a sequence: the inner lips'
        error once each sequence's mean is taken from both the points and the truth (its motion
        error), and the share of the known motion the tracker follows (its motion gain, the
        regression of the found motion on the known). A sample's labels are wrong by about the same
        amount in each of its frames, so neither depends on which labels are taken as the truth."""
        truth = np.concatenate(self.truth)
        rows = {
            name: (np.concatenate(p), np.concatenate(ok), n / max(s, 1e-9))
            for name, (p, ok, n, s) in self.rows.items()
        }
        both = np.all([ok for _, ok, _ in rows.values()], axis=0)
        title = f"{'inner RMSE':>9} {'outer':>9} {'gap err':>9} {'motion err':>10} {'motion gain':>11}"
        print(f"{'':44} {title} {'frames/s':>9}")
        for name, (pts, _, fps) in rows.items():
            err, gain = motion(pts, truth, both, frames)
            print(f"{name:44} {score(pts, truth, both)} {err:10.3f} {gain:11.2f} {fps:9.1f}")
        base = rmse(rows[AVERAGED][0], truth, both)
        pooled = rmse(rows[ratio_of][0], truth, both) / base
        by_fold = [f[ratio_of] / f[AVERAGED] for f in self.folds]
        print(
            f"{ratio_of}, inner-lip RMSE / the averaged tracker's: {pooled:.2f} pooled; by fold "
            + " ".join(f"{r:.2f}" for r in by_fold)
        )


def motion(points: np.ndarray, truth: np.ndarray, ok: np.ndarray, frames: int) -> tuple[float, float]:
    """(motion error, motion gain) of the inner lips over sequences of `frames` frames
    (`Pooled.table`); a sequence with a frame not in `ok` is left out."""
    keep = ok.reshape(-1, frames).all(axis=1)
    p = points.reshape(-1, frames, *points.shape[1:])[keep][:, :, INNER]
    t = truth.reshape(-1, frames, *truth.shape[1:])[keep][:, :, INNER]
    dp, dt = p - p.mean(axis=1, keepdims=True), t - t.mean(axis=1, keepdims=True)
    return float(np.sqrt(np.mean(np.sum((dp - dt) ** 2, axis=-1)))), float((dp * dt).sum() / (dt * dt).sum())


def known_shapes(args, head, congealed: Refiner) -> None:
    """Every sample held out once: the samples split into folds of about `args.held_out`, each
    fold's frames tracked and refined against the other samples (`--folds` takes the first few);
    the tables pool every fold's frames."""
    rng = np.random.default_rng(args.seed)
    everything = Refiner(head, reference="nearest")
    n = len(everything.images)
    parts = np.array_split(rng.permutation(n), max(1, round(n / args.held_out)))[: args.folds]
    first, second = Pooled(), Pooled()
    congealed_row = f"refined (appearance, congealed ×{args.congeal})"
    found_share = []
    for held in parts:
        without = tuple(int(i) for i in held)
        rest = np.setdiff1d(np.arange(n), held)
        seen, truth = made_frames(everything, held, head, args, rng)
        rows = dlib_rows(seen)
        start, found, _ = rows[AVERAGED]
        found_share.append(found)
        for reference in ("appearance", "nearest"):
            refiner = Refiner(head, reference=reference, without=without)
            rows[f"refined ({reference})"] = refined_row(refiner, seen, start, found)
        refiner = Refiner(head, without=without, congeal=args.congeal)
        rows[congealed_row] = refined_row(refiner, seen, start, found)
        first.add(rows, truth)

        # the samples' points congealed first, every sample's against the rest: the known points
        # of a frame are then its sample's congealed ones
        seen, truth = made_frames(congealed, held, head, args, rng)
        rows = dlib_rows(seen)
        start, found, _ = rows[AVERAGED]
        rows[congealed_row] = refined_row(congealed.subset(rest), seen, start, found)
        second.add(rows, truth)
    held_out, share = sum(len(h) for h in parts), np.concatenate(found_share).mean() * 100
    print(f"Known shapes: {held_out} held-out samples in {len(parts)} folds × {args.frames} frames, "
          f"degraded as GRID's video; dlib found the face in {share:.0f} %")  # fmt: skip
    first.table(congealed_row, args.frames)
    print(f"\nThe same, the samples' points congealed ({args.congeal} rounds) and taken as the known ones:")
    second.table(congealed_row, args.frames)


def still_frames(args, congealed: Refiner) -> None:
    rng = np.random.default_rng(args.seed + 1)
    held = rng.choice(len(congealed.images), args.held_out, replace=False)
    refiner = congealed.subset(np.setdiff1d(np.arange(len(congealed.images)), held))
    pulled = copy.copy(refiner)
    pulled.temporal = args.temporal
    kinds = ("dlib, one run", "dlib, averaged (default)", f"refined, congealed ×{args.congeal}",
             f"refined, congealed ×{args.congeal}, temporal {args.temporal:g}")  # fmt: skip
    still = {k: [] for k in kinds}
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for i in held:
            seen = degrade(np.repeat(congealed.images[i][None], STILL, axis=0), rng, Path(tmp))
            rows = dlib_rows(seen)
            start, found, _ = rows["dlib, averaged (default)"]
            if not found.all():
                continue
            pts = {k: rows[k][0] for k in kinds[:2]}
            pts[kinds[2]] = refiner.refine(seen, start).points
            pts[kinds[3]] = pulled.refine(seen, start, frames=np.arange(STILL)).points
            for kind, p in pts.items():
                still[kind].append(jitter(p))
    print(f"Still frames: {len(still[kinds[0]])} held-out samples, each shown still for {STILL} frames "
          "and degraded as GRID's video")  # fmt: skip
    base = np.mean(still[kinds[1]])
    print(f"{'':44} {'jitter px':>9} {'/ averaged':>10}")
    for kind in kinds:
        print(f"{kind:44} {np.mean(still[kind]):9.3f} {np.mean(still[kind]) / base:10.2f}")


def jitter(points: np.ndarray) -> float:
    """RMS move of the lip points from one frame to the next over frames 2–20 (px)."""
    p = points[2:20, :18]
    return float(np.sqrt(np.mean(np.sum(np.diff(p, axis=0) ** 2, axis=-1))))


def real_video(args, head, congealed: Refiner) -> None:
    from jaxtalk.capture import build
    from jaxtalk.capture.clips import read_frames
    from jaxtalk.speech import grid_transcript

    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    size = head.size[0]
    names = head.fitted.info["held_out"][: args.clips]
    averaged, single = tracking.Tracker(), tracking.Tracker(average=False)
    refiners = {
        "refined": Refiner(head),
        f"refined, congealed ×{args.congeal}": congealed,
        f"refined, congealed ×{args.congeal}, temporal {args.temporal:g}": copy.copy(congealed),
    }
    refiners[f"refined, congealed ×{args.congeal}, temporal {args.temporal:g}"].temporal = args.temporal
    smoothed = ("dlib, averaged, smoothed", f"refined, congealed ×{args.congeal}, smoothed")
    kinds = ("dlib, one run", "dlib, averaged (default)", *refiners, *smoothed)
    still = {k: [] for k in kinds}
    centres = {k: {"closed": [], "open": [], "agree": []} for k in kinds}
    spent = dict.fromkeys(kinds, 0.0)
    count = 0
    for name in names:
        path = Path(args.grid) / "video" / f"{name}.mpg"
        if not path.exists():
            print(f"skipped {name}: no {path}")
            continue
        clip, _ = build.process_clip(path, grid_transcript(name), averaged, reference, size)
        frames, _ = read_frames(path)
        found = clip.tracked
        idx = np.flatnonzero(found)
        count += len(idx)
        crops = np.stack([tracking.crop(frames[i], clip.matrices[i], size) for i in idx])
        t0 = time.perf_counter()
        one, _ = single.track(frames)
        spent["dlib, one run"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        averaged.track(frames)
        spent["dlib, averaged (default)"] += time.perf_counter() - t0
        pts = {}
        for kind, lm in (("dlib, one run", one), ("dlib, averaged (default)", clip.landmarks)):
            raw = tracking.fdp_points(lm)
            pts[kind] = np.stack([tracking.apply(clip.matrices[i], raw[i]) for i in idx])
        for kind, refiner in refiners.items():
            t0 = time.perf_counter()
            pts[kind] = refiner.refine(crops, pts["dlib, averaged (default)"], frames=idx).points
            spent[kind] += time.perf_counter() - t0
        # the build smooths dlib's points over time (zero phase, `build.SMOOTHING` frames) before it
        # uses them: the same, for the averaged tracker's and the congealed refinement's
        for kind, of in zip(smoothed, ("dlib, averaged (default)", kinds[3]), strict=True):
            t0 = time.perf_counter()
            full = np.full((len(found), *pts[of].shape[1:]), np.nan)
            full[idx] = pts[of]
            pts[kind] = tracking.smooth_zero_phase(full, found, build.SMOOTHING)[idx]
            spent[kind] = spent[of] + time.perf_counter() - t0
        phones = [(p.label, 0.5 * (p.start + p.end)) for p in clip.phones]
        frame_of = {int(i): k for k, i in enumerate(idx)}
        for kind, p in pts.items():
            if len(idx) > 20 and idx[20] == 20:
                still[kind].append(jitter(p))
            for label, t in phones:
                k = frame_of.get(round(t * clip.fps))
                if k is None or label not in ("B", "P", "M", "AA", "AE"):
                    continue
                says_open = tracking.mouth_is_open(crops[k], p[k])
                closed = tracking.close_inner_lips(p[k]) if says_open is False else p[k]
                ratio = float(features.inner_gap(closed) / features.mouth_width(closed))
                centres[kind]["closed" if label in "BPM" else "open"].append(ratio)
                raw_open = float(features.inner_gap(p[k]) / features.mouth_width(p[k])) > 0.08
                if says_open is not None:
                    centres[kind]["agree"].append(raw_open == says_open)
    print(f"Real video: {len(still[kinds[0]])} GRID s1 held-out sentences, {count} frames")
    head_row = f"{'jitter px':>9} {'B P M gap':>10} {'AA AE gap':>10} {'gap = cavity':>13} {'frames/s':>9}"
    print(f"{'':34} {head_row}")
    for kind in kinds:
        c = centres[kind]
        fps = count / max(spent[kind], 1e-9)
        gaps = f"{np.median(c['closed']):10.3f} {np.median(c['open']):10.3f}"
        print(f"{kind:34} {np.mean(still[kind]):9.3f} {gaps} {100 * np.mean(c['agree']):12.0f} % {fps:9.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--held-out", type=int, default=24, help="samples held out at once (a fold)")
    ap.add_argument("--folds", type=int, default=None, help="the known shapes' first N folds (default: all)")
    ap.add_argument("--frames", type=int, default=8, help="frames per held-out sample")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", help="GRID s1's folder (video/, align/): the real-video measures")
    ap.add_argument("--clips", type=int, default=8, help="held-out sentences of the real-video measures")
    ap.add_argument("--real-only", action="store_true", help="only the real-video measures")
    ap.add_argument("--still-only", action="store_true", help="only the still frames")
    ap.add_argument("--known-only", action="store_true", help="only the known shapes")
    ap.add_argument("--congeal", type=int, default=2, help="rounds of congealing the samples' points")
    ap.add_argument("--temporal", type=float, default=1.0, help="the temporal pull's weight of one row")
    args = ap.parse_args()
    head = load_default()
    # every sample's points congealed against the others: the same for every part (its folds are
    # seeded), and no part changes it, so it is congealed once
    congealed = Refiner(head, congeal=args.congeal)
    if args.still_only:
        still_frames(args, congealed)
        return
    if args.known_only:
        known_shapes(args, head, congealed)
        return
    if not args.real_only:
        known_shapes(args, head, congealed)
        print()
        still_frames(args, congealed)
    if args.grid:
        print()
        real_video(args, head, congealed)


if __name__ == "__main__":
    main()
