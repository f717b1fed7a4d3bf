"""Speech front ends: text, recorded audio or alignment files → `Utterance`.

Every front end produces one thing, an `Utterance`: float32 mono audio, its sample rate, ARPAbet
phones (``jaxtalk.phones.VISEMES``) tiling the audio, and words with times where known.

- `say_text` — text through espeak-ng (embedded, the default engine), or Flite / Festival when
  installed on the system.
- `from_transcript` — the user's audio and what it says, force-aligned with pocketsphinx.
- `from_alignment` — the user's audio with a Praat TextGrid, HTK/Festival ``.lab`` or GRID
  ``.align`` file.
- `read_audio`, `read_textgrid`, `read_lab`, `read_grid_align`, `write_textgrid`, `write_lab`,
  `write_timeline` / `read_timeline` — the formats on their own.

Run ``python -m jaxtalk.speech --help`` for the command line.
"""

from jaxtalk.speech.espeak import synthesize as synthesize
from jaxtalk.speech.files import AlignmentError as AlignmentError
from jaxtalk.speech.files import from_alignment as from_alignment
from jaxtalk.speech.files import grid_transcript as grid_transcript
from jaxtalk.speech.files import read_audio as read_audio
from jaxtalk.speech.files import read_grid_align as read_grid_align
from jaxtalk.speech.files import read_lab as read_lab
from jaxtalk.speech.files import read_textgrid as read_textgrid
from jaxtalk.speech.files import read_timeline as read_timeline
from jaxtalk.speech.files import timeline as timeline
from jaxtalk.speech.files import write_lab as write_lab
from jaxtalk.speech.files import write_textgrid as write_textgrid
from jaxtalk.speech.files import write_timeline as write_timeline
from jaxtalk.speech.forced import align as align
from jaxtalk.speech.forced import align_file as align_file
from jaxtalk.speech.utterance import Interval as Interval
from jaxtalk.speech.utterance import Utterance as Utterance

#: The user's audio and what it says → Utterance (pocketsphinx forced alignment).
from_transcript = align_file

ENGINES = ("espeak", "flite", "festival")


def say_text(text: str, *, engine: str = "espeak", voice: str | None = None, rate: int | None = None,
             pitch: int | None = None) -> Utterance:  # fmt: skip
    """Text → Utterance with a TTS engine.

    **Arguments:**

    - `text`: what to say.
    - `engine`: ``"espeak"`` (default, embedded), or ``"flite"`` / ``"festival"`` when installed
      on the system (`jaxtalk.speech.system`).
    - `voice`, `rate` (words per minute), `pitch` (0 … 100): espeak-ng options (Flite takes
      `voice` only; Festival none).

    The speech ends with at least `utterance.REST_TAIL` (0.2 s) of silence, audio included, so
    that a video of it ends with the mouth at rest rather than on the last phone.
    """
    from jaxtalk.speech import espeak, system
    from jaxtalk.speech.utterance import ending_at_rest

    if engine == "espeak":
        utt = synthesize(
            text,
            voice=voice or espeak.DEFAULT_VOICE,
            rate=espeak.DEFAULT_RATE if rate is None else rate,
            pitch=espeak.DEFAULT_PITCH if pitch is None else pitch,
        )
    elif engine == "flite":
        utt = system.flite(text, voice=voice)
    elif engine == "festival":
        utt = system.festival(text)
    else:
        raise ValueError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    return ending_at_rest(utt)
