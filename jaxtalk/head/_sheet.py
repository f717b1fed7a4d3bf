"""The contact sheet of a head: every viseme with its points drawn and its phone written."""

from __future__ import annotations

import numpy as np

from jaxtalk import _font
from jaxtalk import phones as _phones
from jaxtalk.head._model import Head


def contact_sheet(head: Head, *, columns: int = 8, scale: float = 1.0) -> np.ndarray:
    """Every viseme of `head` with its points drawn and its phone written, as one RGB uint8 image."""
    from skimage import draw

    h, w = head.size
    th, tw = int(h * scale), int(w * scale)
    label_h = 18
    rows = int(np.ceil(len(_phones.VISEMES) / columns))
    sheet = np.full((rows * (th + label_h), columns * tw, 3), 255, np.uint8)
    from skimage.transform import resize

    for k, phone in enumerate(_phones.VISEMES):
        r, c = divmod(k, columns)
        own = phone in head.images
        img = resize(head.image(phone), (th, tw), anti_aliasing=True) if scale != 1 else head.image(phone)
        tile = (np.clip(img, 0, 1) * 255).astype(np.uint8).copy()
        for x, y in head.shape(phone) * scale:
            rr, cc = draw.disk((y, x), max(1.5, 2 * scale), shape=tile.shape[:2])
            tile[rr, cc] = (255, 220, 0)
        for x, y in head.anchors * scale:
            rr, cc = draw.disk((y, x), max(1.5, 2 * scale), shape=tile.shape[:2])
            tile[rr, cc] = (0, 200, 255)
        y0, x0 = r * (th + label_h), c * tw
        sheet[y0 + label_h : y0 + label_h + th, x0 : x0 + tw] = tile
        text = phone if own else f"{phone}<{head.viseme_for(phone)}"
        _font.draw_text(sheet, text, x0 + 3, y0 + 3, (0, 0, 0) if own else (150, 150, 150))
    return sheet
