"""Appearance distances between a head's samples, which the renderer's unit selection reads (and
the head folder caches in ``samples-appearance.npy``)."""

from __future__ import annotations

import numpy as np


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


def colour_unmatched(head):
    """`head` with each sample's colour matching undone, to first order: the shift of the skin's
    mean CIE Lab that the head builder removed (its ``build-report.json`` records it per sample)
    put back over the whole image. For measuring what the matching does (the pinned-frames test,
    `benchmarks/realism.py`); a head without a build report is returned as it is."""
    import dataclasses
    import json

    from skimage.color import lab2rgb, rgb2lab

    report_file = head.path / "build-report.json" if head.path is not None else None
    if report_file is None or not report_file.exists():
        return head
    report = json.loads(report_file.read_text(encoding="utf-8"))
    samples = {}
    for phone, items in head.samples.items():
        samples[phone] = []
        for k, (image, points) in enumerate(items, start=1):
            shift = report["visemes"][phone][k]["colour_shift"] or [0.0, 0.0, 0.0]
            lab = rgb2lab(image) + np.asarray(shift)
            samples[phone].append((np.clip(lab2rgb(lab) * 255 + 0.5, 0, 255).astype(np.uint8), points))
    return dataclasses.replace(head, samples=samples)
