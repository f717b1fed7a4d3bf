"""Render jobs: a job from its fields (the command line's and every manifest row's alike, through
`jaxtalk.render._settings`), config and manifest files, and the render of a job."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

from jaxtalk import _cli, _io, speech
from jaxtalk.head import Head
from jaxtalk.plan import plan
from jaxtalk.render import _cache
from jaxtalk.render._settings import DEFAULT_FPS, Job, RenderSettings, utterance_of
from jaxtalk.render._synth import DEFAULT_MODE
from jaxtalk.render._video import video_output, write_video_to, write_wav

#: The fields of a job: the command line's options, and a manifest's columns.
JOB_FIELDS = (
    "text", "audio", "alignment", "transcript", "out", "head", "voice", "rate", "fps", "size", "mode",
    "kernel", "grid", "params", "motion", "blinks", "seed", "timeline", "wav", "force",
)  # fmt: skip
#: What a job's inputs and outputs are; the other fields are settings, defaulted by the command.
IO_FIELDS = ("text", "audio", "alignment", "transcript", "out")
#: The settings' defaults (`configs/render.toml` lists them); "" and 0 stand for "not set".
DEFAULTS = {"head": "", "voice": "", "rate": 0, "fps": DEFAULT_FPS, "size": 0, "mode": DEFAULT_MODE,
            "kernel": "imq", "grid": "auto", "params": "", "motion": "natural", "blinks": "on",
            "seed": 0}  # fmt: skip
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
    RenderSettings.create(loaded, prefix=f"{p}: ")
    return loaded


def check_job(job: Mapping, *, flag: str = "", check_outputs: bool = True) -> Job:
    """The `Job` of `job` (a mapping of `JOB_FIELDS`; `Job.create` has the rules), or a
    `ValueError` that names the field (as ``--field`` with ``flag="--"``, the command line's
    spelling). Unless `check_outputs` is false (a manifest run decides itself what to do with
    existing outputs), every output must be writable and, without ``force``, new."""
    checked = job if isinstance(job, Job) else Job.create(job, prefix=flag)
    if check_outputs:
        check_outputs_of(checked, flag=flag)
    return checked


def check_outputs_of(job: Job, *, flag: str = "") -> None:
    """A `ValueError` for the first output of `job` that cannot be written: its folder missing or
    not writable, the same path named twice, or an existing output without ``force``."""
    with _io.Outputs(overwrite=job.force) as out:
        claim_outputs(out, job, flag=flag)
        out.discard()


def claim_outputs(out: _io.Outputs, job: Job, *, flag: str = "") -> tuple[Path, Path | None, Path | None]:
    """The temporary paths of `job`'s video, timeline and WAV among `out` (None where not asked)."""
    video = video_output(out, job.out, f"{flag}out" if flag else "out")
    timeline = out.file(job.timeline, f"{flag}timeline" if flag else "timeline") if job.timeline else None
    wav = out.file(job.wav, f"{flag}wav" if flag else "wav") if job.wav else None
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

    def render(self, job: Job, *, quiet: bool = False) -> str:
        """Render one job; returns its summary line."""
        return self.render_counted(job, quiet=quiet)[0]

    def render_counted(self, job: Job, *, quiet: bool = False) -> tuple[str, int]:
        """Render one job; returns its summary line and its number of frames."""
        s = job.settings
        with _io.Outputs(overwrite=job.force) as out:
            # every output claimed before any work: a path that cannot be written fails at once
            video, timeline, wav = claim_outputs(out, job)
            head = _cache.head(s.head, s.size)
            utt = utterance_of(job.source)
            _cli.check_interrupted()
            synth = _cache.synthesiser(head, s.mode, s.kernel, s.grid)
            p = plan(utt, head, fps=s.fps, params=_cache.coarticulation(head, s.params))
            _cli.check_interrupted()
            frames, anim = synth.living_frames(p, utt.phones, s.fps, motion=s.moving, blinks=s.blinks,
                                               seed=s.seed)  # fmt: skip
            if not quiet and sys.stderr.isatty() and len(p.times) > 2 * s.fps:
                frames = _progress(frames, len(p.times))
            write_video_to(video, _interruptible(frames), utt.audio, utt.sample_rate, fps=s.fps)
            if timeline is not None:
                speech.write_timeline(timeline, utt, sound_file=job.wav)
            if wav is not None:
                write_wav(wav, utt.audio, utt.sample_rate, overwrite=True)
            _cli.check_interrupted()  # not one output appears after a Ctrl-C
        line = (f"wrote {job.out}: {len(p.times)} frames at {s.fps:g} fps, {utt.duration:.2f} s, "
                f"{len(utt.phones)} phones, head {head.name!r}, "
                f"mode {synth.mode}{_living(anim)}")  # fmt: skip
        return line, len(p.times)


def _living(anim) -> str:
    """What the summary line says of an animation: nothing for a still face without blinks."""
    parts = ["moving"] if anim.poses is not None else []
    if anim.blinks:
        parts.append(f"{len(anim.blinks)} blink{'s' if len(anim.blinks) != 1 else ''}")
    return (", " + ", ".join(parts)) if parts else ""


def _interruptible(frames):
    for frame in frames:
        _cli.check_interrupted()
        yield frame


def _progress(frames, total):
    try:
        from tqdm import tqdm
    except ImportError:  # no progress bar without tqdm; the render itself is unaffected
        yield from frames
        return
    yield from tqdm(frames, total=total, unit="frame", leave=False)
