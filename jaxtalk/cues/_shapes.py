"""Rhubarb Lip Sync's mouth shapes, and the table that maps jaxtalk's phones onto them.

Rhubarb's shapes are named A–H and X: six basic ones (A–F) that every mouth set has, and three
optional extended ones (G, H, X). When an extended shape is not in the set the user draws, the cue
shows its basic stand-in: G (teeth on the lower lip) and X (idle) become A (closed lips), H (the
tongue behind the teeth) becomes C (mid-open), as Rhubarb itself does.

The phone → shape table is TOML (the default is ``jaxtalk/data/cues.toml``): a shape per phone,
two shapes for the two halves of a diphthong, or ``"next"`` for a phone that takes the shape of the
phone after it (HH before its vowel); phones the table leaves out show its ``default``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from jaxtalk import phones as _phones

#: Every shape, in Rhubarb's order.
SHAPES = "ABCDEFGHX"
BASIC = "ABCDEF"
EXTENDED = "GHX"
#: The basic shape an extended one becomes when it is not in the user's set.
BASIC_OF = {"G": "A", "H": "C", "X": "A"}
#: Preston Blair's names of the shapes (Moho's and OpenToonz's switch layers).
PRESTON_BLAIR = {
    "A": "MBP",
    "B": "etc",
    "C": "E",
    "D": "AI",
    "E": "O",
    "F": "U",
    "G": "FV",
    "H": "L",
    "X": "rest",
}
#: What each shape looks like, for tables and help texts.
DESCRIPTIONS = {
    "A": "lips closed (M B P)",
    "B": "lips slightly parted, teeth closed (most consonants, EE)",
    "C": "mouth mid-open (EH, IH, AH)",
    "D": "mouth wide open (AA, AE)",
    "E": "lips slightly rounded (AO, ER)",
    "F": "lips rounded and pushed forward (UW, W)",
    "G": "upper teeth on the lower lip (F V)",
    "H": "tongue raised behind the upper teeth (L)",
    "X": "idle, for pauses",
}

NEXT = "next"
DEFAULT_TABLE = Path(__file__).resolve().parent.parent / "data" / "cues.toml"


def check_extended(extended: str, *, where: str = "extended_shapes") -> str:
    """`extended` as Rhubarb's ``--extendedShapes`` takes it: any of G, H, X, each at most once
    (``""`` for the six basic shapes only); a `ValueError` names `where` otherwise."""
    if not isinstance(extended, str):
        raise ValueError(f"{where}: expected a string of the letters G, H and X, got {extended!r}")
    letters = extended.upper()
    bad = sorted(set(letters) - set(EXTENDED))
    if bad or len(set(letters)) != len(letters):
        raise ValueError(
            f"{where}: expected any of the extended shapes G, H and X, each at most once "
            f'("" for the basic shapes A–F only), got {extended!r}'
        )
    return "".join(s for s in EXTENDED if s in letters)


def to_set(shape: str, extended: str) -> str:
    """`shape` in the set of the basic shapes plus `extended` (see `BASIC_OF`)."""
    return shape if shape in BASIC or shape in extended else BASIC_OF[shape]


def closing(extended: str) -> str:
    """The shape of a closed, idle mouth in a set: X where the set has it, else A."""
    return to_set("X", extended)


@dataclasses.dataclass(frozen=True)
class CueMap:
    """Which shape(s) each phone shows.

    **Fields:** `phones`: for every viseme of `jaxtalk.phones.VISEMES`, a tuple of one shape, two
    shapes (the phone's first and second half), or ``("next",)``; `default`: the shape a ``"next"``
    phone shows before a pause or at the end; `source`: the table's file.
    """

    phones: dict[str, tuple[str, ...]]
    default: str = "B"
    source: str = ""

    def shapes_of(self, phone: str) -> tuple[str, ...]:
        return self.phones[phone]


def _entry(value, where: str) -> tuple[str, ...]:
    values = [value] if isinstance(value, str) else value
    if (
        not isinstance(values, list)
        or not 1 <= len(values) <= 2
        or not all(isinstance(v, str) for v in values)
        or (len(values) == 2 and NEXT in values)
        or any(v not in SHAPES and v != NEXT for v in values)
    ):
        raise ValueError(
            f"{where}: expected a shape ({', '.join(SHAPES)}), a list of two shapes for the phone's "
            f'halves, or "next", got {value!r}'
        )
    return tuple(values)


def cue_map(table: dict, *, source: str = "the cue table") -> CueMap:
    """A `CueMap` from a parsed TOML table (``default`` and ``[phones]``); a `ValueError` names the
    table and the key that is wrong."""
    unknown = sorted(set(table) - {"default", "phones"})
    if unknown:
        raise ValueError(f"{source}: unknown key {unknown[0]!r} (expected default and [phones])")
    rows = table.get("phones", {})
    if not isinstance(rows, dict):
        raise ValueError(f"{source}: [phones] must be a table of phone = shape")
    default = _entry(table["default"], f"{source}: default") if "default" in table else None
    if default == (NEXT,):
        raise ValueError(f'{source}: default: expected a shape, not "next"')
    out: dict[str, tuple[str, ...]] = {}
    for key, value in rows.items():
        phone = str(key).upper()
        if phone not in _phones.VISEME_INDEX:
            known = ", ".join(_phones.VISEMES)
            raise ValueError(f"{source}: phones.{key}: not a phone (expected ARPAbet phones or SIL: {known})")
        out[phone] = _entry(value, f"{source}: phones.{key}")
    missing = [p for p in _phones.VISEMES if p not in out]
    if missing and default is None:
        raise ValueError(f"{source}: no shape for {', '.join(missing)} (give them in [phones], or a default)")
    for p in missing:
        out[p] = default
    return CueMap(out, default[0] if default is not None else "B", source)


def load_cue_map(path: str | Path | None = None) -> CueMap:
    """The phone → shape table in the TOML file `path` (default: the one jaxtalk ships)."""
    p = DEFAULT_TABLE if path is None else Path(path)
    try:
        table = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{p}: cue table not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{p}: not a readable cue table ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{p}: not a TOML cue table ({err})") from None
    return cue_map(table, source=str(p))
