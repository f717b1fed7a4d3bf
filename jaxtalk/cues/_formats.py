"""Rhubarb Lip Sync's cue files: TSV, XML, JSON and Moho's switch data (``.dat``), read and written.

The writers produce Rhubarb's bytes: the same field names, layout and number format (seconds with
two decimals), the same closing line of TSV and DAT files (the end of the recording, with the
closed mouth: X, or A when the shape set has no X), the same zero-length X cue for an empty
recording in XML and JSON, and the same frame numbers in DAT files (frame 1 + ⌊fps · t⌋, a cue
on the frame of the one before it dropped). The readers take what Rhubarb writes, and what its
documentation shows (whose JSON example has a trailing comma); a file they cannot take is a
`ValueError` naming it and the line.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from xml.parsers import expat
from xml.sax.saxutils import escape

from jaxtalk import _io
from jaxtalk.cues._shapes import PRESTON_BLAIR, SHAPES, check_extended, closing
from jaxtalk.cues._timing import Cue

FORMATS = ("tsv", "xml", "json", "dat")
SUFFIXES = {".tsv": "tsv", ".txt": "tsv", ".xml": "xml", ".json": "json", ".dat": "dat"}
#: Moho's frame rates that Rhubarb accepts for DAT files.
DAT_FPS_RANGE = (24.0, 100.0)
_FROM_PRESTON_BLAIR = {v: k for k, v in PRESTON_BLAIR.items()}


@dataclasses.dataclass(frozen=True)
class CueFile:
    """What a cue file holds: its `cues`, the recording's `duration` (s), the `sound_file` it names
    (XML and JSON; ``""`` otherwise) and its `format`."""

    cues: list[Cue]
    duration: float
    sound_file: str = ""
    format: str = "tsv"


def format_of(path: str | Path, fmt: str | None = None, *, where: str = "--cues") -> str:
    """The cue format: `fmt` if given (one of `FORMATS`), else from the suffix of `path`
    (``.tsv``/``.txt``, ``.xml``, ``.json``, ``.dat``; TSV for ``-``, standard output)."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise ValueError(f"{where} format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
        return fmt
    if str(path) == "-":
        return "tsv"
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(
            f"{where}: cannot tell the format of {str(path)!r} from its suffix "
            f"(expected .tsv, .xml, .json or .dat, or give the format: {', '.join(FORMATS)})"
        )
    return SUFFIXES[suffix]


def _t(seconds: float) -> str:
    return f"{round(seconds * 100) / 100:.2f}"


def check_dat_fps(fps, *, where: str = "dat_fps") -> float:
    """`fps` for a DAT file: a number from 24 to 100 (Rhubarb's range: the cues are on a 100 fps
    grid, and below 24 fps short cues vanish)."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        value = float("nan")
    lo, hi = DAT_FPS_RANGE
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{where}: expected a frame rate from {lo:g} to {hi:g}, got {fps!r}")
    return value


def _frame(seconds: float, fps: float) -> int:
    # as Rhubarb: whole centiseconds as float seconds, times the rate, truncated
    return 1 + int(fps * (round(seconds * 100) / 100.0))


def dumps(
    cues: Sequence[Cue],
    fmt: str = "tsv",
    *,
    sound_file: str = "",
    extended_shapes: str = "GHX",
    dat_fps: float = 24.0,
    preston_blair: bool = False,
) -> str:
    """The text of a cue file in format `fmt` (one of `FORMATS`).

    **Arguments:**

    - `cues`: contiguous cues from 0 (`jaxtalk.cues.from_phones`).
    - `sound_file`: the recording's path, as XML and JSON name it (Rhubarb writes it absolute).
    - `extended_shapes`: the shape set, for the closing line of TSV and DAT files.
    - `dat_fps`, `preston_blair`: DAT only: Moho's frame rate, and Preston Blair's shape names
      (MBP, etc, E, AI, O, U, FV, L, rest) instead of the letters.
    """
    fmt = format_of("", fmt)
    extended = check_extended(extended_shapes)
    end = cues[-1].end if cues else 0.0
    shut = closing(extended)
    listed = list(cues) or [Cue(0.0, 0.0, shut)]
    if fmt == "tsv":
        return "".join(f"{_t(c.start)}\t{c.value}\n" for c in cues) + f"{_t(end)}\t{shut}\n"
    if fmt == "json":
        rows = ",\n".join(
            f'    {{ "start": {_t(c.start)}, "end": {_t(c.end)}, "value": "{c.value}" }}' for c in listed
        )
        name = json.dumps(sound_file, ensure_ascii=False)
        return (
            f'{{\n  "metadata": {{\n    "soundFile": {name},\n    "duration": {_t(end)}\n  }},\n'
            f'  "mouthCues": [\n{rows}\n  ]\n}}\n'
        )
    if fmt == "xml":
        entities = {'"': "&quot;", "'": "&apos;"}
        rows = "".join(
            f'    <mouthCue start="{_t(c.start)}" end="{_t(c.end)}">{c.value}</mouthCue>\n' for c in listed
        )
        return (
            '<?xml version="1.0" encoding="utf-8"?>\n<rhubarbResult>\n  <metadata>\n'
            f"    <soundFile>{escape(sound_file, entities)}</soundFile>\n"
            f"    <duration>{_t(end)}</duration>\n  </metadata>\n  <mouthCues>\n{rows}"
            "  </mouthCues>\n</rhubarbResult>\n"
        )
    fps = check_dat_fps(dat_fps)

    def name(shape: str) -> str:
        return PRESTON_BLAIR[shape] if preston_blair else shape

    lines, last = ["MohoSwitch1"], 0
    for c in cues:
        frame = _frame(c.start, fps)
        if frame != last:
            lines.append(f"{frame} {name(c.value)}")
            last = frame
    frame = _frame(end, fps)
    lines.append(f"{frame + 1 if frame == last else frame} {name(shut)}")
    return "\n".join(lines) + "\n"


def write(
    path: str | Path,
    cues: Sequence[Cue],
    fmt: str | None = None,
    *,
    overwrite: bool = True,
    **options,
) -> None:
    """Write a cue file atomically (``-`` writes to standard output); `options` as in `dumps`."""
    fmt = format_of(path, fmt)
    text = dumps(cues, fmt, **options)
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    with _io.atomic_path(path, overwrite=overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")


# ---- reading -------------------------------------------------------------------------------------


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{where}: expected a time in seconds, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{where}: expected a time of 0 s or more, got {text!r}")
    return value


def _shape(text: str, where: str) -> str:
    if text not in SHAPES:
        raise ValueError(f"{where}: expected a mouth shape ({', '.join(SHAPES)}), got {text!r}")
    return text


def _checked(cues: list[Cue], where: list[str], source: str) -> list[Cue]:
    """Cues that start at 0 and follow one another without gaps or overlaps."""
    tol = 1e-6
    for i, c in enumerate(cues):
        if c.end < c.start - tol:
            raise ValueError(f"{source}: {where[i]}: ends at {c.end} s, before its start {c.start} s")
        expected = cues[i - 1].end if i else 0.0
        if abs(c.start - expected) > tol:
            what = (
                "the first cue must start at 0 s"
                if i == 0
                else f"starts at {c.start} s, not where the cue before ends ({expected} s)"
            )
            raise ValueError(f"{source}: {where[i]}: {what}")
    if len(cues) == 1 and cues[0].end - cues[0].start <= tol:
        return []  # Rhubarb's zero-length placeholder for an empty recording
    if any(c.end - c.start <= tol for c in cues):
        i = next(i for i, c in enumerate(cues) if c.end - c.start <= tol)
        raise ValueError(f"{source}: {where[i]}: a cue of zero length")
    return cues


def _lines(text: str) -> list[tuple[int, str]]:
    return [(n, line.strip()) for n, line in enumerate(text.lstrip("\ufeff").splitlines(), 1) if line.strip()]


def _loads_tsv(text: str, source: str) -> CueFile:
    rows = []
    for n, line in _lines(text):
        fields = line.split()
        if len(fields) != 2:
            raise ValueError(f"{source}: line {n}: expected a time, a tab and a mouth shape, got {line!r}")
        rows.append((n, _number(fields[0], f"{source}: line {n}"), _shape(fields[1], f"{source}: line {n}")))
    if not rows:
        raise ValueError(f"{source}: no cues (expected lines of a time, a tab and a mouth shape)")
    if rows[0][1] != 0.0:
        raise ValueError(f"{source}: line {rows[0][0]}: the first cue must start at 0 s, not {rows[0][1]} s")
    for (_, t0, _), (n, t1, _) in itertools.pairwise(rows):
        if t1 <= t0:
            raise ValueError(f"{source}: line {n}: {t1} s is not after the time of the line before ({t0} s)")
    cues = [Cue(t0, t1, v) for (_, t0, v), (_, t1, _) in itertools.pairwise(rows)]
    return CueFile(cues, rows[-1][1], "", "tsv")


def _loads_json(text: str, source: str) -> CueFile:
    body = text.lstrip("\ufeff")
    try:
        data = json.loads(body)
    except json.JSONDecodeError as first:
        # Rhubarb's documentation shows its JSON with a comma after the last cue
        try:
            data = json.loads(re.sub(r",(\s*[\]}])", r"\1", body))
        except json.JSONDecodeError:
            raise ValueError(f"{source}: line {first.lineno}: not JSON ({first.msg})") from None
    if not isinstance(data, dict) or not isinstance(data.get("mouthCues"), list):
        raise ValueError(f'{source}: expected a JSON object with a list "mouthCues" (Rhubarb\'s JSON format)')
    meta = data.get("metadata", {})
    if not isinstance(meta, dict):
        raise ValueError(f'{source}: "metadata" must be an object')
    sound = meta.get("soundFile", "")
    if not isinstance(sound, str):
        raise ValueError(f"{source}: metadata.soundFile must be a string")
    cues, where = [], []
    for i, row in enumerate(data["mouthCues"]):
        here = f"mouthCues[{i}]"
        if not isinstance(row, dict) or not all(k in row for k in ("start", "end", "value")):
            raise ValueError(f"{source}: {here}: expected an object with start, end and value")
        times = []
        for key in ("start", "end"):
            v = row[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{source}: {here}.{key}: expected a time of 0 s or more, got {v!r}")
            times.append(float(v))
        value = row["value"]
        if not isinstance(value, str):
            raise ValueError(f"{source}: {here}.value: expected a mouth shape, got {value!r}")
        cues.append(Cue(times[0], times[1], _shape(value, f"{source}: {here}.value")))
        where.append(here)
    if not cues:
        raise ValueError(f"{source}: mouthCues is empty")
    duration = meta.get("duration", cues[-1].end)
    if (
        isinstance(duration, bool)
        or not isinstance(duration, int | float)
        or not math.isfinite(duration)
        or duration < 0
    ):
        raise ValueError(f"{source}: metadata.duration: expected a time of 0 s or more, got {duration!r}")
    return CueFile(_checked(cues, where, source), float(duration), sound, "json")


def _loads_xml(text: str, source: str) -> CueFile:
    parser = expat.ParserCreate()
    stack: list[str] = []
    found: dict[str, object] = {"cues": [], "where": [], "sound": "", "duration": None, "root": None}
    buf: list[str] = []
    attrs_at: list[tuple[dict, int]] = []

    def start(tag, attrs):
        if not stack:
            found["root"] = tag
        stack.append(tag)
        buf.clear()
        attrs_at.append((attrs, parser.CurrentLineNumber))

    def end(tag):
        attrs, line = attrs_at.pop()
        body = "".join(buf).strip()
        buf.clear()
        path = "/".join(stack)
        stack.pop()
        here = f"{source}: line {line}"
        if path == "rhubarbResult/metadata/soundFile":
            found["sound"] = body
        elif path == "rhubarbResult/metadata/duration":
            found["duration"] = _number(body, here)
        elif path == "rhubarbResult/mouthCues/mouthCue":
            if "start" not in attrs or "end" not in attrs:
                raise ValueError(f"{here}: a mouthCue needs start and end attributes")
            cue = Cue(_number(attrs["start"], here), _number(attrs["end"], here), _shape(body, here))
            found["cues"].append(cue)
            found["where"].append(f"line {line}")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = buf.append
    try:
        parser.Parse(text.lstrip("\ufeff").encode("utf-8"), True)
    except expat.ExpatError as err:
        raise ValueError(f"{source}: line {err.lineno}: not XML ({expat.ErrorString(err.code)})") from None
    except LookupError as err:  # the XML declaration names an encoding Python does not know
        raise ValueError(f"{source}: line 1: not XML ({err})") from None
    if found["root"] != "rhubarbResult":
        raise ValueError(
            f"{source}: expected a <rhubarbResult> document (Rhubarb's XML format), got <{found['root']}>"
        )
    cues = found["cues"]
    if not cues:
        raise ValueError(f"{source}: no <mouthCue> in <mouthCues>")
    duration = found["duration"] if found["duration"] is not None else cues[-1].end
    return CueFile(_checked(cues, found["where"], source), float(duration), str(found["sound"]), "xml")


def _loads_dat(text: str, source: str, dat_fps: float, preston_blair: bool | None) -> CueFile:
    fps = check_dat_fps(dat_fps)
    rows = _lines(text)
    if not rows or rows[0][1] != "MohoSwitch1":
        n = rows[0][0] if rows else 1
        raise ValueError(f"{source}: line {n}: expected the header MohoSwitch1 (a Moho switch data file)")
    entries = []
    for n, line in rows[1:]:
        fields = line.split()
        if len(fields) != 2 or not fields[0].isdigit() or int(fields[0]) < 1:
            raise ValueError(
                f"{source}: line {n}: expected a frame number (1 or more) and a shape name, got {line!r}"
            )
        entries.append((n, int(fields[0]), fields[1]))
    if not entries:
        raise ValueError(f"{source}: no keyframes after the header")
    names = {e[2] for e in entries}
    if preston_blair is None:
        preston_blair = bool(names & (set(_FROM_PRESTON_BLAIR) - set(SHAPES)))
    table = _FROM_PRESTON_BLAIR if preston_blair else {s: s for s in SHAPES}
    for n, _, shape in entries:
        if shape not in table:
            expected = ", ".join(table)
            raise ValueError(f"{source}: line {n}: expected a shape name ({expected}), got {shape!r}")
    for (_, f0, _), (n, f1, _) in itertools.pairwise(entries):
        if f1 <= f0:
            raise ValueError(
                f"{source}: line {n}: frame {f1} is not after the frame of the line before ({f0})"
            )

    def t(frame: int) -> float:
        return (frame - 1) / fps

    cues = [Cue(t(f0), t(f1), table[v]) for (_, f0, v), (_, f1, _) in itertools.pairwise(entries)]
    if entries[0][1] != 1:
        cues.insert(0, Cue(0.0, t(entries[0][1]), "X"))  # before a switch's first key, Moho shows its rest
    return CueFile(cues, t(entries[-1][1]), "", "dat")


def loads(
    text: str,
    fmt: str = "tsv",
    *,
    source: str = "<cues>",
    dat_fps: float = 24.0,
    preston_blair: bool | None = None,
) -> CueFile:
    """Parse the text of a cue file. `source` names it in errors; for DAT, `dat_fps` is the frame
    rate it was written at, and `preston_blair` whether it uses Preston Blair's names (default:
    detected from names only that set has)."""
    fmt = format_of("", fmt)
    if fmt == "tsv":
        return _loads_tsv(text, source)
    if fmt == "json":
        return _loads_json(text, source)
    if fmt == "xml":
        return _loads_xml(text, source)
    return _loads_dat(text, source, dat_fps, preston_blair)


def read(path: str | Path, fmt: str | None = None, **options) -> CueFile:
    """Read a cue file (format from the suffix unless given); `options` as in `loads`."""
    p = Path(path)
    fmt = format_of(p, fmt, where=str(p))
    return loads(_io.read_text(p, "cue file"), fmt, source=str(p), **options)
