"""Fidelity against real video: resynthesise held-out GRID s1 sentences and compare frame by frame.

For each sentence held out from the shipped fit (its list is in the fitted parameters' ``info``):
read the real video, force-align its transcript, track and stabilise it exactly as the head
builder does (the same reference layout, so real crops and the head's images share pose and
scale); render the sentence from its own audio and phone alignment with the default head in each
mode; then compare, in the mouth region of the stabilised crop, the synthetic frame with the real
one, on the speech frames (from the first spoken phone to the last, tracked): SSIM (scikit-image's
metric, averaged over frames), PSNR (from the mean squared error pooled over all frames: the
head's images are frames of this corpus, so a frame can equal one exactly and a per-frame PSNR
would be infinite), the RMS distance between the rendered lip points and the tracked ones (22
points, pixels, no offset removed, and again less each sentence's mean error: how the lips move,
whatever their posture); the articulation gain (the standard deviation of the rendered
inner-lip opening over the speaker's) and the mean-opening ratio; the mouth's sharpness (variance
over the box of the frame's Laplacian of grey levels) over the real frames'; and the colour
flicker: the mean change of the mean colour (the largest of R, G, B, 0–255) from one frame to the
next, of the upper face (from below the eyes to the nose's tip) and of the mouth region. Away from
the mouth (outside its box widened by 30 px) it also measures how steady each video is: the mean
absolute change of a pixel from one frame to the next (0–255), real frames included. A real head
keeps still there but for camera noise and small movements; a synthetic one changes wherever two
images differ.

    python benchmarks/fidelity.py --grid ../shared/data/grid_s1 [--sentences 32] [--out fidelity/] [--head H]

Writes, for the first sentence tracked in every frame, ``side-by-side.mp4`` (real | fitted
coarticulated, with the real audio) and ``frames.png`` (a contact sheet: real above, synthetic
below) into ``--out``.
Needs the capture extra (dlib).
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
from skimage.color import rgb2gray
from skimage.filters import laplace
from skimage.metrics import structural_similarity

from jaxtalk import _io, features, living, render
from jaxtalk.capture import build, tracking
from jaxtalk.head import Head, load_default
from jaxtalk.speech import Utterance, grid_transcript, read_audio

# fmt: off
ROWS = (  # (name, mode, params, context correction, triphone units, articulation restored, posture)
    ("samples, fitted, context, units, articulation restored", "samples", None, True, True, True, False),
    ("the same, in a recorded take's posture (living.posed)", "samples", None, True, True, True, True),
    ("samples, fitted, context, articulation restored", "samples", None, True, False, True, False),
    ("samples, fitted, articulation restored", "samples", None, False, False, True, False),
    ("samples, fitted", "samples", None, False, False, False, False),
    ("coarticulated, fitted, context, units, articulation restored", "coarticulated", None,
     True, True, True, False),
    ("coarticulated, fitted, context, articulation restored", "coarticulated", None,
     True, False, True, False),
    ("coarticulated, fitted, articulation restored", "coarticulated", None, False, False, True, False),
    ("coarticulated, fitted", "coarticulated", None, False, False, False, False),
    ("coarticulated, default parameters", "coarticulated", "uniform", False, False, False, False),
    ("paper (§6.1), fitted", "paper", None, False, False, False, False),
    ("linear", "linear", None, False, False, False, False),
    ("crossfade", "crossfade", None, False, False, False, False),
    ("nearest", "nearest", None, False, False, False, False),
)
# fmt: on
#: The rows of a head that keeps its footage (``capture footage``): its takes played in runs, on a
#: background take in that take's posture (the footage mode), or on the still face; the last
#: field is `still`.
FOOTAGE_ROWS = (
    ("footage, on a background take, in its posture", "footage", None, True, True, True, False, False),
    ("footage, on the still face", "footage", None, True, True, True, False, True),
)


def shapes_of(mode: str, p: render.Plan, points: np.ndarray) -> np.ndarray:
    """(T, 22, 2) the lip points a mode shows at each frame."""
    if mode in ("samples", "coarticulated", "paper"):
        return p.targets
    if mode == "nearest":
        return points[p.nearest]
    w = p.weight[:, None, None]
    return (1 - w) * points[p.v0] + w * points[p.v1]


def mouth_box(head, margin: int = 12) -> tuple[slice, slice]:
    pts = head.stack_points().reshape(-1, 2)
    h, w = head.size
    x0, y0 = np.maximum(pts.min(axis=0) - margin, 0).astype(int)
    x1, y1 = np.minimum(pts.max(axis=0) + margin, [w - 1, h - 1]).astype(int)
    return slice(y0, y1 + 1), slice(x0, x1 + 1)


def main() -> None:
    # ffmpeg and the aligner are started with subprocess (fork + exec at once): JAX's warning does
    # not apply, and printed once per sentence it buries the progress
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=Path, required=True, help="the GRID s1 folder (video/, align/)")
    ap.add_argument("--sentences", type=int, default=None, help="the first N held-out sentences")
    ap.add_argument("--out", type=Path, default=Path("fidelity"))
    ap.add_argument("--head", type=Path, help="a head folder with fitted parameters (default: shipped)")
    args = ap.parse_args()
    head = Head.load(args.head) if args.head else load_default()
    if head.fitted is None:
        ap.error(f"--head: {args.head} has no fitted parameters (coarticulation.npz), so no held-out list")
    size = head.size[0]
    names = head.fitted.info["held_out"][: args.sentences]
    tracker = tracking.Tracker()
    # the real frames are stabilised onto the head's own layout: its first anchors are the reference
    # points the builder tracked every video onto (a head from one take has its own)
    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    stack = head.stack_points()
    rows_y, cols_x = mouth_box(head)
    rows = ROWS + (FOOTAGE_ROWS if head.footage is not None else ())
    synths = {mode: render.Synthesiser(head, mode=mode) for mode in {r[1] for r in rows}}
    keys = ("ssim", "mse", "px", "px_own", "gap", "gap_real", "sharp")
    scores = {name: {key: [] for key in keys} for name, *_ in rows}
    away = np.ones(head.size, bool)
    wide_y, wide_x = mouth_box(head, margin=30)
    away[wide_y, wide_x] = False
    # the upper face: from below the eyes to the nose's tip, between the outer eye corners
    eyes, nose = head.anchors[:4], head.anchors[4:8]
    upper = (slice(int(eyes[:, 1].max()) + 6, int(nose[:, 1].max())), slice(int(eyes[0, 0]), int(eyes[3, 0])))
    steady = {name: [] for name in ("real", *(r for r, *_ in rows))}  # per-pair mean changes
    flicker = {name: {"upper": [], "mouth": []} for name in steady}
    real_sharp = []
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    example_written = ""
    for k, name in enumerate(names):
        path = args.grid / "video" / f"{name}.mpg"
        clip, _ = build.process_clip(path, grid_transcript(name), tracker, reference, size)
        frames, _ = build.read_frames(path)
        audio, rate = read_audio(path)
        utt = Utterance(audio=audio, sample_rate=rate, phones=clip.phones, words=clip.words, source=name)
        real = [tracking.crop(f, m, size) if ok else None
                for f, m, ok in zip(frames, clip.matrices, clip.tracked, strict=True)]  # fmt: skip
        speech = _speech_frames(clip)
        for i in range(1, len(real)):
            if real[i] is not None and real[i - 1] is not None:
                steady["real"].append(_change(real[i - 1], real[i], away))
        _flicker(flicker["real"], [r for r in real if r is not None], upper, (rows_y, cols_x))
        real_sharp += [_sharpness(real[i], (rows_y, cols_x)) for i in range(len(real)) if speech[i]]
        for row, mode, params, context, units, restore, posture, *still in rows:
            p = render.plan(utt, head, params=params, context=context, units=units, articulation=restore)
            if posture:  # as `render_utterance` does with the head moving: the seed is the sentence's
                p = living.posed(p, head.idle, utt.phones, seed=k)
            still = bool(still and still[0])
            synth = np.stack(list(synths[mode].frames(p, seed=k, still=still)))
            shown = (
                synths[mode].shown(p, seed=k, still=still) if mode == "footage" else shapes_of(mode, p, stack)
            )
            n = min(len(synth), len(real))
            errors = []  # the speech frames' point errors, for the error about the sentence's own mean
            steady[row] += [_change(synth[i - 1], synth[i], away) for i in range(1, len(synth))]
            _flicker(flicker[row], list(synth), upper, (rows_y, cols_x))
            for i in range(n):
                if real[i] is None or not speech[i]:
                    continue
                a, b = real[i][rows_y, cols_x], synth[i][rows_y, cols_x]
                scores[row]["ssim"].append(structural_similarity(a, b, channel_axis=2, data_range=255))
                scores[row]["mse"].append(np.mean((a.astype(np.float64) - b) ** 2))
                d = np.linalg.norm(shown[i] - clip.points[i], axis=-1)
                scores[row]["px"].append(np.sqrt(np.mean(d**2)))
                errors.append(shown[i] - clip.points[i])
                scores[row]["gap"].append(float(features.inner_gap(shown[i])))
                scores[row]["gap_real"].append(float(features.inner_gap(clip.points[i])))
                scores[row]["sharp"].append(_sharpness(synth[i], (rows_y, cols_x)))
            if errors:  # less the sentence's mean error: how the lips move, whatever their posture
                e = np.stack(errors) - np.mean(errors, axis=0)
                scores[row]["px_own"] += list(np.sqrt(np.mean(np.sum(e**2, axis=-1), axis=-1)))
            if not example_written and row == ROWS[0][0] and clip.tracked.all():
                write_examples(args.out, real[:n], synth[:n], utt)
                example_written = name
        print(f"\r{k + 1}/{len(names)} {name}", end="", flush=True)
    print(f"\nexamples of {example_written} in {args.out}")
    box = f"{cols_x.stop - cols_x.start}×{rows_y.stop - rows_y.start}"
    print(f"\n{len(names)} held-out sentences, {len(scores[ROWS[0][0]]['ssim'])} speech frames each row, "
          f"{time.perf_counter() - t0:.0f} s; mouth region {box} px")  # fmt: skip
    print()
    print("| synthesis | SSIM | PSNR dB | lip points RMSE px | the same, less each sentence's mean "
          "| opening r | gain | mean opening | sharpness |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    sharp_real = float(np.mean(real_sharp))
    for row, *_ in rows:
        s = scores[row]
        psnr = 10 * np.log10(255.0**2 / np.mean(s["mse"]))  # pooled: a frame can equal its image exactly
        gap, gap_real = np.array(s["gap"]), np.array(s["gap_real"])
        r = np.corrcoef(gap, gap_real)[0, 1]
        print(f"| {row} | {np.mean(s['ssim']):.3f} | {psnr:.2f} | {np.mean(s['px']):.2f} "
              f"| {np.mean(s['px_own']):.2f} | {r:.3f} "
              f"| {gap.std() / gap_real.std():.2f} | {gap.mean() / gap_real.mean():.2f} "
              f"| {np.mean(s['sharp']) / sharp_real:.2f} |")  # fmt: skip
    print("\ncolour flicker: mean change of the region's mean colour from frame to frame (0–255)")
    print("| frames | upper face | mouth |")
    print("|---|---|---|")
    for row, f in flicker.items():
        print(f"| {row} | {np.mean(f['upper']):.2f} | {np.mean(f['mouth']):.2f} |")
    share = f"{away.mean() * 100:.0f} % of the frame"
    print(f"\nsteadiness away from the mouth ({share}): mean |change| from frame to frame, 0–255")
    print("| frames | mean | 99th percentile |")
    print("|---|---|---|")
    for row, values in steady.items():
        print(f"| {row} | {np.mean(values):.2f} | {np.percentile(values, 99):.2f} |")


def _speech_frames(clip) -> np.ndarray:
    """(T,) True on the tracked frames from the first spoken phone's start to the last's end."""
    spoken = [p for p in clip.phones if p.label != "SIL"]
    t = clip.times
    if not spoken:
        return np.zeros(len(t), bool)
    return (t >= spoken[0].start) & (t <= spoken[-1].end) & clip.tracked


def _sharpness(frame: np.ndarray, box: tuple[slice, slice]) -> float:
    """Variance over `box` of the Laplacian of a uint8 frame's grey levels (0–255). The Laplacian
    is taken over the whole frame: taken over the cropped box, an edge lying along the box's
    border is doubled by the border's reflection, and the figure then depends on where the box
    happens to cut the collar."""
    return float(np.var(laplace(rgb2gray(frame) * 255.0)[box]))


def _flicker(into: dict, frames: list, upper, mouth) -> None:
    """Append the mean frame-to-frame change of the upper face's and the mouth's mean colour."""
    for key, (ys, xs) in (("upper", upper), ("mouth", mouth)):
        means = np.array([f[ys, xs].reshape(-1, 3).mean(axis=0) for f in frames])
        if len(means) > 1:
            into[key].append(float(np.abs(np.diff(means, axis=0)).max(axis=1).mean()))


def _change(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """Mean absolute change (0–255) between two uint8 frames at the pixels `where`."""
    return float(np.abs(a[where].astype(np.float32) - b[where]).mean())


def write_examples(folder: Path, real: list, synth: np.ndarray, utt) -> None:
    """Side-by-side video (real | synthetic, real audio) and a contact sheet of every third frame."""
    blank = np.zeros_like(synth[0])
    pairs = [
        np.concatenate([r if r is not None else blank, s], axis=1) for r, s in zip(real, synth, strict=True)
    ]
    render.write_video(folder / "side-by-side.mp4", pairs, utt.audio, utt.sample_rate, overwrite=True)
    picks = list(range(0, len(pairs), 3))[:24]
    top = np.concatenate(
        [(real[i] if real[i] is not None else blank)[100:240, 50:206] for i in picks], axis=1
    )
    bottom = np.concatenate([synth[i][100:240, 50:206] for i in picks], axis=1)
    _io.write_png(folder / "frames.png", np.concatenate([top, bottom], axis=0))


if __name__ == "__main__":
    main()
