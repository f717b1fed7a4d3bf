"""jaxtalk: photo-realistic image-based talking heads in differentiable JAX.

An implementation and extension of Edge & Maddock, *Image-based Talking Heads using Radial Basis
Functions*: viseme images labelled with 22 MPEG-4 points, RBF morphing, a PCA shape model and
Cohen–Massaro coarticulation. Engine conventions: images are (H, W, C) floats in [0, 1]; points
are (n, 2) arrays of (x, y) pixel coordinates.
"""

from jaxtalk._version import __version__ as __version__
from jaxtalk.coarticulation import DominanceParams as DominanceParams
from jaxtalk.coarticulation import Segments as Segments
from jaxtalk.coarticulation import blend as blend
from jaxtalk.coarticulation import default_params as default_params
from jaxtalk.coarticulation import dominance as dominance
from jaxtalk.morph import correction_warp as correction_warp
from jaxtalk.morph import cross_dissolve as cross_dissolve
from jaxtalk.morph import morph_to_shape as morph_to_shape
from jaxtalk.shape import ShapeModel as ShapeModel
from jaxtalk.warp import RBF as RBF
from jaxtalk.warp import evaluate as evaluate
from jaxtalk.warp import fit_rbf as fit_rbf
from jaxtalk.warp import warp_image as warp_image

# `morph` the function stays in `jaxtalk.morph`: re-exported here it would shadow the module.

_RENDER_API = ("say", "render_utterance", "write_video")


def __getattr__(name: str):
    """`jaxtalk.say`, `jaxtalk.render_utterance` and `jaxtalk.write_video` (from `jaxtalk.render`),
    imported on first use: the engine alone does not load the speech engine and the head."""
    if name in _RENDER_API:
        from jaxtalk import render

        return getattr(render, name)
    raise AttributeError(f"module 'jaxtalk' has no attribute {name!r}")
