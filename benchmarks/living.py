"""The living face against the recordings: blinks, head motion and steadiness of rendered GRID s1
sentences, measured as the real videos are.

    python benchmarks/living.py --grid ../shared/data/grid_s1 [--sentences 32] [--seeds 4] [--head H]

For each sentence held out from the shipped fit: track the real video (dlib) and stabilise it as
the head builder does; render it from its own audio and alignment with the default head
(``motion natural``, ``blinks on``), once per seed; then track the rendered frames with the same
tracker and stabilise them the same way. From both, by the same functions:

- blinks (`jaxtalk.living.blink_events` on the eye aspect ratio): rate per minute of tracked video
  and mean duration. The real figures are the whole corpus' too (the head's ``idle.npz`` stats,
  160 sentences), since 32 three-second clips hold few blinks;
- head motion (`jaxtalk.living.motion_params` of the stabilising transforms, each clip's own mean
  removed): RMS translation (px of the crop) and rotation (degrees), and the power of the
  translation and rotation in 0–1 Hz and 1–4 Hz;
- steadiness: the mean |change| of a pixel from one frame to the next away from the mouth (outside
  its box widened by 30 px, 0–255), as in `benchmarks/fidelity.py`;
- lip-point error: the RMS distance of the 22 points tracked in the rendered frames (after their
  own stabilisation: the motion compensated) from the real ones, for the moving render and for
  the still one (``--motion still --blinks off``) of seed 0.

The rendered videos are measured twice: from what the renderer applied (the blinks it placed,
their durations counted as `blink_events` counts them, and its poses, through the same
`motion_params`), and by tracking the rendered frames as the real ones are, which adds what dlib
reads into a rendered face: the tracked pose of the still render is printed as that floor.

Also the correlation of the head's nodding speed (|Δdy|, |Δθ| per frame) with the speech energy
on the real clips: speech-linked motion is added only where the data shows one.
Needs the capture extra (dlib). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import itertools
import time
import warnings
from pathlib import Path

import numpy as np

from jaxtalk import living, render
from jaxtalk.capture import build, tracking
from jaxtalk.capture import living as capture_living
from jaxtalk.head import Head, load_default
from jaxtalk.speech import Utterance, grid_transcript, read_audio


def away_from_mouth(head: Head, margin: int = 30) -> np.ndarray:
    pts = head.stack_points().reshape(-1, 2)
    h, w = head.size
    x0, y0 = np.maximum(pts.min(axis=0) - margin, 0).astype(int)
    x1, y1 = np.minimum(pts.max(axis=0) + margin, [w - 1, h - 1]).astype(int)
    away = np.ones(head.size, bool)
    away[y0 : y1 + 1, x0 : x1 + 1] = False
    return away


def steadiness(frames, away: np.ndarray) -> list[float]:
    return [float(np.abs(a[away].astype(np.float32) - b[away]).mean()) for a, b in itertools.pairwise(frames)]


class Measured:
    """Blink events, motion series and tracked points of a set of videos."""

    def __init__(self) -> None:
        self.blinks: list[float] = []  # durations, s
        self.cut = 0
        self.minutes = 0.0
        self.motion: list[np.ndarray] = []
        self.steady: list[float] = []

    def add(self, landmarks, found, matrices, fps: float, pivot) -> None:
        ear = build.eye_aspect_ratio(landmarks)
        done, cut = living.blink_events(np.where(found, ear, np.nan), found, fps)
        self.blinks += [(off - on + 1) / fps for on, off in done]
        self.cut += cut
        self.minutes += found.sum() / fps / 60.0
        self.motion.append(living.motion_params(matrices, found, pivot))

    def add_applied(self, anim, blinks, n_frames: int, fps: float, pivot) -> None:
        """What the renderer put into a video: its blinks (a sequence's duration is its frames
        less the open one before and after, as `blink_events` counts) and its poses."""
        for first, k in anim.blinks:
            length = len(blinks.sequences[k])
            if first + length <= n_frames:
                self.blinks.append((length - 2) / blinks.fps)
            else:
                self.cut += 1
        self.minutes += n_frames / fps / 60.0
        self.motion.append(living.motion_params(np.linalg.inv(anim.poses), np.ones(n_frames, bool), pivot))

    def figures(self, fps: float) -> dict:
        out = capture_living.motion_stats(self.motion, fps)
        out["blink_rate"] = (len(self.blinks) + self.cut) / self.minutes
        out["blink_mean_duration"] = float(np.mean(self.blinks)) if self.blinks else float("nan")
        out["steadiness"] = float(np.mean(self.steady)) if self.steady else float("nan")
        return out


def track_rendered(tracker, frames, reference, size):
    landmarks, found = tracker.track(frames)
    mats = tracking.stabilising_transforms(landmarks, found, reference)
    return landmarks, found, mats


def points_of(landmarks, found, mats) -> np.ndarray:
    raw = tracking.smooth_zero_phase(tracking.fdp_points(landmarks), found, 3)
    out = np.full(raw.shape, np.nan)
    for i in np.flatnonzero(found):
        out[i] = tracking.apply(mats[i], raw[i])
    return out


def main() -> None:
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=Path, required=True, help="the GRID s1 folder (video/, align/)")
    ap.add_argument("--sentences", type=int, default=None, help="the first N held-out sentences")
    ap.add_argument("--seeds", type=int, default=4, help="renders of each sentence (default 4)")
    ap.add_argument("--head", type=Path, help="a head folder with idle.npz (default: shipped)")
    args = ap.parse_args()
    head = Head.load(args.head) if args.head else load_default()
    if head.idle is None or head.idle.motion is None or head.idle.blinks is None:
        ap.error("the head has no blinks and head motion (idle.npz): python -m jaxtalk.capture idle")
    size = head.size[0]
    names = head.fitted.info["held_out"][: args.sentences]
    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    pivot = head.idle.motion.pivot
    tracker = tracking.Tracker()
    synth = render.Synthesiser(head)
    away = away_from_mouth(head)
    real, moving, applied, floor = Measured(), Measured(), Measured(), Measured()
    still_steady: list[float] = []
    lip_error = {"moving": [], "still": []}
    energy, nod = [], []
    fps = 25.0
    t0 = time.perf_counter()
    for k, name in enumerate(names):
        path = args.grid / "video" / f"{name}.mpg"
        clip, _ = build.process_clip(path, grid_transcript(name), tracker, reference, size)
        fps = clip.fps
        frames, _ = build.read_frames(path)
        real.add(clip.landmarks, clip.tracked, clip.matrices, fps, pivot)
        kept = [(f, m) for f, m, ok in zip(frames, clip.matrices, clip.tracked, strict=True) if ok]
        crops = [tracking.crop(f, m, size) for f, m in kept]
        real.steady += steadiness(crops, away)
        audio, rate = read_audio(path)
        utt = Utterance(audio=audio, sample_rate=rate, phones=clip.phones, words=clip.words, source=name)
        e, v = capture_living.nodding(real.motion[-1], audio, rate, clip.times)
        energy.append(e)
        nod.append(v)
        p = render.plan(utt, head, fps=fps)
        still = np.stack(list(synth.frames(p)))
        still_steady += steadiness(list(still), away)
        lm0, found0, mats0 = track_rendered(tracker, still, reference, size)
        floor.add(lm0, found0, mats0, fps, pivot)
        for seed in range(args.seeds):
            anim = living.animate(head.idle, utt.phones, p.times, fps, seed=seed)
            shown = np.stack(list(living.apply(list(still), anim, head.idle, fps)))
            applied.add_applied(anim, head.idle.blinks, len(shown), fps, pivot)
            lm, found, mats = track_rendered(tracker, shown, reference, size)
            moving.add(lm, found, mats, fps, pivot)
            moving.steady += steadiness(list(shown), away)
            if seed == 0:
                tracked = {"moving": (lm, found, mats), "still": (lm0, found0, mats0)}
                for key, (marks, ok_frames, stab) in tracked.items():
                    pts = points_of(marks, ok_frames, stab)
                    n = min(len(pts), len(clip.points))
                    d = np.linalg.norm(pts[:n] - clip.points[:n], axis=-1)
                    ok = np.all(np.isfinite(d), axis=1) & clip.tracked[:n]
                    lip_error[key] += list(np.sqrt((d[ok] ** 2).mean(axis=1)))
        print(f"\r{k + 1}/{len(names)} {name}", end="", flush=True)
    print(f"\n{len(names)} held-out sentences × {args.seeds} seeds, {time.perf_counter() - t0:.0f} s\n")
    r, s, a = real.figures(fps), moving.figures(fps), applied.figures(fps)
    corpus = head.idle.stats
    rows = [
        ("blink rate, per minute", "blink_rate", 0.20),
        ("mean blink duration, s", "blink_mean_duration", 0.20),
        ("RMS translation, px", "rms_translation", 0.25),
        ("RMS rotation, degrees", "rms_rotation_deg", 0.25),
        ("translation power 0–1 Hz, px²", "translation_power_0_1", 0.25),
        ("translation power 1–4 Hz, px²", "translation_power_1_4", 0.25),
        ("rotation power 0–1 Hz, deg²", "rotation_power_0_1", 0.25),
        ("rotation power 1–4 Hz, deg²", "rotation_power_1_4", 0.25),
    ]
    print("| figure | corpus (160 clips) | real, these clips | rendered: applied | applied / corpus "
          "| rendered: tracked | tracked / corpus | target |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for label, key, tol in rows:
        c = corpus.get(key, float("nan"))
        print(f"| {label} | {c:.4g} | {r[key]:.4g} | {a[key]:.4g} | {a[key] / c:.2f} | {s[key]:.4g} "
              f"| {s[key] / c:.2f} | within {tol:.0%} |")  # fmt: skip
    print(f"\nblinks: {len(real.blinks)} whole + {real.cut} cut in {real.minutes:.2f} min real; "
          f"{len(applied.blinks)} + {applied.cut} placed and {len(moving.blinks)} + {moving.cut} found by "
          f"the tracker in {moving.minutes:.2f} min rendered")  # fmt: skip
    f = floor.figures(fps)
    print(f"\ntracked pose of the still render (the tracker's floor): {f['rms_translation']:.3f} px, "
          f"{f['rms_rotation_deg']:.3f}° RMS; power 0–1 / 1–4 Hz {f['translation_power_0_1']:.4f} / "
          f"{f['translation_power_1_4']:.4f} px², {f['rotation_power_0_1']:.4f} / "
          f"{f['rotation_power_1_4']:.4f} deg²")  # fmt: skip
    print("\nsteadiness away from the mouth (0–255, mean |change| per frame; target 1.5–3.5):")
    print(f"  real stabilised {r['steadiness']:.2f}, rendered still {np.mean(still_steady):.2f}, "
          f"rendered living {s['steadiness']:.2f}")  # fmt: skip
    print("\nlip points tracked in the rendered frames against the real ones (RMS px, motion compensated):")
    print(f"  still {np.mean(lip_error['still']):.2f}, living {np.mean(lip_error['moving']):.2f}")
    r = capture_living.energy_correlation(energy, nod)
    print(f"\ncorrelation with the speech energy (real clips): |Δdy| r = {r['dy_speed']:.3f}, "
          f"|Δθ| r = {r['theta_speed']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
