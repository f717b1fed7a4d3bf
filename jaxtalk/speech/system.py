"""Flite and Festival, when installed on the system: the closest living relatives of the paper's
FreeTTS (a Java port of Flite, itself derived from Festival).

Detected at run time on the PATH; asking for one that is absent is a clear error saying how to
install it. Neither is ever needed by the rest of jaxtalk.

- **Flite**: ``flite -psdur`` prints each phone with its end time; the audio comes from ``-o``.
- **Festival**: a batch script synthesises the text, saves the wave and prints every item of the
  utterance's ``Segment`` relation with its end time.

Both use Festival's "radio" phone set, mapped to ARPAbet by `jaxtalk.phones`.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from jaxtalk import phones as _phones
from jaxtalk.speech.files import read_audio
from jaxtalk.speech.utterance import Interval, Utterance, split_interval, tile

_INSTALL = {
    "flite": "install it with your package manager, e.g. `apt-get install flite`",
    "festival": "install it with your package manager, e.g. `apt-get install festival festvox-kallpc16k`",
}


def available(engine: str) -> bool:
    """Whether `engine` (``"flite"`` or ``"festival"``) is on the PATH."""
    return shutil.which(engine) is not None


def _require(engine: str) -> str:
    exe = shutil.which(engine)
    if exe is None:
        raise RuntimeError(f"{engine}: not installed (not found on the PATH); {_INSTALL[engine]}")
    return exe


def _check_text(text: str) -> str:
    if not isinstance(text, str):
        raise ValueError(f"text: expected a string, got {type(text).__name__}")
    if not text.strip():
        raise ValueError("text: expected something to say, got an empty or blank string")
    return " ".join(text.split())


def _phones_from_ends(pairs: list[tuple[str, float]], duration: float, engine: str) -> tuple[Interval, ...]:
    out: list[Interval] = []
    start = 0.0
    for name, end in pairs:
        try:
            mapped = _phones.to_arpabet(name, "festival")
        except ValueError:
            raise RuntimeError(f"{engine}: emitted phone {name!r}, which jaxtalk cannot map") from None
        if end > start:
            out.extend(split_interval(mapped, start, min(end, duration)))
        start = max(start, end)
    if not any(p.label != _phones.SILENCE for p in out):
        raise ValueError(f"text: {engine} produced no speech")
    return tile(out, duration)


def flite(text: str, *, voice: str | None = None) -> Utterance:
    """Speak `text` with the system's Flite; phone times from ``-psdur``."""
    exe = _require("flite")
    text = _check_text(text)
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "out.wav"
        cmd = [exe, "-t", text, "-o", str(wav), "-psdur"]
        if voice:
            cmd += ["-voice", voice]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0 or not wav.exists():
            raise RuntimeError(f"flite: failed ({proc.stderr.strip()[-200:]})")
        audio, rate = read_audio(wav)
    tokens = proc.stdout.split()
    pairs = []
    for tok in tokens:
        if ":" in tok:  # name:end
            name, _, end = tok.rpartition(":")
            try:
                pairs.append((name, float(end)))
            except ValueError:
                continue
    if not pairs:  # older output: "name end name end ..."
        it = iter(tokens)
        for name, end in zip(it, it, strict=False):
            try:
                pairs.append((name, float(end)))
            except ValueError:
                continue
    return Utterance(audio, rate, _phones_from_ends(pairs, len(audio) / rate, "flite"), (), "flite")


_FESTIVAL_SCRIPT = """
(set! utt (Utterance Text "{text}"))
(utt.synth utt)
(utt.save.wave utt "{wav}" 'riff)
(mapcar (lambda (s) (format t "SEG %s %f\\n" (item.name s) (item.feat s "end")))
        (utt.relation.items utt 'Segment))
(mapcar (lambda (w) (format t "WORD %s\\n" (item.name w))) (utt.relation.items utt 'Word))
"""


def festival(text: str) -> Utterance:
    """Speak `text` with the system's Festival; phone times from the Segment relation."""
    exe = _require("festival")
    text = _check_text(text).replace("\\", " ").replace('"', " ")
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "out.wav"
        script = Path(tmp) / "say.scm"
        script.write_text(_FESTIVAL_SCRIPT.format(text=text, wav=wav))
        proc = subprocess.run([exe, "-b", str(script)], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0 or not wav.exists():
            raise RuntimeError(f"festival: failed ({(proc.stderr or proc.stdout).strip()[-300:]})")
        audio, rate = read_audio(wav)
    pairs = []
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "SEG":
            pairs.append((parts[1], float(parts[2])))
    return Utterance(audio, rate, _phones_from_ends(pairs, len(audio) / rate, "festival"), (), "festival")
