"""Realism: can a trained classifier tell the rendered mouth from the recording?

For the default head's held-out GRID s1 sentences (the fit's ``held_out`` list), read the real
video, track and stabilise it as the head builder does (`fidelity.py` does the same), and render
the sentence from its own audio and forced alignment. Then train a discriminator on the speech
frames' mouth box (the head's lip and chin points widened by 12 px), real against rendered, and
score it on other sentences:

- the sentences are split in two halves by sentence; the classifier is trained on one half and
  scored (ROC AUC) on the other, and the two ways round are averaged, so it never sees a test
  sentence, real or rendered;
- features, in families: ``hog`` (HOG of the grey mouth box: shape and edges), ``texture`` (local
  binary patterns at two radii, the Laplacian's spread and the colour's mean and spread: grain,
  blur and colour), and ``change`` (HOG of the grey frame-to-frame difference and the histogram of
  its magnitudes: how the mouth changes over time);
- the classifier: standardised features, PCA fitted on the training half (64 components), and
  L2-regularised logistic regression (Newton's method), written here in NumPy;
- the control: real crops of one half of the sentences against real crops of the other half
  (trained on half of each half), averaged over five random halvings; it must sit near 0.5.

Rows: the modes (the samples mode also as the living face renders it, each sentence in one of the
head's recorded takes' postures, `jaxtalk.living.posed`, where the head has them; for a head that
keeps its footage, ``capture footage --skip-held-out``, the footage mode on its background take
and on the still face), then the
ablations, each a change to what the classifier is shown, to find what
gives the synthetic mouth away: the chosen samples unwarped; the samples mode with a two-frame fade
where the choice changes; real frames warped onto the next frame's tracked shape (one resampling
through the renderer's warp); real frames through the samples' JPEG (quality 95, 4:4:4); the
samples' recorded colour shift put back (colour matching undone); and the default as a viewer of
its mp4 sees it (the renderer's own H.264 writer, decoded as the real videos are), against the real
frames as they are and against the real frames through the same mp4.

    python benchmarks/realism.py --grid ../shared/data/grid_s1 [--sentences 32] [--cache DIR] [--head H]

``--cache`` keeps each sentence's tracked crops (about 3 MB each), so that a second run skips the
tracking and alignment. Needs the capture extra (dlib).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import time
import warnings
from pathlib import Path

import imageio.v3 as iio
import numpy as np
from fidelity import _speech_frames, mouth_box  # benchmarks/: the same box and speech frames
from skimage.color import rgb2gray
from skimage.feature import hog, local_binary_pattern
from skimage.filters import laplace

from jaxtalk import living, render, warp
from jaxtalk.head import Head, colour_unmatched, load_default
from jaxtalk.speech import Interval, Utterance, grid_transcript, read_audio

FAMILIES = ("hog", "texture", "change")


@dataclasses.dataclass
class Sentence:
    name: str
    real: np.ndarray  # (T, H, W, 3) uint8 stabilised crops (zeros where the face was lost)
    points: np.ndarray  # (T, 22, 2) tracked points in the crop
    speech: np.ndarray  # (T,) bool: tracked, from the first spoken phone to the last
    utt: Utterance


def load_sentence(grid: Path, name: str, head: Head, tracker, cache: Path | None) -> Sentence:
    """A held-out sentence, tracked and stabilised onto the head's layout (or read from `cache`)."""
    path = grid / "video" / f"{name}.mpg"
    audio, rate = read_audio(path)
    # the crops are stabilised onto the head's layout (its first anchors): a cache per layout
    layout = hashlib.sha1(np.round(np.asarray(head.anchors, np.float64), 2).tobytes()).hexdigest()[:8]
    stored = cache / f"{name}-{layout}.npz" if cache else None
    if stored is not None and stored.exists():
        z = np.load(stored)
        phone_list = tuple(Interval(str(lab), float(a), float(b)) for lab, a, b in
                           zip(z["labels"], z["starts"], z["ends"], strict=True))  # fmt: skip
        utt = Utterance(audio=audio, sample_rate=rate, phones=phone_list, words=(), source=name)
        return Sentence(name, z["real"], z["points"], z["speech"], utt)
    from jaxtalk.capture import build, tracking

    reference = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    clip, _ = build.process_clip(path, grid_transcript(name), tracker, reference, head.size[0])
    frames, _ = build.read_frames(path)
    real = np.stack([tracking.crop(f, m, head.size[0]) if ok else np.zeros((*head.size, 3), np.uint8)
                     for f, m, ok in zip(frames, clip.matrices, clip.tracked, strict=True)])  # fmt: skip
    speech = _speech_frames(clip)
    utt = Utterance(audio=audio, sample_rate=rate, phones=clip.phones, words=clip.words, source=name)
    if stored is not None:
        stored.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(stored, real=real, points=clip.points, speech=speech,
                            labels=[p.label for p in clip.phones], starts=[p.start for p in clip.phones],
                            ends=[p.end for p in clip.phones])  # fmt: skip
    return Sentence(name, real, clip.points, speech, utt)


# ---------------------------------------------------------------------------- features
def features(frames: np.ndarray, box: tuple[slice, slice]) -> dict[str, np.ndarray]:
    """Per frame (from the second on: the change needs the one before), each family's features.
    `frames` (T, H, W, 3) uint8; returns family → (T − 1, d)."""
    ys, xs = box
    crops = frames[:, ys, xs]
    grey = np.stack([rgb2gray(c) for c in crops])  # (T, h, w) in [0, 1]
    out = {f: [] for f in FAMILIES}
    for t in range(1, len(frames)):
        g = grey[t]
        out["hog"].append(hog(g, orientations=9, pixels_per_cell=(12, 12), cells_per_block=(2, 2)))
        g8 = np.round(g * 255).astype(np.uint8)
        lbp = []
        for p, r in ((8, 1), (16, 2)):
            codes = local_binary_pattern(g8, p, r, method="uniform")
            lbp.append(np.bincount(codes.astype(int).ravel(), minlength=p + 2) / codes.size)
        c = crops[t].reshape(-1, 3).astype(np.float64)
        lap = laplace(g * 255.0)
        out["texture"].append(np.concatenate([*lbp, c.mean(0), c.std(0), [lap.var(), np.abs(lap).mean()]]))
        d = g - grey[t - 1]
        mag = np.histogram(np.abs(d) * 255.0, bins=(0, 0.5, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 64, 256))[0]
        dh = hog(0.5 + 0.5 * d, orientations=9, pixels_per_cell=(12, 12), cells_per_block=(2, 2))
        out["change"].append(np.concatenate([dh, mag / d.size, [np.abs(d).mean() * 255.0]]))
    return {f: np.asarray(v, np.float64) for f, v in out.items()}


# -------------------------------------------------------------------------- classifier
def _project(x: np.ndarray, components: int = 64):
    """The standardising PCA of the training features `x`: a function that maps features to
    (n, components + 1) inputs of the regression (the last column constant)."""
    mu, sd = x.mean(0), x.std(0) + 1e-8
    z = (x - mu) / sd
    z -= z.mean(0)
    # the basis from the (n × n) Gram matrix: n (about a thousand frames) is below the dimension
    values, vectors = np.linalg.eigh(z @ z.T)
    top = np.argsort(values)[::-1][: min(components, len(values))]
    basis = z.T @ (vectors[:, top] / np.sqrt(np.maximum(values[top], 1e-12)))

    def inputs(xt: np.ndarray) -> np.ndarray:
        return np.hstack([((xt - mu) / sd) @ basis, np.ones((len(xt), 1))])

    return inputs


def _newton(a: np.ndarray, y: np.ndarray, l2: float) -> np.ndarray:
    """L2-regularised logistic regression (the constant unpenalised) by Newton's method."""
    w = np.zeros(a.shape[1])
    reg = l2 * np.eye(a.shape[1])
    reg[-1, -1] = 0.0
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(a @ w, -30, 30)))
        step = np.linalg.solve((a * (p * (1 - p))[:, None]).T @ a + reg, a.T @ (p - y) + reg @ w)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return w


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """ROC AUC (the Mann–Whitney statistic, ties counted half)."""
    from scipy.stats import rankdata

    r = rankdata(scores)
    pos = labels == 1
    n1, n0 = pos.sum(), (~pos).sum()
    return float((r[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


#: The ridge strengths tried; the one kept is chosen on the training half alone (`_chosen_l2`).
L2 = (0.1, 1.0, 10.0, 100.0, 1000.0)


def _stack(a: list[np.ndarray], b: list[np.ndarray], which) -> tuple[np.ndarray, np.ndarray]:
    x = np.concatenate([a[i] for i in which] + [b[i] for i in which])
    y = np.concatenate([np.zeros(sum(len(a[i]) for i in which)), np.ones(sum(len(b[i]) for i in which))])
    return x, y


def _scores(a, b, train, test, l2s) -> list[float]:
    """The test AUC of a classifier trained on the `train` sentences, for each ridge strength."""
    x, y = _stack(a, b, train)
    xt, yt = _stack(a, b, test)
    inputs = _project(x)
    fit, score = inputs(x), inputs(xt)
    return [auc(score @ _newton(fit, y, l2), yt) for l2 in l2s]


def two_way_auc(a: list[np.ndarray], b: list[np.ndarray], halves: list[np.ndarray]) -> float:
    """Class 0 = `a`'s per-sentence features, class 1 = `b`'s; trained on one half of the
    sentences and scored on the other, both ways round, averaged. The ridge strength is chosen
    within the training half (its sentences split in two again, both ways round), so the test
    sentences choose nothing."""
    out = []
    for train, test in (halves, halves[::-1]):
        inner = [train[0::2], train[1::2]]
        if len(train) >= 4:
            chosen = np.add(_scores(a, b, inner[0], inner[1], L2), _scores(a, b, inner[1], inner[0], L2))
            l2 = L2[int(np.argmax(chosen))]
        else:
            l2 = 10.0
        out.append(_scores(a, b, train, test, [l2])[0])
    return float(np.mean(out))


# ----------------------------------------------------------------------------- variants
def _jpeg(frame: np.ndarray) -> np.ndarray:
    buf = io.BytesIO()
    iio.imwrite(buf, frame, extension=".jpg", quality=95, subsampling=0)
    return iio.imread(buf.getvalue(), extension=".jpg")


def through_mp4(frames: np.ndarray, s: Sentence) -> np.ndarray:
    """`frames` written with the sentence's audio by the renderer's own mp4 writer
    (`jaxtalk.render.write_video`) and decoded as the real videos are (`read_frames`)."""
    import tempfile

    from jaxtalk.capture.clips import read_frames

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{s.name}.mp4"
        render.write_video(path, iter(frames), s.utt.audio, s.utt.sample_rate)
        decoded, _ = read_frames(path)
    out = np.stack(decoded)[: len(frames)]
    if len(out) < len(frames):  # a short file: the last frame repeated, so the frames still line up
        out = np.concatenate([out, np.repeat(out[-1:], len(frames) - len(out), axis=0)])
    return out


def warped_real(s: Sentence, head: Head) -> np.ndarray:
    """Each real frame warped from its tracked points onto the next frame's (`warp.warp_image`:
    one bilinear resampling): real appearance, resampled once more."""
    out = s.real.copy()
    for t in np.flatnonzero(s.speech[:-1] & s.speech[1:]):
        img = s.real[t].astype(np.float32) / 255.0
        moved = warp.warp_image(img, s.points[t], s.points[t + 1], anchors=head.anchors)
        out[t] = np.clip(np.asarray(moved) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out


def main() -> None:
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=Path, required=True, help="the GRID s1 folder (video/, align/)")
    ap.add_argument("--sentences", type=int, default=None, help="the first N held-out sentences")
    ap.add_argument("--cache", type=Path, default=None, help="a folder for the tracked crops")
    ap.add_argument("--head", type=Path, help="a head folder with fitted parameters (default: shipped)")
    ap.add_argument("--quick", action="store_true", help="the modes only, no ablations")
    args = ap.parse_args()
    head = Head.load(args.head) if args.head else load_default()
    if head.fitted is None:
        ap.error(f"--head: {args.head} has no fitted parameters (coarticulation.npz), so no held-out list")
    names = head.fitted.info["held_out"][: args.sentences]
    if len(names) < 4:
        ap.error(f"--sentences: expected at least 4, got {len(names)}")
    from jaxtalk.capture import tracking

    t0 = time.perf_counter()
    tracker = tracking.Tracker()
    sentences = [load_sentence(args.grid, n, head, tracker, args.cache) for n in names]
    print(f"{len(sentences)} held-out sentences loaded in {time.perf_counter() - t0:.0f} s")
    ys, xs = mouth_box(head)
    box = (ys, xs)

    def speech_features(s: Sentence, frames: np.ndarray) -> dict[str, np.ndarray]:
        n = min(len(frames), len(s.real))
        f = features(frames[:n], box)
        keep = s.speech[1:n] & s.speech[: n - 1]
        return {k: v[keep] for k, v in f.items()}

    real = [speech_features(s, s.real) for s in sentences]
    # the halves are drawn at random (seeded): the held-out list is in alphabetical order, and GRID's
    # sentences begin with one of four commands, so halves by position would differ in what is said
    order = np.random.default_rng(0).permutation(len(sentences))
    halves = [np.sort(order[0::2]), np.sort(order[1::2])]

    variants: dict[str, list] = {}

    def rendered(mode: str, h: Head = head, posture: bool = False, still: bool = False,
                 **selection) -> list[np.ndarray]:  # fmt: skip
        synth = render.Synthesiser(h, mode=mode, selection=selection)
        plans = [render.plan(s.utt, h) for s in sentences]
        if posture:  # as `render_utterance` does with the head moving; the seed is the sentence's number
            pairs = enumerate(zip(plans, sentences, strict=True))
            plans = [living.posed(p, h.idle, s.utt.phones, seed=k) for k, (p, s) in pairs]
        return [np.stack(list(synth.frames(p, seed=k, still=still))) for k, p in enumerate(plans)]

    whole, continuous = (dataclasses.replace(head, face=f) for f in ("whole", "continuous"))
    default = rendered("samples")
    said = " (the default)" if render.default_mode(head) == "samples" else ""
    variants[f"samples{said}; this head's face is {head.face}"] = default
    if head.idle is not None and head.idle.posture is not None:
        variants["samples, in a recorded take's posture (living.posed)"] = rendered("samples", posture=True)
    other = continuous if head.face == "whole" else whole
    variants[f"samples, face {other.face}"] = rendered("samples", other)
    if head.footage is not None:  # a head that keeps its takes (capture footage)
        variants["footage (the default), on a background take, in its posture"] = rendered("footage")
        variants["footage, on the still face (still)"] = rendered("footage", still=True)
    variants["coarticulated"] = rendered("coarticulated")
    variants["nearest (viseme images, unwarped)"] = rendered("nearest")
    if not args.quick:
        synth = render.Synthesiser(head, mode="samples")
        images, _, _ = head.stack_samples()
        images = np.clip(np.round(np.asarray(images) * 255), 0, 255).astype(np.uint8)
        unwarped = []
        for s in sentences:
            a, b, w = synth.select(render.plan(s.utt, head))
            unwarped.append(images[np.where(w > 0.5, b, a)])
        variants["ablation: the chosen samples, unwarped"] = unwarped
        variants["ablation: samples, a 2-frame fade at each change"] = rendered("samples", fade=2)
        variants["ablation: samples, colour matching undone"] = rendered("samples", colour_unmatched(head))
        variants["ablation: real frames warped onto the next frame's shape"] = [
            warped_real(s, head) for s in sentences
        ]
        variants["ablation: real frames through the samples' JPEG"] = [
            np.stack([_jpeg(f) for f in s.real]) for s in sentences
        ]
        # what a viewer of the renderer's mp4 gets, against the real frames as decoded, and against
        # the real frames through the same mp4: the codec's mark, and the rendering without it
        delivered = [through_mp4(f, s) for f, s in zip(default, sentences, strict=True)]
        variants["ablation: the default through its mp4 (H.264, CRF 18, 4:2:0)"] = delivered
        real_mp4 = [through_mp4(s.real, s) for s in sentences]
        variants["ablation: the default through its mp4, against the real frames through it too"] = (
            delivered,
            real_mp4,
        )

    size = f"{xs.stop - xs.start}×{ys.stop - ys.start}"
    frames = sum(len(r["hog"]) for r in real)
    print(f"rendered in {time.perf_counter() - t0:.0f} s; mouth box {size} px, {frames} real speech frames")
    print()
    print("| shown against the real frames | all | hog | texture | change | appearance (hog + texture) |")
    print("|---|---|---|---|---|---|")
    rows = {"control: real, half the sentences against the other half": None, **variants}
    for name, frames in rows.items():
        if frames is None:  # the control: real against real, over five random halvings
            runs = []
            for seed in range(5):
                perm = np.random.default_rng(100 + seed).permutation(len(sentences))
                a, b = [real[i] for i in perm[0::2]], [real[i] for i in perm[1::2]]
                k = min(len(a), len(b))
                runs.append(_figures(a[:k], b[:k], [np.arange(0, k, 2), np.arange(1, k, 2)]))
            figs = {key: float(np.mean([r[key] for r in runs])) for key in runs[0]}
        else:  # the rendered frames, or (rendered, real) where the real frames are changed too
            frames, against = frames if isinstance(frames, tuple) else (frames, None)
            synth = [speech_features(s, f) for s, f in zip(sentences, frames, strict=True)]
            shown = (
                real
                if against is None
                else [speech_features(s, f) for s, f in zip(sentences, against, strict=True)]
            )
            figs = _figures(shown, synth, halves)
        print(f"| {name} | " + " | ".join(f"{figs[k]:.3f}" for k in ("all", *FAMILIES, "appearance")) + " |")
    print()
    continuity(sentences, {"continuous": continuous, "whole": whole})
    if head.footage is not None:
        continuity(sentences, {"footage, still": head}, mode="footage")
    print(f"\n{time.perf_counter() - t0:.0f} s in all")


def continuity(sentences: list[Sentence], heads: dict[str, Head], mode: str = "samples") -> None:
    """The face away from the mouth: still, blinks off. Prints, for each face, the frame-to-frame
    change outside the mouth's mask (mean over frames, and the largest frame's mean) and the
    gradient along the mask's border over the real frames' at the same place (speech frames)."""
    from scipy import ndimage

    mask = next(iter(heads.values())).mouth_mask()
    away = mask <= 0.0
    ring = (mask > 0.2) & (mask < 0.8)

    def gradient(frame: np.ndarray) -> float:
        g = rgb2gray(frame) * 255.0
        return float(np.hypot(ndimage.sobel(g, 0), ndimage.sobel(g, 1))[ring].mean())

    real_grad = np.mean(
        [gradient(f) for s in sentences for f, ok in zip(s.real, s.speech, strict=True) if ok]
    )
    share = f"{away.mean() * 100:.0f} % of the frame"
    print(
        f"the face away from the mouth's mask ({share}), still, blinks off; "
        f"the mask's border ({ring.sum()} px)"
    )
    print("| face | mean change, 0–255 | largest frame's mean change | border gradient / real |")
    print("|---|---|---|---|")
    for name, head in heads.items():
        changes, grads = [], []
        for s in sentences:
            made = render.render_utterance(s.utt, head, mode=mode, motion="still", blinks=False).frames
            changes += [float(np.abs(made[t].astype(np.float32) - made[t - 1])[away].mean())
                        for t in range(1, len(made))]  # fmt: skip
            grads += [gradient(made[t]) for t in range(min(len(made), len(s.real))) if s.speech[t]]
        print(
            f"| {name} | {np.mean(changes):.3f} | {np.max(changes):.3f} | {np.mean(grads) / real_grad:.3f} |"
        )


def _figures(a: list[dict], b: list[dict], halves) -> dict[str, float]:
    out = {}
    for key, fams in (("all", FAMILIES), *((f, (f,)) for f in FAMILIES), ("appearance", ("hog", "texture"))):
        xa = [np.hstack([r[f] for f in fams]) for r in a]
        xb = [np.hstack([r[f] for f in fams]) for r in b]
        out[key] = two_way_auc(xa, xb, halves)
    return out


if __name__ == "__main__":
    main()
