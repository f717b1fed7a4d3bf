"""How close could any choice of the head's samples come to the real video? An oracle's ceiling.

For held-out GRID s1 sentences (tracked and stabilised as `benchmarks/fidelity.py` does), every
speech frame is compared with every sample of the phones around it (those of the phone it falls
in and its neighbours), each warped onto the frame's *tracked* shape: the best mouth-region SSIM
over them is what a renderer with perfect lip shapes and a perfect selection would reach with
this head. It also reports the best sample left unwarped, and the renderer itself (the samples
and coarticulated modes: their own selection, warp and blend) given the tracked shapes in place of
the coarticulated ones, beside the same modes as they render: the split of the renderer's SSIM
loss between the lip shapes it predicts and the images it makes of them. Two more rows split the
shapes' error in two: the renderer's shapes moved by the sentence's mean error (its posture, which
its text cannot tell), and the converse, the tracked shapes moved to the renderer's mean (the
speaker's own motion, about the posture the renderer gives every sentence).

    python benchmarks/fidelity_ceiling.py --grid ../shared/data/grid_s1 [--sentences 8]

Needs the capture extra (dlib).
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from pathlib import Path

import numpy as np
from fidelity import _speech_frames, mouth_box
from skimage.metrics import structural_similarity

from jaxtalk import phones, render, warp
from jaxtalk.capture import build, tracking
from jaxtalk.head import load_default
from jaxtalk.speech import Utterance, grid_transcript, read_audio

MODES = ("samples", "coarticulated")


def main() -> None:
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=Path, required=True)
    ap.add_argument("--sentences", type=int, default=8, help="the first N held-out sentences")
    args = ap.parse_args()
    head = load_default()
    size = head.size[0]
    names = head.fitted.info["held_out"][: args.sentences]
    tracker = tracking.Tracker()
    # the real frames are stabilised onto the head's own layout: its first anchors are the reference
    # points the builder tracked every video onto (a head from one take has its own)
    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    images, points, _ = head.stack_samples()
    rows = head.sample_rows()
    ys, xs = mouth_box(head)
    warped, unwarped, viseme = [], [], []
    synths = {mode: render.Synthesiser(head, mode=mode) for mode in MODES}
    given = {(mode, oracle): [] for mode in MODES for oracle in (False, "posture", "motion", True)}
    for name in names:
        path = args.grid / "video" / f"{name}.mpg"
        clip, _ = build.process_clip(path, grid_transcript(name), tracker, reference, size)
        frames, _ = build.read_frames(path)
        speech = _speech_frames(clip)
        audio, rate = read_audio(path)
        utt = Utterance(audio=audio, sample_rate=rate, phones=clip.phones, words=clip.words, source=name)
        p = render.plan(utt, head)
        n = min(len(p.targets), len(frames))
        ok = clip.tracked[:n]
        tracked = p.targets.copy()
        tracked[:n][ok] = clip.points[:n][ok]
        # the sentence's posture, which its text cannot tell: the mean error over its speech frames
        on = speech[:n]
        mean_error = (clip.points[:n][on] - p.targets[:n][on]).mean(axis=0)
        posture = p.targets + mean_error
        # and the converse: the speaker's own motion about the renderer's posture
        motion = tracked - mean_error
        variants = ((False, p.targets), ("posture", posture), ("motion", motion), (True, tracked))
        for mode in MODES:
            for oracle, targets in variants:
                out = list(synths[mode].frames(dataclasses.replace(p, targets=targets)))
                for i in np.flatnonzero(on):
                    real = tracking.crop(frames[i], clip.matrices[i], size)
                    given[mode, oracle].append(
                        structural_similarity(real[ys, xs], out[i][ys, xs], channel_axis=2, data_range=255)
                    )
        for i in np.flatnonzero(speech):
            real = tracking.crop(frames[i], clip.matrices[i], size)
            t = clip.times[i]
            k = next((j for j, p in enumerate(clip.phones) if p.start <= t < p.end), len(clip.phones) - 1)
            near = {clip.phones[j].label for j in range(max(k - 1, 0), min(k + 2, len(clip.phones)))}
            cands = np.unique(np.concatenate([rows[phones.VISEME_INDEX[p]] for p in near]))
            out = np.asarray(
                warp.warp_batch(images[cands] / 255.0, points[cands], clip.points[i], anchors=head.anchors)
            )
            out = np.clip(out * 255 + 0.5, 0, 255).astype(np.uint8)

            def ssim(img, real=real):
                return structural_similarity(real[ys, xs], img[ys, xs], channel_axis=2, data_range=255)

            warped.append(max(ssim(o) for o in out))
            unwarped.append(max(ssim(images[c]) for c in cands))
            own = rows[phones.VISEME_INDEX[clip.phones[k].label]][0]
            viseme.append(ssim(images[own]))
        print(f"{name}: {len(warped)} frames so far", flush=True)
    print(f"\n{len(names)} held-out sentences, {len(warped)} speech frames; mouth-region SSIM:")
    print("| oracle | SSIM |")
    print("|---|---|")
    print(f"| the frame's own phone's viseme image, unwarped | {np.mean(viseme):.3f} |")
    print(f"| the best sample of the phones around it, unwarped | {np.mean(unwarped):.3f} |")
    print(f"| the best sample, warped onto the tracked shape | {np.mean(warped):.3f} |")
    for mode in MODES:
        as_rendered = np.mean(given[mode, False])
        print(f"| the {mode} mode as it renders (its coarticulated shapes) | {as_rendered:.3f} |")
        posture = np.mean(given[mode, "posture"])
        print(f"| the {mode} mode, its shapes moved by the sentence's mean error | {posture:.3f} |")
        motion = np.mean(given[mode, "motion"])
        print(f"| the {mode} mode given the tracked shapes moved to its own mean | {motion:.3f} |")
        print(f"| the {mode} mode given the tracked shapes | {np.mean(given[mode, True]):.3f} |")


if __name__ == "__main__":
    main()
