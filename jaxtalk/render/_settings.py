"""A render's settings and what it says, as types made once at the edge.

Every way in turns its input into these: the command line and its ``--config`` file, a manifest's
rows, the server's fields and the Python API. The rules live here and nowhere else:

- `RenderSettings`: how to render (head, size, mode, kernel, grid, fps, coarticulation parameters,
  the living face's motion, blinks and seed).
- `Source`: what to say: `Text` (with its voice and rate), `Recording` (audio with its
  transcript, force-aligned) or `Aligned` (audio with its phone alignment).
- `Job`: a source, settings and the files to write.

`create` takes a mapping of field names to values as any front end has them (strings from a
manifest, numbers from TOML or JSON, None or "" for not set) and raises a `ValueError` that names
the field, spelt with the caller's `prefix` (``--`` on the command line, ``{file}: `` in a config).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

from jaxtalk import warp
from jaxtalk.plan import DEFAULT_FPS, check_fps
from jaxtalk.render._synth import DEFAULT_MODE, MODES

#: The head's motion: the speaker's own (`jaxtalk.living`), or none at all.
MOTIONS = ("natural", "still")
#: Blinks on or off (a manifest's and the command line's spelling; the API also takes True, False).
BLINKS = ("on", "off")
#: A manifest cell's spellings of "not forced".
NOT_FORCED = ("", "0", "false", "no", "off")
#: Video suffixes a render writes ("" is a folder of PNG frames).
VIDEO_SUFFIXES = (".mp4", ".gif", "")


def _given(values: Mapping, key: str):
    """`values[key]`, or None where it is absent or empty ("" and None mean "not set")."""
    value = values.get(key)
    return None if value is None or (isinstance(value, str) and value == "") else value


def _whole(value, name: str, *, low: int, what: str) -> int:
    try:
        number = int(value) if not isinstance(value, bool | float) or float(value).is_integer() else None
    except (TypeError, ValueError, OverflowError):
        number = None
    if number is None or isinstance(value, bool) or number < low:
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return number


@dataclasses.dataclass(frozen=True)
class RenderSettings:
    """How to render: every setting of a job, checked (`create`).

    `head`: a head folder (None: the shipped one); `size`: the video's height (None: the head's
    own); `mode`, `kernel`, `grid`: the frame synthesis (`jaxtalk.render.Synthesiser`); `fps`;
    `params`: a coarticulation parameter file, or "uniform" (None: the head's fitted ones);
    `motion` ("natural" or "still"), `blinks` and `seed`: the living face (`jaxtalk.living`).
    """

    head: str | None = None
    size: int | None = None
    mode: str = DEFAULT_MODE
    kernel: str = "imq"
    grid: int | str = "auto"
    fps: float = DEFAULT_FPS
    params: str | None = None
    motion: str = "natural"
    blinks: bool = True
    seed: int = 0

    @classmethod
    def create(cls, values: Mapping = {}, *, prefix: str = "") -> RenderSettings:
        """The settings of `values` (field → value; absent, None or "" for the default), checked:
        a `ValueError` names the field as ``{prefix}{field}``."""
        name = {f.name: f"{prefix}{f.name}" for f in dataclasses.fields(cls)}
        out: dict = {}
        for key in ("head", "params"):
            value = _given(values, key)
            if value is not None:
                if not isinstance(value, str | Path):
                    raise ValueError(f"{name[key]}: expected a path, got {value!r}")
                out[key] = str(value)
        size = _given(values, "size")
        if size is not None and size not in (0, "0"):
            out["size"] = _whole(size, name["size"], low=1, what="a height in pixels")
        if _given(values, "fps") is not None:
            out["fps"] = check_fps(values["fps"], name["fps"])
        for key, known in (("mode", (DEFAULT_MODE, *MODES)), ("kernel", warp.KERNELS), ("motion", MOTIONS)):
            value = _given(values, key)
            if value is not None:
                if value not in known:
                    raise ValueError(f"{name[key]}: expected one of {', '.join(known)}, got {value!r}")
                out[key] = value
        grid = _given(values, "grid")
        if grid is not None and str(grid) != "auto":
            try:
                out["grid"] = _whole(grid, name["grid"], low=1, what="a positive integer or auto")
            except ValueError:
                said = f"{name['grid']}: expected a positive integer or auto, got {grid!r}"
                raise ValueError(said) from None
        blinks = _given(values, "blinks")
        if blinks is not None:
            said = {True: "on", False: "off"}.get(blinks, blinks) if isinstance(blinks, bool) else blinks
            if said not in BLINKS:
                raise ValueError(f"{name['blinks']}: expected on or off, got {blinks!r}")
            out["blinks"] = said == "on"
        seed = _given(values, "seed")
        if seed is not None:
            try:
                out["seed"] = _whole(seed, name["seed"], low=0, what="a whole number ≥ 0")
            except ValueError:
                raise ValueError(f"{name['seed']}: expected a whole number ≥ 0, got {seed!r}") from None
            if out["seed"] >= 2**63:
                raise ValueError(f"{name['seed']}: expected a whole number ≥ 0, got {seed!r}")
        return cls(**out)

    @property
    def moving(self) -> bool:
        """Whether the head moves as the speaker did (`motion` "natural")."""
        return self.motion == "natural"


@dataclasses.dataclass(frozen=True)
class Text:
    """Text, spoken by the TTS engine (espeak-ng) with `voice` and `rate` (None: its defaults)."""

    text: str
    voice: str | None = None
    rate: int | None = None


@dataclasses.dataclass(frozen=True)
class Recording:
    """A recording and what it says, force-aligned with pocketsphinx."""

    audio: str
    transcript: str


@dataclasses.dataclass(frozen=True)
class Aligned:
    """A recording with its phone alignment (.TextGrid, .lab, GRID .align)."""

    audio: str
    alignment: str


#: What a render says.
Source = Text | Recording | Aligned


def utterance_of(source: Source):
    """The `jaxtalk.speech.Utterance` of `source`: the text spoken, or the recording aligned."""
    from jaxtalk import speech

    match source:
        case Text():
            return speech.say_text(source.text, voice=source.voice, rate=source.rate)
        case Recording():
            return speech.from_transcript(source.audio, source.transcript)
        case Aligned():
            return speech.from_alignment(source.audio, source.alignment)
    raise ValueError(f"source: expected Text, Recording or Aligned, got {type(source).__name__}")


class SourceError(ValueError):
    """Fields that make no `Source`: `rule` says which combination is wrong (`SOURCE_RULES`), and
    each front end words it for its own fields (`source_of` for flags, manifests and the API; the
    server for its form)."""

    def __init__(self, rule: str) -> None:
        super().__init__(rule)
        self.rule = rule


#: The ways the given fields can fail to make a source, one of which `source_kind` raises.
SOURCE_RULES = {
    "both": "text and audio both given",
    "neither": "neither text nor audio given",
    "text with audio fields": "alignment or transcript given with text",
    "audio needs one": "audio with neither alignment nor transcript",
    "audio both": "audio with both alignment and transcript",
}


def source_kind(*, text: bool, audio: bool, transcript: bool, alignment: bool) -> type:
    """The rule of what a render says, the same for every way in: text (`Text`), or audio with
    exactly one of a transcript (`Recording`) and an alignment (`Aligned`). Takes which fields
    are given; returns the `Source` type, or raises `SourceError` with the rule they break."""
    if text and audio:
        raise SourceError("both")
    if not text and not audio:
        raise SourceError("neither")
    if text:
        if transcript or alignment:
            raise SourceError("text with audio fields")
        return Text
    if transcript == alignment:
        raise SourceError("audio needs one" if not transcript else "audio both")
    return Aligned if alignment else Recording


def source_of(values: Mapping, *, prefix: str = "") -> Source:
    """The `Source` of `values` (``text`` with ``voice`` and ``rate``; or ``audio`` with exactly one
    of ``transcript`` and ``alignment``: `source_kind`), or a `ValueError` naming the fields as
    ``{prefix}{field}``."""
    name = {f: f"{prefix}{f}" for f in ("text", "audio", "alignment", "transcript", "voice", "rate")}
    text, audio = values.get("text"), _given(values, "audio")
    alignment, transcript = _given(values, "alignment"), _given(values, "transcript")
    t, a, al, tr = name["text"], name["audio"], name["alignment"], name["transcript"]
    said = {
        "both": f"{t} and {a} can't both be given: say a text, or use a recording",
        "neither": f"give {t}, or {a} with {al} or {tr}",
        "text with audio fields": f"{al} and {tr} go with {a}, not {t}",
        "audio needs one": f"{a} needs exactly one of {al} or {tr}",
    }
    said["audio both"] = said["audio needs one"]
    try:
        kind = source_kind(
            text=text is not None,
            audio=audio is not None,
            transcript=transcript is not None,
            alignment=alignment is not None,
        )
    except SourceError as err:
        raise ValueError(said[err.rule]) from None
    if kind is Text:
        rate = _given(values, "rate")
        if rate is not None and rate not in (0, "0"):
            try:
                rate = int(rate)
            except (TypeError, ValueError):
                raise ValueError(f"{name['rate']}: expected an integer, got {rate!r}") from None
        else:
            rate = None
        return Text(str(text), _given(values, "voice"), rate)
    if kind is Aligned:
        return Aligned(str(audio), str(alignment))
    return Recording(str(audio), str(transcript))


@dataclasses.dataclass(frozen=True)
class Job:
    """One render: what it says, how, and where it goes (`out`: .mp4, .gif or a folder of PNG
    frames; `timeline`, `wav`: also those files; `force`: overwrite them). `where` names the job
    in reports (a manifest's file and line)."""

    source: Source
    settings: RenderSettings
    out: str
    timeline: str | None = None
    wav: str | None = None
    force: bool = False
    where: str = ""

    @property
    def outputs(self) -> dict[str, str]:
        """The files the job writes, by field (out, timeline, wav), where it writes them."""
        return {f: getattr(self, f) for f in ("out", "timeline", "wav") if getattr(self, f)}

    @classmethod
    def create(cls, values: Mapping, *, prefix: str = "") -> Job:
        """The job of `values` (a source's, the settings' and the outputs' fields): its settings
        (`RenderSettings.create`), its source (`source_of`) and an ``out`` that a render writes."""
        out = _given(values, "out")
        if out is None:
            said = "-o/--out is required (or give --manifest)" if prefix == "--" else "no 'out' field"
            raise ValueError(said)
        suffix = Path(str(out)).suffix.lower()
        if suffix not in VIDEO_SUFFIXES:
            raise ValueError(
                f"{prefix}out: cannot write {suffix!r} files; expected .mp4, .gif or a folder name"
            )
        source = source_of(values, prefix=prefix)
        settings = RenderSettings.create(values, prefix=prefix)
        force = values.get("force")
        # a row's force: any value but an empty one, 0, false, no or off
        force = force if isinstance(force, bool) else str(force or "").strip().lower() not in NOT_FORCED
        return cls(source, settings, str(out), _opt_str(values, "timeline"), _opt_str(values, "wav"), force)


def _opt_str(values: Mapping, key: str) -> str | None:
    value = _given(values, key)
    return None if value is None else str(value)
