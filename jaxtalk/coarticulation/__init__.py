"""Cohen–Massaro coarticulation (paper eqs. 11–12), the corrections fitted on top of it, and the
parameter file.

Conventions: times are in seconds; a *segment* is one spoken phone, with the index of its viseme
(a row of the targets and parameter tables), its start and end. Targets and parameters are per
viseme × principal component: arrays of shape (n_visemes, n_pcs).

The modules, in the order a reader meets them:

- `_dominance`: the paper's dominance functions and blend (`DominanceParams`, `Segments`,
  `dominance`, `blend`), and the linear and step baselines; its docstring gives the conventions
  and the log-space blend.
- `_corrections`: what the renderer adds to the blend during speech (`Context`, `Units`,
  `Articulation`).
- `_file`: the parameter file (`FittedParams`).
"""

from jaxtalk.coarticulation._corrections import Articulation as Articulation
from jaxtalk.coarticulation._corrections import Context as Context
from jaxtalk.coarticulation._corrections import Correction as Correction
from jaxtalk.coarticulation._corrections import PhoneTrack as PhoneTrack
from jaxtalk.coarticulation._corrections import Units as Units
from jaxtalk.coarticulation._corrections import speech_weight as speech_weight
from jaxtalk.coarticulation._corrections import viseme_at as viseme_at
from jaxtalk.coarticulation._dominance import DEFAULT_HALF_WINDOW as DEFAULT_HALF_WINDOW
from jaxtalk.coarticulation._dominance import BlendWindow as BlendWindow
from jaxtalk.coarticulation._dominance import DominanceParams as DominanceParams
from jaxtalk.coarticulation._dominance import Segments as Segments
from jaxtalk.coarticulation._dominance import blend as blend
from jaxtalk.coarticulation._dominance import blend_weights as blend_weights
from jaxtalk.coarticulation._dominance import default_params as default_params
from jaxtalk.coarticulation._dominance import dominance as dominance
from jaxtalk.coarticulation._dominance import dominance_terms as dominance_terms
from jaxtalk.coarticulation._dominance import linear as linear
from jaxtalk.coarticulation._dominance import log_dominance as log_dominance
from jaxtalk.coarticulation._dominance import step as step
from jaxtalk.coarticulation._dominance import window as window
from jaxtalk.coarticulation._dominance import window_softmax as window_softmax
from jaxtalk.coarticulation._dominance import window_weights as window_weights
from jaxtalk.coarticulation._file import PARAMS_FORMAT as PARAMS_FORMAT
from jaxtalk.coarticulation._file import FittedParams as FittedParams
