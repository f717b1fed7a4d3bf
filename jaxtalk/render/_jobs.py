"""Render jobs: the rules of one job (the command line's and every manifest row's alike), manifest
files, and the render of a job from its fields."""

from __future__ import annotations

import sys
from pathlib import Path

from jaxtalk import _io, idle, warp
from jaxtalk.head import Head
from jaxtalk.render import _cache
from jaxtalk.render._plan import DEFAULT_FPS, plan
from jaxtalk.render._synth import DEFAULT_MODE, MODES
from jaxtalk.render._video import video_output, write_video_to, write_wav

#: The fields of a job: the command line's options, and a manifest's columns.
JOB_FIELDS = (
    "text", "audio", "alignment", "transcript", "out", "head", "voice", "rate", "fps", "size", "mode",
    "kernel", "grid", "params", "motion", "blinks", "seed", "timeline", "wav", "force",
)  # fmt: skip
#: What a job's inputs and outputs are; the other fields are settings, defaulted by the command.
IO_FIELDS = ("text", "audio", "alignment", "transcript", "out")
#: The outputs of a job, written all or none.
OUTPUT_FIELDS = ("out", "timeline", "wav")
#: The settings' defaults (`configs/render.toml` lists them); "" and 0 stand for "not set".
DEFAULTS = {"head": "", "voice": "", "rate": 0, "fps": DEFAULT_FPS, "size": 0, "mode": DEFAULT_MODE,
            "kernel": "imq", "grid": "auto", "params": "", "motion": "natural", "blinks": "on",
            "seed": 0}  # fmt: skip
#: The head's motion: the speaker's own (`jaxtalk.idle`), or none at all.
MOTIONS = ("natural", "still")
#: Blinks on or off (a manifest's and the command line's spelling; the API also takes True, False).
BLINKS = ("on", "off")


def check_settings(job: dict, *, flag: str = "") -> dict:
    """The frame rate, mode, kernel and grid of `job` (its own, else `DEFAULTS`), checked and
    normalised; a `ValueError` names the field otherwise (see `check_job`)."""
    name = {f: f"{flag}{f}" for f in JOB_FIELDS}
    keys = ("fps", "mode", "kernel", "grid", "motion", "blinks", "seed")
    settings = {key: DEFAULTS[key] if job.get(key) is None else job[key] for key in keys}
    try:
        fps = float(settings["fps"])
    except (TypeError, ValueError):
        fps = float("nan")
    if not 0 < fps <= 240:
        raise ValueError(f"{name['fps']}: expected a rate in (0, 240], got {settings['fps']!r}")
    if settings["mode"] not in MODES:
        raise ValueError(f"{name['mode']}: expected one of {', '.join(MODES)}, got {settings['mode']!r}")
    if settings["kernel"] not in warp.KERNELS:
        raise ValueError(
            f"{name['kernel']}: expected one of {', '.join(warp.KERNELS)}, got {settings['kernel']!r}"
        )
    grid = str(settings["grid"])
    if grid != "auto":
        try:
            grid = int(grid)
        except ValueError:
            grid = 0
        if grid < 1:
            raise ValueError(f"{name['grid']}: expected a positive integer or auto, got {settings['grid']!r}")
    if settings["motion"] not in MOTIONS:
        raise ValueError(
            f"{name['motion']}: expected one of {', '.join(MOTIONS)}, got {settings['motion']!r}"
        )
    blinks = {True: "on", False: "off"}.get(settings["blinks"], settings["blinks"])
    if blinks not in BLINKS:
        raise ValueError(f"{name['blinks']}: expected on or off, got {settings['blinks']!r}")
    seed = settings["seed"]
    try:
        seed = int(seed) if not isinstance(seed, bool | float) else None
    except (TypeError, ValueError):
        seed = None
    if seed is None or not 0 <= seed < 2**63:
        raise ValueError(f"{name['seed']}: expected a whole number ≥ 0, got {settings['seed']!r}")
    return {**settings, "fps": fps, "grid": grid, "blinks": blinks, "seed": seed}


_CONFIG_TYPES = {"head": str, "voice": str, "params": str, "mode": str, "kernel": str,
                 "rate": int, "size": int, "fps": (int, float), "grid": (str, int), "motion": str,
                 "blinks": str, "seed": int}  # fmt: skip


def read_config(path: str | Path) -> dict:
    """The settings in a render config file (TOML; the keys of `DEFAULTS`, all optional), checked:
    a `ValueError` names the file and the key, or the line of a syntax error."""
    import tomllib

    p = Path(path)
    try:
        loaded = tomllib.loads(_io.read_text(p, "config file"))
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{p}: not TOML ({err})") from None
    unknown = set(loaded) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"{p}: unknown keys {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    for key, value in loaded.items():
        kind = _CONFIG_TYPES[key]
        if isinstance(value, bool) or not isinstance(value, kind):
            said = {str: "a string", int: "an integer", float: "a number"}
            names = " or ".join(said[t] for t in (kind if isinstance(kind, tuple) else (kind,)))
            raise ValueError(f"{p}: {key}: expected {names}, got {value!r}")
    for key in ("rate", "size"):
        if key in loaded and not 0 <= loaded[key] <= 100_000:
            raise ValueError(f"{p}: {key}: expected 0 (the default) or a positive integer, got {loaded[key]}")
    check_settings(loaded, flag=f"{p}: ")
    return loaded


def check_job(job: dict, *, flag: str = "", check_outputs: bool = True) -> dict:
    """The job `job` (a dict of `JOB_FIELDS`) with its settings normalised, or a `ValueError`
    that names the field (as ``--field`` with ``flag="--"``, the command line's spelling).

    The rules: an ``out`` of .mp4, .gif or a folder; ``text``, or ``audio`` with exactly one of
    ``alignment`` or ``transcript``; a frame rate in (0, 240]; a known mode and kernel; a grid
    stride that is a positive integer or ``auto``; ``motion`` natural or still, ``blinks`` on or
    off, a ``seed`` ≥ 0; integer ``rate`` and ``size``; and no existing
    output overwritten without ``force`` (unless `check_outputs` is false: a manifest run decides
    itself what to do with existing outputs).
    """
    job = {key: value for key, value in job.items() if value is not None}
    name = {f: f"{flag}{f}" for f in JOB_FIELDS}
    if not job.get("out"):
        raise ValueError("-o/--out is required (or give --manifest)" if flag else "no 'out' field")
    suffix = Path(job["out"]).suffix.lower()
    if suffix not in (".mp4", ".gif", ""):
        raise ValueError(
            f"{name['out']}: cannot write {suffix!r} files; expected .mp4, .gif or a folder name"
        )
    has_text, has_audio = "text" in job, "audio" in job
    if has_text and has_audio:
        raise ValueError(
            f"{name['text']} and {name['audio']} can't both be given: say a text, or use a recording"
        )
    if not has_text and not has_audio:
        raise ValueError(
            f"give {name['text']}, or {name['audio']} with {name['alignment']} or {name['transcript']}"
        )
    if has_text and ("alignment" in job or "transcript" in job):
        raise ValueError(
            f"{name['alignment']} and {name['transcript']} go with {name['audio']}, not {name['text']}"
        )
    if has_audio and ("alignment" in job) == ("transcript" in job):
        raise ValueError(f"{name['audio']} needs exactly one of {name['alignment']} or {name['transcript']}")
    job.update(check_settings(job, flag=flag))
    for key in ("rate", "size"):
        if key in job:
            try:
                job[key] = int(job[key])
            except (TypeError, ValueError):
                raise ValueError(f"{name[key]}: expected an integer, got {job[key]!r}") from None
    if check_outputs:
        check_outputs_of(job, flag=flag)
    return job


def check_outputs_of(job: dict, *, flag: str = "") -> None:
    """A `ValueError` for the first output of `job` that cannot be written: its folder missing or
    not writable, the same path named twice, or an existing output without ``force``."""
    with _io.Outputs(overwrite=bool(job.get("force"))) as out:
        claim_outputs(out, job, flag=flag)
        out.discard()


def claim_outputs(out: _io.Outputs, job: dict, *, flag: str = "") -> tuple[Path, Path | None, Path | None]:
    """The temporary paths of `job`'s video, timeline and WAV among `out` (None where not asked)."""
    name = {f: f"{flag}{f}" if flag else f for f in OUTPUT_FIELDS}
    video = video_output(out, job["out"], name["out"])
    timeline = out.file(job["timeline"], name["timeline"]) if job.get("timeline") else None
    wav = out.file(job["wav"], name["wav"]) if job.get("wav") else None
    return video, timeline, wav


def read_manifest(path: str | Path) -> list[dict]:
    """Rows of a .csv (header line of field names) or .jsonl manifest, as job dicts (with the row's
    line number under ``"_row"``).

    Raises `ValueError` naming the file and row for an unreadable row or an unknown field.
    """
    import csv
    import io
    import json

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: manifest not found")
    rows: list[tuple[int, dict]] = []
    text = _io.read_text(p, "manifest", encoding="utf-8-sig")
    if "\x00" in text:
        raise ValueError(f"{p}: not a text manifest (it holds NUL bytes)")
    if p.suffix.lower() == ".csv":
        reader = csv.DictReader(io.StringIO(text, newline=""))
        try:
            for row in reader:
                extra = row.pop(None, None)
                if extra:
                    raise ValueError(f"{p}:{reader.line_num}: more values than the header has fields")
                fields = {key.strip(): v.strip() for key, v in row.items() if key is not None and v}
                rows.append((reader.line_num, fields))
        except csv.Error as err:
            raise ValueError(f"{p}:{reader.line_num}: not a CSV row ({err})") from None
    elif p.suffix.lower() in (".jsonl", ".ndjson"):
        for k, line in enumerate(text.splitlines(), start=1):
            if line.strip():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError as err:
                    raise ValueError(f"{p}:{k}: not a JSON object ({err.msg})") from None
                if not isinstance(row, dict):
                    raise ValueError(f"{p}:{k}: expected a JSON object of fields")
                rows.append((k, row))
    else:
        raise ValueError(f"{p}: expected a .csv or .jsonl manifest")
    jobs = []
    for k, row in rows:
        unknown = set(row) - set(JOB_FIELDS)
        if unknown:
            raise ValueError(f"{p}:{k}: unknown fields {sorted(unknown)}; known: {', '.join(JOB_FIELDS)}")
        row["_row"] = k
        jobs.append(row)
    if not jobs:
        raise ValueError(f"{p}: no jobs in the manifest")
    return jobs


def load_head(head=None) -> Head:
    """`head` as a `Head`: None for the shipped default, a folder (loaded once per process,
    `jaxtalk.render._cache`), or a `Head` as it is."""
    return _cache.head(head)


class Renderer:
    """Renders checked jobs (`check_job`): heads, parameter files and compiled programs come from
    the process's one cache (`jaxtalk.render._cache`), so each is loaded and compiled once."""

    def render(self, job: dict, *, quiet: bool = False) -> str:
        """Render one job; returns its summary line."""
        return self.render_counted(job, quiet=quiet)[0]

    def render_counted(self, job: dict, *, quiet: bool = False) -> tuple[str, int]:
        """Render one job; returns its summary line and its number of frames."""
        from jaxtalk import speech

        with _io.Outputs(overwrite=bool(job.get("force"))) as out:
            # every output claimed before any work: a path that cannot be written fails at once
            video, timeline, wav = claim_outputs(out, job)
            head = _cache.head(job.get("head") or None, job.get("size") or None)
            if "text" in job:
                utt = speech.say_text(job["text"], voice=job.get("voice"), rate=job.get("rate"))
            elif "alignment" in job:
                utt = speech.from_alignment(job["audio"], job["alignment"])
            else:
                utt = speech.from_transcript(job["audio"], job["transcript"])
            synth = _cache.synthesiser(head, job["mode"], job["kernel"], job["grid"])
            params = job.get("params")
            if params is not None and params != "uniform":
                params = _cache.params(params)
            fps = job["fps"]
            p = plan(utt, head, fps=fps, params=params)
            synthesised = synth.frames(p)
            frames, anim = idle.living_frames(synthesised, head.idle, utt.phones, p.times, fps, job)
            if not quiet and sys.stderr.isatty() and len(p.times) > 2 * fps:
                frames = _progress(frames, len(p.times))
            write_video_to(video, frames, utt.audio, utt.sample_rate, fps=fps)
            if timeline is not None:
                speech.write_timeline(timeline, utt, sound_file=job.get("wav"))
            if wav is not None:
                write_wav(wav, utt.audio, utt.sample_rate, overwrite=True)
        line = (f"wrote {job['out']}: {len(p.times)} frames at {fps:g} fps, {utt.duration:.2f} s, "
                f"{len(utt.phones)} phones, head {head.name!r}, mode {job['mode']}"
                f"{_living(anim)}")  # fmt: skip
        return line, len(p.times)


def _living(anim) -> str:
    """What the summary line says of an animation: nothing for a still face without blinks."""
    parts = ["moving"] if anim.poses is not None else []
    if anim.blinks:
        parts.append(f"{len(anim.blinks)} blink{'s' if len(anim.blinks) != 1 else ''}")
    return (", " + ", ".join(parts)) if parts else ""


def _progress(frames, total):
    try:
        from tqdm import tqdm
    except ImportError:  # no progress bar without tqdm; the render itself is unaffected
        yield from frames
        return
    yield from tqdm(frames, total=total, unit="frame", leave=False)
