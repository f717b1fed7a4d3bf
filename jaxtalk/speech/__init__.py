"""Speech front ends: text, recorded audio or alignment files → `Utterance`.

Every front end produces one thing, an `Utterance`: float32 mono audio, its sample rate, ARPAbet
phones (``jaxtalk.phones.VISEMES``) tiling the audio, and words with times where known.

- `say_text` (= `synthesize`) — text through espeak-ng (embedded, the default engine).
- `from_alignment` — the user's audio with a Praat TextGrid, HTK/Festival ``.lab`` or GRID
  ``.align`` file.
- `read_audio`, `read_textgrid`, `read_lab`, `read_grid_align`, `write_textgrid`, `write_lab`,
  `write_timeline` / `read_timeline` — the formats on their own.

Run ``python -m jaxtalk.speech --help`` for the command line.
"""

from jaxtalk.speech.alignment import AlignmentError as AlignmentError
from jaxtalk.speech.alignment import from_alignment as from_alignment
from jaxtalk.speech.alignment import read_audio as read_audio
from jaxtalk.speech.alignment import read_grid_align as read_grid_align
from jaxtalk.speech.alignment import read_lab as read_lab
from jaxtalk.speech.alignment import read_textgrid as read_textgrid
from jaxtalk.speech.alignment import read_timeline as read_timeline
from jaxtalk.speech.alignment import timeline as timeline
from jaxtalk.speech.alignment import write_lab as write_lab
from jaxtalk.speech.alignment import write_textgrid as write_textgrid
from jaxtalk.speech.alignment import write_timeline as write_timeline
from jaxtalk.speech.espeak import synthesize as synthesize
from jaxtalk.speech.utterance import Interval as Interval
from jaxtalk.speech.utterance import Utterance as Utterance

#: Text → Utterance with the default engine (espeak-ng).
say_text = synthesize
