"""Cohen–Massaro coarticulation: dominance functions (paper eq. 11) and their blend (eq. 12),
the corrections fitted on top of it, and the parameter file.

Conventions: times are in seconds; a *segment* is one spoken phone, with the index of its viseme
(a row of the targets and parameter tables), its start and end; its centre is their midpoint.
Targets and parameters are per viseme × principal component: arrays of shape (n_visemes, n_pcs).

With τ = t_centre − t, the dominance of segment s over PC p at time t is

    D_sp(τ) = α_sp · exp(−θ_sp |τ|^c_sp),   θ = θ← (anticipation) if τ ≥ 0, θ→ (carry-over) if τ < 0.

The paper's eq. 11 prints the same condition twice; this is Cohen & Massaro's convention: before
the centre (τ ≥ 0) the segment is anticipated, after it (τ < 0) it carries over. θ has units of
s^−c.

The blend (eq. 12) is the dominance-weighted mean of the targets. Written as a ratio of sums of
exponentials it underflows to 0/0 far from every segment, so it is computed in log space: the
weights are a softmax over segments of log α − θ|τ|^c. Only the `window` segments nearest each
time enter its softmax, so the cost is linear in the length of the utterance.

The modules, in the order a reader meets them:

- `_dominance`: the paper's dominance functions and blend (`DominanceParams`, `Segments`,
  `dominance`, `blend`), and the linear and step baselines.
- `_corrections`: what the renderer adds to the blend during speech (`Context`, `Units`,
  `Articulation`).
- `_file`: the parameter file (`FittedParams`).
"""

from jaxtalk.coarticulation._corrections import Articulation as Articulation
from jaxtalk.coarticulation._corrections import Context as Context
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
