"""Text → Utterance with espeak-ng, embedded through the `espeakng-loader` wheel (no system package).

libespeak-ng is driven with ctypes in synchronous mode: PCM comes from the synth callback,
phone start times from its `espeakEVENT_PHONEME` events, word times from `espeakEVENT_WORD`.
Each phone ends where the next begins, so the phones tile the audio exactly. The library is a
process-wide, non-thread-safe singleton: every call holds one lock.

espeak-ng keeps synthesis state across calls in C statics that `espeak_Initialize` does not reset
(its pitch flutter runs on from one utterance into the next), so the same text said twice in one
process came out a few samples apart, its phones up to a millisecond apart. Every synthesis
therefore runs on a freshly loaded library (unloaded and loaded again, ~6 ms), and identical
input gives identical audio in a manifest or a notebook as across processes.
"""

from __future__ import annotations

import _ctypes
import ctypes
import threading
import unicodedata

import numpy as np

from jaxtalk import phones as _phones
from jaxtalk.speech.utterance import Interval, Utterance, split_interval, tile

# speak_lib.h
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_INITIALIZE_DONT_EXIT = 0x8000
_POS_CHARACTER = 1
_CHARS_UTF8 = 1
_EVENT_LIST_TERMINATED, _EVENT_WORD, _EVENT_END, _EVENT_PHONEME = 0, 1, 5, 7
_RATE, _PITCH = 1, 3

DEFAULT_VOICE = "en-us"
DEFAULT_RATE = 175  # words per minute, espeak's own default
DEFAULT_PITCH = 50  # 0 … 100

_lock = threading.Lock()
_state: dict = {}


class _EventId(ctypes.Union):
    _fields_ = (("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8))


class _Event(ctypes.Structure):
    _fields_ = (
        ("type", ctypes.c_int),
        ("unique_identifier", ctypes.c_uint),
        ("text_position", ctypes.c_int),
        ("length", ctypes.c_int),
        ("audio_position", ctypes.c_int),
        ("sample", ctypes.c_int),
        ("user_data", ctypes.c_void_p),
        ("id", _EventId),
    )


_CALLBACK = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event)
)


def _library():
    """Load and initialise libespeak-ng once; return (lib, sample_rate). Caller holds `_lock`."""
    if "lib" in _state:
        return _state["lib"], _state["rate"]
    try:
        import espeakng_loader
    except ImportError as err:
        raise RuntimeError(
            "espeak-ng: the espeakng-loader package is missing (pip install espeakng-loader)"
        ) from err
    lib = ctypes.CDLL(espeakng_loader.get_library_path())
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.espeak_Synth.argtypes = [
        ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint, ctypes.c_uint,
        ctypes.c_void_p, ctypes.c_void_p,
    ]  # fmt: skip
    lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
    lib.espeak_TextToPhonemes.restype = ctypes.c_char_p
    lib.espeak_TextToPhonemes.argtypes = [ctypes.POINTER(ctypes.c_char_p), ctypes.c_int, ctypes.c_int]
    data = espeakng_loader.get_data_path().encode()
    rate = lib.espeak_Initialize(
        _AUDIO_OUTPUT_SYNCHRONOUS, 0, data, _INITIALIZE_PHONEME_EVENTS | _INITIALIZE_DONT_EXIT
    )
    if rate <= 0:
        raise RuntimeError(f"espeak-ng: initialisation failed (data at {data.decode()})")
    collected: dict = {"chunks": [], "events": []}

    def callback(wav, n, events):
        if n > 0:
            collected["chunks"].append(np.ctypeslib.as_array(wav, shape=(n,)).copy())
        i = 0
        while events[i].type != _EVENT_LIST_TERMINATED:
            e = events[i]
            if e.type == _EVENT_PHONEME:
                collected["events"].append(
                    ("phone", e.sample, e.audio_position, e.id.string.decode("ascii", "replace"))
                )
            elif e.type == _EVENT_WORD:
                collected["events"].append(("word", e.sample, e.audio_position, (e.text_position, e.length)))
            i += 1
        return 0

    cb = _CALLBACK(callback)
    lib.espeak_SetSynthCallback(cb)
    _state.update(lib=lib, rate=rate, callback=cb, collected=collected, voice=None)
    return lib, rate


def _unload() -> None:
    """Unload libespeak-ng (caller holds `_lock`): the next `_library()` starts from its initial
    state. Where the platform cannot unload a library, the state simply carries on."""
    lib = _state.get("lib")
    if lib is None:
        return
    lib.espeak_Terminate()
    handle = lib._handle
    _state.clear()
    close = getattr(_ctypes, "dlclose", None) or getattr(_ctypes, "FreeLibrary", None)
    if close is not None:
        close(handle)


def _set_voice(lib, voice: str, rate: int, pitch: int) -> None:
    if _state.get("voice") != voice:
        if lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise ValueError(
                f"voice: espeak-ng has no voice {voice!r} (try en-us, en (British), en-gb-x-rp, en-us+f3)"
            )
        _state["voice"] = voice
    lib.espeak_SetParameter(_RATE, int(rate), 0)
    lib.espeak_SetParameter(_PITCH, int(pitch), 0)


def _clean(text: str) -> str:
    # control characters confuse espeak's text positions; everything else it reads itself
    return "".join(" " if unicodedata.category(ch).startswith("C") else ch for ch in text)


def synthesize(
    text: str,
    *,
    voice: str = DEFAULT_VOICE,
    rate: int = DEFAULT_RATE,
    pitch: int = DEFAULT_PITCH,
) -> Utterance:
    """Speak `text` with espeak-ng.

    **Arguments:**

    - `text`: what to say (any length; long texts are synthesised in one pass, audio kept as
      int16 until the end).
    - `voice`: an espeak-ng voice name, default ``"en-us"`` (also ``"en"``, British English,
      ``"en-gb-x-rp"``, ``"en-us+f3"``…).
    - `rate`: speaking rate in words per minute (80 … 450).
    - `pitch`: base pitch, 0 … 100.

    **Returns:** an `Utterance` whose phones tile the audio and whose words carry their times.
    """
    if not isinstance(text, str):
        raise ValueError(f"text: expected a string, got {type(text).__name__}")
    if not _clean(text).strip():
        raise ValueError("text: expected something to say, got an empty or blank string")
    if not 80 <= int(rate) <= 450:
        raise ValueError(f"rate: expected 80 … 450 words per minute, got {rate}")
    if not 0 <= int(pitch) <= 100:
        raise ValueError(f"pitch: expected 0 … 100, got {pitch}")
    text = _clean(text)
    with _lock:
        if _state.get("spoken"):
            _unload()
        lib, sample_rate = _library()
        _state["spoken"] = True
        _set_voice(lib, voice, rate, pitch)
        collected = _state["collected"]
        collected["chunks"].clear()
        collected["events"].clear()
        data = text.encode("utf-8")
        err = lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
        lib.espeak_Synchronize()
        if err != 0:
            raise RuntimeError(f"espeak-ng: synthesis failed with error {err}")
        chunks, events = list(collected["chunks"]), list(collected["events"])
        collected["chunks"].clear()
        collected["events"].clear()
    pcm = np.concatenate(chunks) if chunks else np.zeros(0, np.int16)
    audio = (pcm.astype(np.float32) / 32768.0).astype(np.float32)
    return _utterance(text, audio, sample_rate, events, voice)


def _utterance(text: str, audio: np.ndarray, sample_rate: int, events, voice: str) -> Utterance:
    duration = len(audio) / sample_rate

    def when(sample: int, ms: int) -> float:
        t = sample / sample_rate
        return t if abs(t - ms / 1000.0) < 0.05 else ms / 1000.0

    starts: list[tuple[float, str]] = []
    words: list[tuple[float, str]] = []
    for kind, sample, ms, value in events:
        if kind == "phone":
            starts.append((when(sample, ms), value))
        else:
            pos, length = value
            words.append((when(sample, ms), text[max(pos - 1, 0) : max(pos - 1, 0) + length]))
    spoken = [
        (t, sym, mapped)
        for t, sym in starts
        if (mapped := _phones.to_arpabet(sym, "espeak", voice=voice)) != ()
    ]
    if not any(m != (_phones.SILENCE,) for _, _, m in spoken) or duration <= 0:
        raise ValueError(f"text: espeak-ng produced no speech for {text[:60]!r} (nothing it can pronounce?)")
    phones: list[Interval] = []
    pending: list[tuple[str, ...]] = []  # phones espeak started at the same sample as the next one
    for i, (t, _sym, mapped) in enumerate(spoken):
        end = min(spoken[i + 1][0] if i + 1 < len(spoken) else duration, duration)
        if end <= t:
            pending.append(mapped)
            continue
        if pending and phones:
            # espeak synthesises e.g. the l of "sells" inside the vowel before it and emits its
            # event at the same sample as the z: give the swallowed phones the last third of
            # the previous phone rather than dropping them
            prev = phones.pop()
            cut = prev.end - (prev.end - prev.start) / 3.0
            phones.append(Interval(prev.label, prev.start, cut))
            swallowed = tuple(p for m in pending for p in m)
            phones.extend(split_interval(swallowed, cut, prev.end))
        pending = []
        phones.extend(split_interval(mapped, t, end))
    tiled = tile(_merge_r(phones), duration)
    return Utterance(audio, sample_rate, tiled, _word_intervals(words, tiled), f"espeak-ng {voice}")


def _word_intervals(words: list[tuple[float, str]], phones: tuple[Interval, ...]) -> tuple[Interval, ...]:
    """Word intervals from espeak's word events, snapped to phone boundaries.

    A word starts at the first non-silent phone that begins at or after its event (espeak emits
    word events a little early, and sometimes merges short words such as "I am") and ends at the
    end of the last non-silent phone before the next word's start. Approximate by nature.
    """
    speech = [p for p in phones if p.label != _phones.SILENCE]
    starts = []
    for t, w in words:
        k = next((i for i, p in enumerate(speech) if p.start >= t - 0.002), None)
        if k is not None and w.strip() and (not starts or k > starts[-1][0]):
            starts.append((k, w.strip()))
    out = []
    for j, (k, w) in enumerate(starts):
        last = (starts[j + 1][0] if j + 1 < len(starts) else len(speech)) - 1
        out.append(Interval(w, speech[k].start, speech[last].end))
    return tuple(out)


def _merge_r(phones: list[Interval]) -> list[Interval]:
    """An r-coloured vowel split into vowel + R may be followed by espeak's own r: one R."""
    out: list[Interval] = []
    for p in phones:
        if out and p.label == "R" and out[-1].label == "R":
            out[-1] = Interval("R", out[-1].start, p.end)
        else:
            out.append(p)
    return out


def text_to_phonemes(text: str, *, voice: str = DEFAULT_VOICE) -> list[list[str]]:
    """espeak-ng's phoneme mnemonics for each word of `text` (no audio), stress marks kept."""
    with _lock:
        lib, _ = _library()
        _set_voice(lib, voice, DEFAULT_RATE, DEFAULT_PITCH)
        buf = ctypes.c_char_p(_clean(text).encode("utf-8"))
        out: list[list[str]] = []
        while buf.value:
            res = lib.espeak_TextToPhonemes(ctypes.byref(buf), _CHARS_UTF8, ord("|") << 8)
            if res is None:
                break
            out.extend([s for s in chunk.split("|") if s] for chunk in res.decode("utf-8", "replace").split())
    return out
