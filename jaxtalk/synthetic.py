"""Synthetic face-like shapes and drawn faces, for demos, tests and benchmarks.

Not a talking head: a cartoon with the geometry of one (22 MPEG-4 lip and chin points in the
order of `jaxtalk.features`, anchors on the upper face and the border), so that the engine can be
exercised and measured on realistic point configurations without any data files.

Conventions as in `jaxtalk.warp`: points are (x, y) pixel coordinates, images (H, W, 3) floats in
[0, 1].
"""

from __future__ import annotations

import numpy as np
from skimage import draw, filters

from jaxtalk.features import INNER_LIP, N_POINTS, OUTER_LIP
from jaxtalk.warp import border_anchors


def face_points(size: int = 256, *, opening: float = 0.0, spread: float = 0.0) -> np.ndarray:
    """The 22 feature points of a face drawn in a size × size image.

    **Arguments:**

    - `size`: image side in pixels; the layout scales with it.
    - `opening`: jaw/lip opening, 0 (closed) … 1 (wide open, as for AA).
    - `spread`: lip spreading, −1 (rounded, as for UW) … 1 (spread, as for IY).

    **Returns:** (22, 2) float64 (x, y) points.
    """
    s = size / 256.0
    cx, cy = 128.0 * s, 156.0 * s
    half = (34.0 + 8.0 * spread) * s  # half mouth width
    gap = max(22.0 * opening, 2.0) * s  # inner-lip gap; closed lips stay 2 px apart (distinct points)
    up_t, lo_t = 9.0 * s, 11.0 * s  # lip thickness
    jaw = 0.6 * gap
    p = np.zeros((N_POINTS, 2))
    inner_top, inner_bot = cy - 0.4 * gap, cy + 0.6 * gap
    # outer lip 8.1 … 8.10 (subject's left = image right)
    p[0] = (cx, inner_top - up_t)
    p[1] = (cx, inner_bot + lo_t)
    p[2] = (cx + half, cy)
    p[3] = (cx - half, cy)
    p[4] = (cx + 0.6 * half, inner_top - 0.8 * up_t)
    p[5] = (cx - 0.6 * half, inner_top - 0.8 * up_t)
    p[6] = (cx + 0.55 * half, inner_bot + 0.85 * lo_t)
    p[7] = (cx - 0.55 * half, inner_bot + 0.85 * lo_t)
    p[8] = (cx + 0.22 * half, inner_top - 1.15 * up_t)
    p[9] = (cx - 0.22 * half, inner_top - 1.15 * up_t)
    # inner lip 2.2 … 2.9
    ih = 0.9 * half
    p[10] = (cx, inner_top)
    p[11] = (cx, inner_bot)
    p[12] = (cx + ih, cy)
    p[13] = (cx - ih, cy)
    p[14] = (cx + 0.55 * ih, inner_top + 0.1 * gap)
    p[15] = (cx - 0.55 * ih, inner_top + 0.1 * gap)
    p[16] = (cx + 0.55 * ih, inner_bot - 0.15 * gap)
    p[17] = (cx - 0.55 * ih, inner_bot - 0.15 * gap)
    # chin 2.1, 2.10, 2.11, 2.12
    p[18] = (cx, 204.0 * s + jaw)
    p[19] = (cx, 190.0 * s + jaw)
    p[20] = (cx + 28.0 * s, 198.0 * s + 0.8 * jaw)
    p[21] = (cx - 28.0 * s, 198.0 * s + 0.8 * jaw)
    return p


def face_anchors(size: int = 256, *, per_side: int = 5) -> np.ndarray:
    """Fixed anchors of the synthetic face: eye corners, nose and the image border.

    **Returns:** (m, 2) float64 (x, y) points that no viseme moves.
    """
    s = size / 256.0
    upper = np.array(
        [[82, 96], [110, 98], [146, 98], [174, 96], [128, 106], [128, 122], [114, 125], [142, 125]],
        dtype=np.float64,
    )
    border = np.asarray(border_anchors(size, size, per_side=per_side), np.float64)
    return np.concatenate([upper * s, border])


def draw_face(points: np.ndarray, size: int = 256) -> np.ndarray:
    """Draw a cartoon face whose mouth and chin follow `points` (22, 2).

    **Returns:** (size, size, 3) float32 image in [0, 1].
    """
    s = size / 256.0
    img = np.empty((size, size, 3), np.float32)
    img[:] = (0.36, 0.47, 0.66)  # blue backdrop, like GRID
    yy, xx = np.mgrid[0:size, 0:size]
    img[(yy + xx) % int(max(8, 16 * s)) < max(2, 2 * s)] *= 0.9  # texture, so warps are visible
    chin_y = points[18, 1]
    top = 44.0 * s  # the crown stays put; only the jaw follows the chin
    half_h = 0.5 * (chin_y + 4 * s - top)
    rr, cc = draw.ellipse(top + half_h, 128 * s, half_h, 82 * s, shape=img.shape)
    img[rr, cc] = (0.87, 0.68, 0.56)
    for ex in (96, 160):
        rr, cc = draw.ellipse(97 * s, ex * s, 6 * s, 13 * s, shape=img.shape)
        img[rr, cc] = (0.97, 0.97, 0.95)
        rr, cc = draw.disk((97 * s, ex * s), 4.5 * s, shape=img.shape)
        img[rr, cc] = (0.25, 0.17, 0.1)
    rr, cc = draw.polygon([104 * s, 125 * s, 125 * s], [128 * s, 114 * s, 142 * s], shape=img.shape[:2])
    img[rr, cc] = (0.78, 0.58, 0.47)
    outer = points[list(OUTER_LIP)]
    rr, cc = draw.polygon(outer[:, 1], outer[:, 0], shape=img.shape[:2])
    img[rr, cc] = (0.72, 0.33, 0.36)
    inner = points[list(INNER_LIP)]
    rr, cc = draw.polygon(inner[:, 1], inner[:, 0], shape=img.shape[:2])
    img[rr, cc] = (0.18, 0.05, 0.07)
    lip = points[10, 1]
    teeth = (rr <= lip + 4 * s) & (rr >= lip)
    img[rr[teeth], cc[teeth]] = (0.93, 0.92, 0.86)
    return np.clip(filters.gaussian(img, sigma=0.8 * s, channel_axis=-1), 0.0, 1.0).astype(np.float32)
