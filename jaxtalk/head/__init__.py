"""A talking head: one image per viseme, its 22 feature points, fixed anchors, and the shape model.

**The head format** is a folder:

- ``head.toml`` — the manifest: ``name``, ``source``, ``licence``, ``attribution``,
  ``image_size = [width, height]``, ``point_names`` (the 22 MPEG-4 FDP ids, in order, see
  `jaxtalk.features`), and ``anchors = [[x, y], …]``: points that stay fixed while speaking (eye
  corners, nose, image border). Optional: ``face = "continuous"``, where the ``samples`` mode takes
  only the mouth, jaw and chin from each chosen sample and the rest of the face from
  ``SIL.png`` (`Head.mouth_mask`); without it (``"whole"``) each sample's whole face is shown.
- ``<PHONE>.png`` — one RGB image per viseme, named by ARPAbet phone (``AA.png`` … ``Z.png``)
  plus ``SIL.png`` for silence. A head may lack some phones: they borrow from their viseme class
  (`jaxtalk.phones.borrow`), but every phone must be covered.
- ``points.json`` — ``{"point_names": [...], "visemes": {"AA": [[x, y], …22], …}}``: the feature
  points of each image, (x, y) pixel coordinates (x = column, y = row).
- ``coarticulation.npz`` (optional) — coarticulation parameters fitted to this head's lip tracks
  (`jaxtalk.coarticulation.FittedParams`, written by ``python -m fitting``); the renderer uses them
  unless told otherwise.
- ``samples.json`` and ``samples/`` (optional) — more real frames of each phone, for the
  renderer's ``samples`` mode (unit selection): ``{"format": 1, "samples": {"AA": [{"image":
  "samples/AA-1.webp", "points": [[x, y], …22]}, …], …}}``. A phone's viseme image (``AA.png``) is
  always its sample 0; ``samples.json`` lists the others, of phones that have their own image, each
  an RGB image of the head's size (lossless WebP as written; JPEG or PNG are read too) with its 22
  points. A head without the file has one sample per viseme. ``samples-appearance.npy``
  (optional, written with them) caches `Head.sample_appearance`, which the renderer's unit
  selection reads.
- ``idle.npz`` (optional) — the speaker's blinks and head motion, measured on the recordings the
  head was built from (`jaxtalk.living`, written by ``python -m jaxtalk.capture idle`` and
  ``capture build``); without it the head neither blinks nor moves.
- ``footage.npz`` (optional) — every tracked frame of the head's takes, by reference to their
  videos, for the renderer's ``footage`` mode (`Footage`; written by ``python -m jaxtalk.capture
  footage``).

`Head.load` validates everything and fails with a `HeadError` naming the file. The PCA shape
model (paper §5) is fitted on load from the visemes' points.

The modules: `_model` (`Head` and its checks), `_folder` (the folder format, read and written),
`_footage` (the footage and its videos),
`_appearance` (the samples' appearance distances), `_sheet` (the contact sheet) and `_cli`
(``python -m jaxtalk.head show``, `main`).
"""

from jaxtalk.head._appearance import colour_unmatched as colour_unmatched
from jaxtalk.head._appearance import sample_appearance as sample_appearance
from jaxtalk.head._cli import main as main
from jaxtalk.head._folder import APPEARANCE as APPEARANCE
from jaxtalk.head._folder import MANIFEST as MANIFEST
from jaxtalk.head._folder import PARAMS as PARAMS
from jaxtalk.head._folder import POINTS as POINTS
from jaxtalk.head._folder import SAMPLES as SAMPLES
from jaxtalk.head._folder import SAMPLES_FORMAT as SAMPLES_FORMAT
from jaxtalk.head._folder import HeadError as HeadError
from jaxtalk.head._footage import FOOTAGE as FOOTAGE
from jaxtalk.head._footage import Footage as Footage
from jaxtalk.head._footage import FootageError as FootageError
from jaxtalk.head._model import MIN_SEPARATION as MIN_SEPARATION
from jaxtalk.head._model import Head as Head
from jaxtalk.head._model import default_head_path as default_head_path
from jaxtalk.head._model import load_default as load_default
from jaxtalk.head._sheet import contact_sheet as contact_sheet
