"""The 22 MPEG-4 facial definition points (FDPs) that label every viseme (paper §3).

A head's shape is these points, in this order, as an (22, 2) array of (x, y) pixel coordinates.
"Left" and "right" are the subject's, as in MPEG-4: the subject's left is on the image's right for
a frontal face.

| index | FDP  | meaning                           |
|-------|------|-----------------------------------|
| 0     | 8.1  | outer upper lip, middle           |
| 1     | 8.2  | outer lower lip, middle           |
| 2     | 8.3  | outer lip, left corner            |
| 3     | 8.4  | outer lip, right corner           |
| 4     | 8.5  | outer upper lip, left midpoint    |
| 5     | 8.6  | outer upper lip, right midpoint   |
| 6     | 8.7  | outer lower lip, left midpoint    |
| 7     | 8.8  | outer lower lip, right midpoint   |
| 8     | 8.9  | upper lip, left peak (cupid's bow)|
| 9     | 8.10 | upper lip, right peak             |
| 10    | 2.2  | inner upper lip, middle           |
| 11    | 2.3  | inner lower lip, middle           |
| 12    | 2.4  | inner lip, left corner            |
| 13    | 2.5  | inner lip, right corner           |
| 14    | 2.6  | inner upper lip, left midpoint    |
| 15    | 2.7  | inner upper lip, right midpoint   |
| 16    | 2.8  | inner lower lip, left midpoint    |
| 17    | 2.9  | inner lower lip, right midpoint   |
| 18    | 2.1  | bottom of the chin                |
| 19    | 2.10 | chin boss (front of the chin)     |
| 20    | 2.11 | chin, left corner                 |
| 21    | 2.12 | chin, right corner                |
"""

from __future__ import annotations

import numpy as np

FDP_IDS: tuple[str, ...] = (
    "8.1", "8.2", "8.3", "8.4", "8.5", "8.6", "8.7", "8.8", "8.9", "8.10",
    "2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9",
    "2.1", "2.10", "2.11", "2.12",
)  # fmt: skip

N_POINTS = len(FDP_IDS)

#: Index of each FDP id in a shape array.
INDEX: dict[str, int] = {fdp: i for i, fdp in enumerate(FDP_IDS)}

#: Outer and inner lip contours as closed polygons (indices, going round the mouth).
OUTER_LIP: tuple[int, ...] = (2, 4, 8, 0, 9, 5, 3, 7, 1, 6)
INNER_LIP: tuple[int, ...] = (12, 14, 10, 15, 13, 17, 11, 16)


def mouth_width(points: np.ndarray) -> np.ndarray:
    """Mouth width: outer lip corner 8.3 to 8.4, in pixels; (…, 22, 2) → (…)."""
    p = np.asarray(points)
    return np.linalg.norm(p[..., INDEX["8.3"], :] - p[..., INDEX["8.4"], :], axis=-1)


def inner_gap(points: np.ndarray) -> np.ndarray:
    """Lip opening: inner upper lip 2.2 to inner lower lip 2.3, in pixels; (…, 22, 2) → (…)."""
    p = np.asarray(points)
    return np.linalg.norm(p[..., INDEX["2.3"], :] - p[..., INDEX["2.2"], :], axis=-1)


def inner_gap_ratio(points: np.ndarray) -> np.ndarray:
    """Lip opening as a fraction of the mouth width (scale-free); (…, 22, 2) → (…)."""
    return inner_gap(points) / mouth_width(points)
