"""A 3×5 pixel font for the labels of jaxtalk's pictures (the contact sheet, the demo sheet):
capitals, digits and a little punctuation, drawn straight into uint8 images."""

from __future__ import annotations

import numpy as np

# Each glyph: 5 rows of 3 pixels, row by row.
GLYPHS = {
    "A": "010101111101101", "B": "110101110101110", "C": "011100100100011", "D": "110101101101110",
    "E": "111100110100111", "F": "111100110100100", "G": "011100101101011", "H": "101101111101101",
    "I": "111010010010111", "J": "001001001101010", "K": "101101110101101", "L": "100100100100111",
    "M": "101111111101101", "N": "110101101101101", "O": "010101101101010", "P": "110101110100100",
    "Q": "010101101110011", "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
    "U": "101101101101111", "V": "101101101101010", "W": "101101111111101", "X": "101101010101101",
    "Y": "101101010010010", "Z": "111001010100111", "<": "001010100010001",
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001011001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001010010010",
    "8": "111101111101111", "9": "111101111001111", "=": "000111000111000", ".": "000000000000010",
    "-": "000000111000000", ",": "000000000010100", ":": "000010000010000", "(": "010100100100010",
    ")": "010001001001010", "/": "001001010100100",
}  # fmt: skip


def text_width(text: str, size: int = 2) -> int:
    """The width in pixels of `text` drawn at `size` (pixels per font pixel)."""
    return 4 * size * len(text)


def draw_text(img: np.ndarray, text: str, x: int, y: int, colour, size: int = 2) -> None:
    """Draw `text` (upper-cased; unknown characters are spaces) with its top left at (x, y);
    what falls outside `img` is left out."""
    for ch in text:
        bits = GLYPHS.get(ch.upper())
        if bits:
            for k, b in enumerate(bits):
                if b == "1":
                    r, c = divmod(k, 3)
                    y0, x0 = y + r * size, x + c * size
                    if 0 <= y0 and 0 <= x0:
                        img[y0 : y0 + size, x0 : x0 + size] = colour
        x += 4 * size
