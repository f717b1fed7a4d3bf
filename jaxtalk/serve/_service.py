"""What the server does, apart from HTTP: the configured heads and voices, the checks of a request,
the shared synthesisers, the bounded queue, and the render of a request to an mp4 or a stream.

Renders run on a pool of worker threads (XLA releases the GIL while it computes, and the TTS engine
holds its own lock). A request is admitted when fewer than ``workers + queue`` are running or
waiting; otherwise it is refused at once with `Busy` (HTTP 429), so a burst never piles up
unbounded work.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import tempfile
import threading
from collections.abc import AsyncIterator, Callable
from pathlib import Path

from jaxtalk.head import Head
from jaxtalk.render import (
    CHUNK,
    DEFAULT_FPS,
    DEFAULT_MODE,
    RenderSettings,
    SourceError,
    Synthesiser,
    coarticulation,
    default_mode,
    load_head,
    modes_of,
    plan,
    resolve_mode,
    source_kind,
    synthesiser,
)
from jaxtalk.serve import _stream

#: espeak-ng's English voices offered by the page (the heads' phones are English ARPAbet).
ESPEAK_VOICES = (
    ("en-us", "American English"),
    ("en-us+f3", "American English, higher"),
    ("en-us+m3", "American English, lower"),
    ("en", "British English"),
    ("en-gb-x-rp", "British English, received pronunciation"),
    ("en-gb-scotland", "Scottish English"),
)
DEFAULT_VOICE = "en-us"
#: espeak-ng's own default rate, words per minute.
DEFAULT_RATE = 175
#: Speaking rates espeak-ng takes, words per minute.
RATES = (80, 450)
#: The fields of a request; anything else is refused, naming it.
FIELDS = ("text", "voice", "rate", "mode", "head", "motion", "blinks", "seed", "transcript", "audio",
          "alignment")  # fmt: skip
#: The alignment formats an upload may be, by suffix (`jaxtalk.speech.from_alignment`).
ALIGNMENT_SUFFIXES = (".textgrid", ".lab", ".align")


class FieldError(ValueError):
    """Bad input: `field` names the request's field, the message says what was expected."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class Busy(RuntimeError):
    """Every worker is busy and the queue is full."""


@dataclasses.dataclass(frozen=True)
class Limits:
    """The server's limits: characters of text, bytes of an upload (audio and alignment together),
    renders at once (`workers`) and waiting (`queue`)."""

    max_chars: int = 500
    max_upload: int = 20 * 2**20
    workers: int = 4
    queue: int = 12

    def __post_init__(self) -> None:
        for name in ("max_chars", "max_upload", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a positive number, got {getattr(self, name)}")
        if self.queue < 0:
            raise ValueError(f"queue: expected 0 or more, got {self.queue}")


@dataclasses.dataclass(frozen=True)
class Upload:
    """An uploaded file: the name the client gave it and its bytes."""

    filename: str
    data: bytes


@dataclasses.dataclass(frozen=True)
class Request:
    """A checked request: text (or an upload with its transcript or alignment) and the settings."""

    head: str
    mode: str
    voice: str
    rate: int | None
    settings: RenderSettings
    text: str | None = None
    audio: Upload | None = None
    transcript: str | None = None
    alignment: Upload | None = None


@dataclasses.dataclass
class Prepared:
    """An utterance planned for a head, ready to be rendered: the timeline goes out first."""

    utterance: object
    plan: object
    head: Head
    synth: Synthesiser
    settings: RenderSettings

    def timeline(self) -> dict:
        from jaxtalk import speech

        data = speech.timeline(self.utterance)
        data["metadata"].pop("soundFile", None)
        data["metadata"]["fps"] = DEFAULT_FPS
        data["metadata"]["frames"] = len(self.plan.times)
        return data

    def frames(self, window: int = 8 * CHUNK):
        """The frames, living (`jaxtalk.living`), made `window` at a time (`Synthesiser.frames`)."""
        p = self.plan
        s = self.settings
        frames, _ = self.synth.living_frames(p, self.utterance.phones, DEFAULT_FPS, motion=s.moving,
                                             blinks=s.blinks, seed=s.seed, window=window)  # fmt: skip
        return frames


def _voices() -> list[dict]:
    from jaxtalk.speech import system

    out = [{"id": v, "label": f"{label} (espeak-ng)", "engine": "espeak", "rate": True}
           for v, label in ESPEAK_VOICES]  # fmt: skip
    if system.available("flite"):
        out.append({"id": "flite", "label": "Flite (kal)", "engine": "flite", "rate": False})
    if system.available("festival"):
        out.append({"id": "festival", "label": "Festival", "engine": "festival", "rate": False})
    return out


class Service:
    """The configured heads (name → folder; ``None`` for the shipped GRID head), one `Synthesiser`
    per head and mode shared by every request, and the worker pool."""

    def __init__(self, heads: dict[str, str | None] | None = None, *, limits: Limits | None = None) -> None:
        self.limits = limits or Limits()
        _single_threaded_blas()
        self.heads: dict[str, Head] = {}
        for name, folder in (heads or {"": None}).items():
            head = load_head(folder)
            key = name or head.name
            if key in self.heads:
                raise ValueError(f"head {folder}: the name {key!r} is taken by another head; "
                                 f"give it one with NAME=FOLDER")  # fmt: skip
            self.heads[key] = head
        self.default_head = next(iter(self.heads))
        self.voices = _voices()
        self._voice = {v["id"]: v for v in self.voices}
        self._pool = concurrent.futures.ThreadPoolExecutor(
            self.limits.workers, thread_name_prefix="jaxtalk-render"
        )
        self._lock = threading.Lock()
        self._admitted = 0
        self.served = {"render": 0, "stream": 0, "cancelled": 0, "refused": 0, "failed": 0}

    # ------------------------------------------------------------------ the state
    def health(self) -> dict:
        with self._lock:
            admitted, served = self._admitted, dict(self.served)
        return {"status": "ok", "heads": list(self.heads), "busy": admitted,
                "capacity": self.limits.workers + self.limits.queue, "workers": self.limits.workers,
                "served": served}  # fmt: skip

    def describe_heads(self) -> dict:
        return {
            "heads": [{"name": name, "size": list(h.size), "visemes": len(h.images),
                       "samples": sum(len(s) for s in h.samples.values()), "living": h.idle is not None,
                       "attribution": h.attribution, "modes": list(modes_of(h)),
                       "default_mode": default_mode(h)}
                      for name, h in self.heads.items()],
            "default": self.default_head,
            "modes": list(modes_of(self.heads[self.default_head])),
            "default_mode": default_mode(self.heads[self.default_head]),
        }  # fmt: skip

    def synthesiser(self, head: str, mode: str) -> Synthesiser:
        """The shared `Synthesiser` of a head and mode, made (and compiled) on first use."""
        return synthesiser(self.heads[head], mode)

    def warm(self) -> None:
        """Compile the default head's default mode, and the coarticulation blend for every length
        of text the server takes (`jaxtalk.render.plan` pads to powers of two), before the first
        request."""
        prepared = self.prepare(self.check({"text": "Hello."}))
        for _ in prepared.frames():
            pass
        sentence = "Bob bought a big map of the old town for his trip. "
        k = 1
        while len(sentence) * k <= self.limits.max_chars:
            self.prepare(self.check({"text": (sentence * k).strip()}))
            k *= 2

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ checks
    def check(self, fields: dict) -> Request:
        """A request's fields (JSON values, or form strings and `Upload`s) checked; `FieldError`
        names the first bad one."""
        for name in fields:
            if name not in FIELDS:
                raise FieldError(name, f"{name}: unknown field; expected some of {', '.join(FIELDS)}")
        head = _text_field(fields, "head") or self.default_head
        if head not in self.heads:
            raise FieldError("head", f"head: expected one of {', '.join(self.heads)}, got {head!r}")
        modes = modes_of(self.heads[head])
        mode = resolve_mode(self.heads[head], _text_field(fields, "mode") or DEFAULT_MODE)
        if mode not in modes:
            raise FieldError(
                "mode",
                f"mode: expected one of {DEFAULT_MODE}, {', '.join(modes)} for head {head!r}, got {mode!r}",
            )
        voice = _text_field(fields, "voice") or DEFAULT_VOICE
        if voice not in self._voice:
            raise FieldError("voice", f"voice: expected one of {', '.join(self._voice)}, got {voice!r}")
        rate = _int_field(fields, "rate")
        if rate is not None:
            if not self._voice[voice]["rate"]:
                raise FieldError("rate", f"rate: the voice {voice!r} speaks at its own rate; leave rate out")
            if not RATES[0] <= rate <= RATES[1]:
                raise FieldError(
                    "rate", f"rate: expected {RATES[0]} … {RATES[1]} words per minute, got {rate}"
                )
        given = {name: fields.get(name) for name in ("motion", "blinks")}
        given["seed"] = _int_field(fields, "seed")
        try:
            settings = RenderSettings.create({**given, "mode": mode})
        except ValueError as err:
            raise FieldError(str(err).split(":")[0], str(err)) from None
        common = {"head": head, "mode": mode, "voice": voice, "rate": rate, "settings": settings}
        audio, text = fields.get("audio"), fields.get("text")
        transcript, alignment = fields.get("transcript"), fields.get("alignment")
        has_audio = audio not in (None, "")
        # what each field holds comes first where the form's order puts it (text before the
        # combination of fields; an upload's type before "not both")
        if not has_audio and text is not None:
            if not isinstance(text, str):
                raise FieldError("text", f"text: expected a string, got {type(text).__name__}")
            if not text.strip():
                raise FieldError("text", "text: expected something to say, got an empty or blank string")
            if len(text) > self.limits.max_chars:
                raise FieldError(
                    "text", f"text: expected at most {self.limits.max_chars} characters, got {len(text)}"
                )
        if has_audio and not isinstance(audio, Upload):
            raise FieldError("audio", "audio: expected an uploaded file (multipart/form-data)")
        try:
            source_kind(
                text=(text not in (None, "")) if has_audio else text is not None,
                audio=has_audio,
                transcript=transcript not in (None, ""),
                alignment=alignment not in (None, ""),
            )
            rule = None
        except SourceError as err:
            rule = err.rule
        if rule == "neither":
            raise FieldError("text", "text: expected what to say (or an audio upload)")
        if rule == "text with audio fields":
            name = "transcript" if transcript not in (None, "") else "alignment"
            raise FieldError(name, f"{name}: only goes with an audio upload")
        if rule == "both":
            raise FieldError("text", "text: give text or an audio upload, not both")
        if not has_audio:
            return Request(text=text, **common)
        if not audio.data:
            raise FieldError("audio", f"audio: the upload {audio.filename!r} is empty")
        alignment = None if alignment in (None, "") else alignment
        if alignment is not None and not isinstance(alignment, Upload):
            raise FieldError("alignment", "alignment: expected an uploaded file (.TextGrid, .lab or .align)")
        if rule == "audio needs one":
            raise FieldError("transcript", "transcript: an audio upload needs its transcript or an alignment")
        if rule == "audio both":
            raise FieldError("alignment", "alignment: give a transcript or an alignment, not both")
        if alignment is not None and Path(alignment.filename).suffix.lower() not in ALIGNMENT_SUFFIXES:
            raise FieldError(
                "alignment",
                f"alignment: expected a .TextGrid, .lab or .align file, got {alignment.filename!r}",
            )
        if transcript not in (None, "") and len(transcript) > self.limits.max_chars:
            raise FieldError(
                "transcript",
                f"transcript: expected at most {self.limits.max_chars} characters, got {len(transcript)}",
            )
        return Request(audio=audio, transcript=transcript or None, alignment=alignment, **common)  # fmt: skip

    # ------------------------------------------------------------------ rendering
    def prepare(self, req: Request) -> Prepared:
        """The utterance of a request (TTS, or the upload aligned) planned for its head."""
        utt = self._utterance(req)
        head = self.heads[req.head]
        synth = self.synthesiser(req.head, req.mode)
        return Prepared(utt, plan(utt, head, params=coarticulation(head)), head, synth, req.settings)

    def _utterance(self, req: Request):
        from jaxtalk import speech

        if req.text is not None:
            engine = self._voice[req.voice]["engine"]
            try:
                if engine == "espeak":
                    return speech.say_text(req.text, voice=req.voice, rate=req.rate)
                return speech.say_text(req.text, engine=engine)
            except ValueError as err:
                raise FieldError("text", f"text: {err}") from None
        with tempfile.TemporaryDirectory(prefix="jaxtalk-upload-") as tmp:
            audio_path = Path(tmp) / ("audio" + _safe_suffix(req.audio.filename))
            audio_path.write_bytes(req.audio.data)
            try:
                speech.read_audio(audio_path)
            except ValueError as err:
                msg = str(err).replace(str(audio_path), repr(req.audio.filename))
                raise FieldError("audio", f"audio: not audio that can be read: {msg}") from None
            if req.alignment is not None:
                al_path = Path(tmp) / ("alignment" + Path(req.alignment.filename).suffix.lower())
                al_path.write_bytes(req.alignment.data)
                try:
                    return speech.from_alignment(audio_path, al_path)
                except ValueError as err:
                    msg = str(err).replace(str(al_path), repr(req.alignment.filename))
                    msg = msg.replace(audio_path.name, repr(req.audio.filename))
                    raise FieldError("alignment", f"alignment: {msg}") from None
            try:
                return speech.from_transcript(audio_path, req.transcript)
            except ValueError as err:
                msg = str(err).replace(str(audio_path), repr(req.audio.filename))
                raise FieldError("transcript", f"transcript: {msg}") from None

    def _admit(self) -> None:
        with self._lock:
            if self._admitted >= self.limits.workers + self.limits.queue:
                self.served["refused"] += 1  # under the lock already
                raise Busy(f"busy: {self._admitted} renders running or waiting; try again shortly")
            self._admitted += 1

    def _count(self, what: str) -> None:
        with self._lock:
            self.served[what] += 1

    def _release(self) -> None:
        with self._lock:
            self._admitted -= 1

    def _submit(self, job: Callable[[], object]) -> concurrent.futures.Future:
        self._admit()

        def run():
            try:
                return job()
            finally:
                self._release()

        try:
            return self._pool.submit(run)
        except RuntimeError:  # shut down
            self._release()
            raise

    async def render(self, req: Request) -> tuple[bytes, dict]:
        """The whole mp4 (H.264 + AAC, faststart) of a request, and its timeline."""
        from jaxtalk.render import write_video

        def job():
            prepared = self.prepare(req)
            with tempfile.TemporaryDirectory(prefix="jaxtalk-render-") as tmp:
                out = Path(tmp) / "talk.mp4"
                u = prepared.utterance
                write_video(out, prepared.frames(), u.audio, u.sample_rate, fps=DEFAULT_FPS)
                return out.read_bytes(), prepared.timeline()

        future = self._submit(job)
        try:
            data, timeline = await asyncio.wrap_future(future)
        except FieldError:
            raise
        except Exception:
            self._count("failed")
            raise
        self._count("render")
        return data, timeline

    async def stream(self, req: Request) -> tuple[dict, AsyncIterator[bytes]]:
        """The timeline of a request, once its speech is ready, and its fragmented mp4 as it is
        encoded (`jaxtalk.serve._stream`). Closing the iterator early stops the render."""
        loop = asyncio.get_running_loop()
        ready: asyncio.Future = loop.create_future()
        pieces: asyncio.Queue = asyncio.Queue()
        stop = threading.Event()
        end = object()

        def settle(value=None, error=None) -> None:
            if ready.done():
                return
            if error is not None:
                ready.set_exception(error)
            else:
                ready.set_result(value)

        def job():
            try:
                prepared = self.prepare(req)
            except BaseException as err:
                loop.call_soon_threadsafe(settle, None, err)
                return
            loop.call_soon_threadsafe(settle, prepared.timeline())
            try:
                u = prepared.utterance
                emit = lambda piece: loop.call_soon_threadsafe(pieces.put_nowait, piece)  # noqa: E731
                frames, count = prepared.frames(window=CHUNK), len(prepared.plan.times)
                _stream.encode(frames, count, u.audio, u.sample_rate, DEFAULT_FPS, prepared.head.size, emit,
                               stop.is_set)  # fmt: skip
            except _stream.Cancelled:
                self._count("cancelled")
            except Exception as err:
                self._count("failed")
                loop.call_soon_threadsafe(pieces.put_nowait, err)
            finally:
                loop.call_soon_threadsafe(pieces.put_nowait, end)

        self._submit(job)
        try:
            timeline = await ready
        except BaseException:
            stop.set()
            raise

        async def body() -> AsyncIterator[bytes]:
            try:
                while (piece := await pieces.get()) is not end:
                    if isinstance(piece, Exception):
                        raise piece
                    yield piece
                self._count("stream")
            finally:
                stop.set()

        return timeline, body()


def _single_threaded_blas() -> None:
    """One BLAS thread per caller, for the whole process. OpenBLAS's own thread pool is shut down
    by its fork handler; when a render thread spawns ffmpeg while another is inside a threaded
    BLAS call, that call never returns (seen as a hang in ``dgemm_thread``). The render threads
    share the cores among themselves instead."""
    import threadpoolctl

    threadpoolctl.threadpool_limits(1, user_api="blas")


def _text_field(fields: dict, name: str) -> str | None:
    value = fields.get(name)
    if value is None:
        return None
    if not isinstance(value, str):
        raise FieldError(name, f"{name}: expected a string, got {type(value).__name__}")
    return value.strip()


def _int_field(fields: dict, name: str) -> int | None:
    value = fields.get(name)
    if value is None or value == "":
        return None
    if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
        raise FieldError(name, f"{name}: expected a whole number, got {value!r}")
    try:
        return int(value)
    except (TypeError, ValueError):
        raise FieldError(name, f"{name}: expected a whole number, got {value!r}") from None


def _safe_suffix(filename: str) -> str:
    suffix = Path(filename or "").suffix.lower()
    return suffix if suffix[1:].isalnum() and len(suffix) <= 6 else ".bin"
