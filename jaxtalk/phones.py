"""Phones, viseme classes, and the maps from every phone set jaxtalk reads to ARPAbet.

**Inventory.** The paper's Table 1 (the FreeTTS / CMU phone set) lists 39 ARPAbet phones — 15
vowels and 24 consonants — and the paper speaks of "forty English visemes": the 39 plus silence.
`PHONES` is those 39 in Table 1's order, and `SILENCE` (``"SIL"``) is the fortieth viseme.

**Viseme classes** group phones that look alike on the lips, after the usual place-of-articulation
groupings of visual-speech work (e.g. the MPEG-4 viseme table and Jeffers & Barley's consonant
groups): a head that lacks one phone's image borrows the image of the first phone of its class
that it has (`borrow`).

| class | phones | what the lips do |
|---|---|---|
| bilabial | B P M | closed |
| labiodental | F V | lower lip under the upper teeth |
| dental | TH DH | tongue between the teeth |
| alveolar | T D N S Z L | slightly open, teeth close |
| postalveolar | SH ZH CH JH | protruded, teeth close |
| velar | K G NG HH | open, tongue hidden |
| approximant | R W Y | R and W rounded, Y spread |
| open vowel | AA AE AH AY AW | jaw open |
| front vowel | EH EY IH IY ER | spread, mid open |
| rounded vowel | AO OW OY UH UW | rounded |
| silence | SIL | closed, at rest |

**Maps to ARPAbet** (`to_arpabet`), each total over its symbol set: a symbol outside the set is a
`ValueError` naming it, never a silent drop. A symbol may map to several phones (r-coloured vowels
split into vowel + R) or to none (pure modifiers).

- ``"arpabet"`` — upper-case ARPAbet, optionally stress-marked (``AH0``, ``EY1``) as in CMUdict
  and forced aligners; ``SIL``/``SP``/``SPN`` and empty labels are silence.
- ``"festival"`` — Festival/Flite "radio" phones: lower case, ``pau``, ``h#``, ``ax``, ``axr``,
  ``dx``, ``el``, ``em``, ``en``, ``hv``, ``nx``, ``ix``, ``ux``.
- ``"timit"`` — TIMIT: closures (``bcl`` … ``kcl``) take the viseme of their stop, ``q`` (glottal
  stop) that of T, ``epi``/``pau``/``h#`` silence, plus ``ax-h``, ``eng`` and the Festival extras.
- ``"espeak"`` — espeak-ng's English mnemonics, as emitted by its phoneme events and
  ``espeak_TextToPhonemes``; stress marks (``'`` ``,``) stripped; pauses (``_``, ``_:``, ``_!``)
  are silence; the flap ``t#`` is D; r-coloured vowels (``A@``, ``o@``, ``e@``, ``3``) are vowel + R
  for rhotic voices (en-us) and the plain vowel for non-rhotic ones (en-gb).
- ``"ipa"`` — IPA segments of English (length and stress marks stripped).
"""

from __future__ import annotations

import re

VOWELS: tuple[str, ...] = (
    "AA", "AE", "AH", "AO", "AW", "AY", "UH", "OY", "UW", "EH", "ER", "EY", "IH", "IY", "OW",
)  # fmt: skip
CONSONANTS: tuple[str, ...] = (
    "B", "M", "P", "CH", "JH", "SH", "ZH", "DH", "TH", "F", "V", "G",
    "K", "D", "T", "HH", "L", "N", "NG", "R", "S", "W", "Y", "Z",
)  # fmt: skip
#: The 39 phones of the paper's Table 1.
PHONES: tuple[str, ...] = VOWELS + CONSONANTS
SILENCE = "SIL"
#: Every viseme a head may have: the 39 phones and silence.
VISEMES: tuple[str, ...] = (*PHONES, SILENCE)
VISEME_INDEX: dict[str, int] = {v: i for i, v in enumerate(VISEMES)}

#: Example words of Table 1.
EXAMPLES: dict[str, str] = {
    "AA": "odd", "AE": "at", "AH": "hut", "AO": "ought", "AW": "cow", "AY": "hide", "UH": "hood",
    "OY": "toy", "UW": "two", "EH": "Ed", "ER": "hurt", "EY": "ate", "IH": "it", "IY": "eat",
    "OW": "oat", "B": "be", "M": "me", "P": "pee", "CH": "cheese", "JH": "gee", "SH": "she",
    "ZH": "seizure", "DH": "thee", "TH": "theta", "F": "fee", "V": "vee", "G": "green", "K": "key",
    "D": "dee", "T": "tea", "HH": "he", "L": "lee", "N": "knee", "NG": "ping", "R": "read",
    "S": "sea", "W": "we", "Y": "yield", "Z": "zee",
}  # fmt: skip

#: Viseme classes, each in order of preference for borrowing.
VISEME_CLASSES: dict[str, tuple[str, ...]] = {
    "bilabial": ("M", "B", "P"),
    "labiodental": ("F", "V"),
    "dental": ("TH", "DH"),
    "alveolar": ("T", "D", "N", "S", "Z", "L"),
    "postalveolar": ("SH", "ZH", "CH", "JH"),
    "velar": ("K", "G", "NG", "HH"),
    "approximant": ("R", "W", "Y"),
    "open vowel": ("AA", "AH", "AE", "AY", "AW"),
    "front vowel": ("EH", "IH", "EY", "IY", "ER"),
    "rounded vowel": ("OW", "UW", "AO", "UH", "OY"),
    "silence": (SILENCE,),
}
CLASS_OF: dict[str, str] = {p: c for c, members in VISEME_CLASSES.items() for p in members}

# Where a whole class is missing, borrow from a neighbouring class (lips most alike first).
_CLASS_FALLBACK: dict[str, tuple[str, ...]] = {
    "bilabial": ("silence",),
    "labiodental": ("bilabial", "dental"),
    "dental": ("alveolar",),
    "alveolar": ("dental", "velar"),
    "postalveolar": ("rounded vowel", "alveolar"),
    "velar": ("alveolar", "open vowel"),
    "approximant": ("rounded vowel", "front vowel"),
    "open vowel": ("front vowel", "velar"),
    "front vowel": ("open vowel", "alveolar"),
    "rounded vowel": ("approximant", "open vowel"),
    "silence": ("bilabial",),
}


def borrow(phone: str, available) -> str:
    """The viseme to show for `phone` when a head has images only for `available` phones.

    `phone` itself if available, else the first available member of its viseme class, else of
    the neighbouring classes. Raises `ValueError` if nothing suitable is available.
    """
    if phone not in VISEME_INDEX:
        raise ValueError(f"phone: unknown phone {phone!r}; expected one of {', '.join(VISEMES)}")
    have = set(available)
    if phone in have:
        return phone
    cls = CLASS_OF[phone]
    for c in (cls, *_CLASS_FALLBACK[cls]):
        for p in VISEME_CLASSES[c]:
            if p in have:
                return p
    raise ValueError(f"phone: no image for {phone!r} nor for any phone of its class ({cls})")


# ------------------------------------------------------------------------------- phone sets

_ARPA_SILENCE = {"SIL", "SP", "SPN", "PAU", "H#", ""}

_FESTIVAL = {p.lower(): (p,) for p in PHONES}
_FESTIVAL.update(
    {
        "pau": (SILENCE,), "h#": (SILENCE,), "sil": (SILENCE,), "brth": (SILENCE,),
        "ax": ("AH",), "axr": ("ER",), "dx": ("D",), "el": ("AH", "L"), "em": ("AH", "M"),
        "en": ("AH", "N"), "hv": ("HH",), "nx": ("N",), "ix": ("IH",), "ux": ("UW",),
    }
)  # fmt: skip

_TIMIT = dict(_FESTIVAL)
_TIMIT.update(
    {
        "bcl": ("B",), "dcl": ("D",), "gcl": ("G",), "pcl": ("P",), "tcl": ("T",), "kcl": ("K",),
        "q": ("T",), "epi": (SILENCE,), "ax-h": ("AH",), "eng": ("NG",), "el": ("L",), "em": ("M",),
        "en": ("N",),
    }
)  # fmt: skip

# espeak-ng English mnemonics (phsource/ph_english), stress marks stripped. A tuple value is the
# same for every voice; a pair of tuples is (rhotic voices, non-rhotic voices).
_ESPEAK_CONSONANTS = {
    "p": "P", "b": "B", "t": "T", "d": "D", "k": "K", "g": "G", "f": "F", "v": "V", "T": "TH",
    "D": "DH", "s": "S", "z": "Z", "S": "SH", "Z": "ZH", "h": "HH", "m": "M", "n": "N", "N": "NG",
    "l": "L", "r": "R", "w": "W", "j": "Y", "tS": "CH", "dZ": "JH", "t#": "D", "t2": "T", "d#": "D",
    "?": "T", "x": "K", "C": "HH", "n-": "N", "m-": "M", "l#": "L", "l/": "L", "r-": "R", "W": "W",
}  # fmt: skip
_ESPEAK_VOWELS: dict[str, tuple[str, ...] | tuple[tuple[str, ...], tuple[str, ...]]] = {
    "a": ("AE",), "a#": ("AH",), "aa": ("AE",), "a2": ("AH",), "A:": ("AA",), "A": ("AA",),
    "A@": (("AA", "R"), ("AA",)), "@": ("AH",), "@-": ("AH",), "@2": ("AH",), "@5": ("UH",),
    "@L": ("AH", "L"), "3": (("ER",), ("AH",)), "3:": ("ER",), "e": ("EH",),
    "e@": (("EH", "R"), ("EH",)), "eI": ("EY",), "E": ("EH",), "E2": ("EH",), "E@": (("EH", "R"), ("EH",)),
    "i": ("IY",), "i:": ("IY",), "i@": (("IH", "R"), ("IH", "AH")), "i@3": (("IY", "ER"), ("IY", "AH")),
    "I": ("IH",), "I#": ("IH",), "I2": ("IH",), "I@": (("IH", "R"), ("IH", "AH")), "0": ("AA",),
    "0@": (("AA", "R"), ("AA",)), "o": ("OW",), "o@": (("AO", "R"), ("AO",)), "O": ("AO",),
    "O:": ("AO",), "O@": (("AO", "R"), ("AO",)), "O2": ("AO",), "OI": ("OY",), "oU": ("OW",),
    "oU#": ("OW",), "u": ("UW",), "u:": ("UW",), "U": ("UH",), "U@": (("UH", "R"), ("UH", "AH")),
    "V": ("AH",), "aI": ("AY",), "aI@": (("AY", "ER"), ("AY", "AH")), "aI3": (("AY", "ER"), ("AY", "AH")),
    "aU": ("AW",), "aU@": (("AW", "ER"), ("AW", "AH")), "IR": (("IH", "R"), ("IH",)),
    "VR": (("ER",), ("AH",)),
}  # fmt: skip
_ESPEAK_SILENCE = {"_", "_:", "_!", "_^_", "_#", "__"}
# Modifiers espeak may emit as separate symbols: they carry no phone of their own.
_ESPEAK_MODIFIERS = {";", "#", "!", "-", "="}

_IPA = {
    "p": ("P",), "b": ("B",), "t": ("T",), "d": ("D",), "k": ("K",), "g": ("G",), "ɡ": ("G",),
    "f": ("F",), "v": ("V",), "θ": ("TH",), "ð": ("DH",), "s": ("S",), "z": ("Z",), "ʃ": ("SH",),
    "ʒ": ("ZH",), "h": ("HH",), "m": ("M",), "n": ("N",), "ŋ": ("NG",), "l": ("L",), "ɫ": ("L",),
    "ɹ": ("R",), "r": ("R",), "ɾ": ("D",), "ʔ": ("T",), "x": ("K",), "w": ("W",), "j": ("Y",),
    "tʃ": ("CH",), "t͡ʃ": ("CH",), "dʒ": ("JH",), "d͡ʒ": ("JH",), "n̩": ("N",), "l̩": ("L",), "m̩": ("M",),
    "ɑ": ("AA",), "ɒ": ("AA",), "æ": ("AE",), "a": ("AE",), "ʌ": ("AH",), "ə": ("AH",), "ɐ": ("AH",),
    "ɔ": ("AO",), "aʊ": ("AW",), "aɪ": ("AY",), "ʊ": ("UH",), "ɔɪ": ("OY",), "u": ("UW",),
    "ɛ": ("EH",), "e": ("EH",), "ɝ": ("ER",), "ɚ": ("ER",), "ɜ": ("ER",), "eɪ": ("EY",), "ɪ": ("IH",),
    "ᵻ": ("IH",), "i": ("IY",), "oʊ": ("OW",), "əʊ": ("OW",), "o": ("OW",), "ɑɹ": ("AA", "R"),
    "ɔɹ": ("AO", "R"), "ɛɹ": ("EH", "R"), "ɪɹ": ("IH", "R"), "ʊɹ": ("UH", "R"), "ɪə": ("IH", "AH"),
    "eə": ("EH",), "ʊə": ("UH", "AH"),
}  # fmt: skip

PHONE_SETS: tuple[str, ...] = ("arpabet", "festival", "timit", "espeak", "ipa")
_NON_RHOTIC = re.compile(r"^en(-gb.*|-uk.*|-sc|-wm.*|-rp|-n|$)", re.IGNORECASE)


def is_rhotic(voice: str) -> bool:
    """Whether an espeak English voice pronounces post-vocalic r (en-us does; RP does not)."""
    return not bool(_NON_RHOTIC.match(voice))


def _espeak(symbol: str, rhotic: bool) -> tuple[str, ...]:
    base = symbol.lstrip("',%=")
    if base in _ESPEAK_SILENCE or (base.startswith("_") and base.strip("_:!") == ""):
        return (SILENCE,)
    if base in _ESPEAK_MODIFIERS:
        return ()
    if base in _ESPEAK_CONSONANTS:
        return (_ESPEAK_CONSONANTS[base],)
    value = _ESPEAK_VOWELS.get(base)
    if value is None:
        raise KeyError(symbol)
    if isinstance(value[0], tuple):
        return value[0] if rhotic else value[1]
    return value


def to_arpabet(symbol: str, phone_set: str = "arpabet", *, voice: str = "en-us") -> tuple[str, ...]:
    """Map one symbol of `phone_set` to zero or more phones of `VISEMES`.

    **Arguments:**

    - `symbol`: the label, e.g. ``"AH0"``, ``"pau"``, ``"'A@"``, ``"ɑɹ"``.
    - `phone_set`: one of `PHONE_SETS`.
    - `voice`: for ``"espeak"``, the voice, which decides whether r-coloured vowels get an R.

    **Returns:** a tuple of phones (possibly empty for modifiers).

    Raises `ValueError` naming the symbol and the phone set when it is not known.
    """
    if phone_set not in PHONE_SETS:
        raise ValueError(f"phone_set: expected one of {', '.join(PHONE_SETS)}, got {phone_set!r}")
    s = symbol.strip()
    try:
        if phone_set == "arpabet":
            base = re.sub(r"[012]$", "", s.upper())
            if base in _ARPA_SILENCE:
                return (SILENCE,)
            if base not in VISEME_INDEX:
                raise KeyError(s)
            return (base,)
        if phone_set in ("festival", "timit"):
            table = _FESTIVAL if phone_set == "festival" else _TIMIT
            return table[re.sub(r"[012]$", "", s.lower())]
        if phone_set == "espeak":
            return _espeak(s, is_rhotic(voice))
        base = re.sub("[ˈˌːˑ.]", "", s)
        return _IPA[base]
    except KeyError:
        raise ValueError(f"unknown {phone_set} phone symbol {symbol!r}") from None


def espeak_symbols() -> tuple[str, ...]:
    """Every espeak-ng English mnemonic the `"espeak"` map knows (without stress marks)."""
    return tuple(sorted({*_ESPEAK_CONSONANTS, *_ESPEAK_VOWELS, *_ESPEAK_SILENCE, *_ESPEAK_MODIFIERS}))
