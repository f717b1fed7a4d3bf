"""Fitting Cohen–Massaro coarticulation parameters to tracked lip trajectories of real speech.

The residuals are the renderer's own dominance blend (`jaxtalk.coarticulation.blend`) of the
viseme targets at the tracked frames' times, minus the tracked PC coordinates; optimistix's
Levenberg–Marquardt solves for α, θ←, θ→, c of every viseme × PC (and, optionally, the targets).
`jaxtalk` never imports this package.

    sentences = fitting.load_tracks("tracks/", n_points=22)
    train, test = fitting.split(sentences, 0.2)
    fit = fitting.fit_coarticulation(train, head)
    table = fitting.evaluate(fit, test, head)

Command line: ``python -m fitting --tracks DIR --out params.npz``.
"""

from fitting.data import Batch as Batch
from fitting.data import Sentence as Sentence
from fitting.data import TrackWarning as TrackWarning
from fitting.data import load_tracks as load_tracks
from fitting.data import make_batch as make_batch
from fitting.data import read_track as read_track
from fitting.data import split as split
from fitting.model import Priors as Priors
from fitting.solve import Fit as Fit
from fitting.solve import FitWarning as FitWarning
from fitting.solve import SolverOptions as SolverOptions
from fitting.solve import fit_coarticulation as fit_coarticulation
