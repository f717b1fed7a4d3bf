"""A living face: blinks and head motion, learned from the recordings a head was built from.

A head may carry ``idle.npz`` (written by ``python -m jaxtalk.capture idle`` and by ``capture
build``), with three parts, each optional:

- **Blinks**: short sequences of the eye region of the speaker's own blinks, in the head's
  stabilised crop (``blink_frames``, ``blink_lengths``: every sequence starts and ends with open
  eyes), the region's box and soft mask, and the speaker's blink statistics measured on the
  corpus: rate per minute and every blink's duration. The renderer places blinks by a renewal
  process fitted to the rate (`place_blinks`) and shows each sequence's eyes under the mask,
  brought to the rendered face's colour (`composite_blink`). The mask lies above the nose: a
  blink never touches the mouth.
- **Head motion**: the stabilising transforms of the tracks are the recorded head motion. Each
  frame's pose relative to its clip's mean is four numbers (`motion_params`): the displacement of
  a pivot (dx, dy, pixels of the crop), a rotation θ (radians) and a log scale. An autoregressive
  model of order p per number, fitted apart for rest and for speech (`fit_motion`), generates a
  new path for every utterance (`motion_path`), and each rendered frame is resampled by that
  small similarity (`move`), its border clamped to the frame's own edge (no black edges).
- **Posture**: how each recorded take held the mouth at rest, as offsets of the feature points
  from the takes' mean (``posture_offsets``). The speaker's jaw, lips and head pitch sit a little
  differently in every take, by a few pixels, the same through the take. `posed` moves a plan's
  targets by one recorded take's posture (`posture`, picked by the seed and the utterance), so
  that a rendered take sits its own way rather than on the fitted mean; the renderer does not
  apply it by default.

Conventions as in the engine: points (x, y) pixels; times in seconds; frames (H, W, 3) uint8.
Everything random takes a `numpy.random.Generator`; the renderer seeds it from its ``seed``, so the
same seed gives the same video.

The modules: `_file` (``idle.npz``: `Idle`, `Blinks`, `Motion`, `load`), `_motion` (the motion
model's arithmetic: a new path, a pose's similarity), `_measure` (blinks and
head motion measured on tracked video, at capture time and in the benchmarks) and `_animate` (the
animation at render time: `animate`, `apply`, `living_frames`).
"""

from jaxtalk.living._animate import Animation as Animation
from jaxtalk.living._animate import animate as animate
from jaxtalk.living._animate import apply as apply
from jaxtalk.living._animate import blink_frame as blink_frame
from jaxtalk.living._animate import closures as closures
from jaxtalk.living._animate import composite_blink as composite_blink
from jaxtalk.living._animate import living_frames as living_frames
from jaxtalk.living._animate import move as move
from jaxtalk.living._animate import place_blinks as place_blinks
from jaxtalk.living._animate import posed as posed
from jaxtalk.living._animate import posture as posture
from jaxtalk.living._animate import speech_mask as speech_mask
from jaxtalk.living._file import CLOSURES as CLOSURES
from jaxtalk.living._file import FORMAT as FORMAT
from jaxtalk.living._file import IDLE as IDLE
from jaxtalk.living._file import INTERVAL_SHAPE as INTERVAL_SHAPE
from jaxtalk.living._file import PARAMS as PARAMS
from jaxtalk.living._file import STATES as STATES
from jaxtalk.living._file import Blinks as Blinks
from jaxtalk.living._file import Idle as Idle
from jaxtalk.living._file import Motion as Motion
from jaxtalk.living._file import load as load
from jaxtalk.living._file import stationary as stationary
from jaxtalk.living._measure import band_power as band_power
from jaxtalk.living._measure import blink_events as blink_events
from jaxtalk.living._measure import fit_motion as fit_motion
from jaxtalk.living._measure import motion_params as motion_params
from jaxtalk.living._measure import similarity_params as similarity_params
from jaxtalk.living._motion import motion_path as motion_path
from jaxtalk.living._motion import pose_matrix as pose_matrix
from jaxtalk.living._motion import similarity_matrix as similarity_matrix
