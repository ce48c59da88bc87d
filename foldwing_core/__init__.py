"""foldwing_core — exact aeroelastic eigenvalues of a two-segment folding wing.

A pure library (numpy, scipy) implementing Liska & Dowell, AIAA J. 47(10), 2009,
with the printed typos corrected (docs/model.md).  Public API::

    from foldwing_core import presets, natural_frequencies, eigenvalues, loci, \
        flutter, mode_shape, flutter_boundary

``aero`` is a model name (:data:`MODELS`) or an :class:`AeroModel`.  What the ROS
package needs from the core is exported here (``entry``: how a command line ends).
"""
__version__ = "0.1.0"

from . import entry, presets
from .aero import MODELS, AeroModel, check_model, theodorsen
from .envelope import FlutterBoundary, flutter_boundary
from .flutter import FlutterResult, Interval, divergence_speed, flutter, stability
from .loci import Loci, loci
from .modes import ModeShape, mode_shape
from .params import Wing, from_plate
from .solve import SolverError, SolverTimeout, eigenvalues, natural_frequencies, residual

__all__ = ["presets", "entry", "MODELS", "AeroModel", "check_model", "theodorsen", "Wing",
           "from_plate", "natural_frequencies", "eigenvalues", "loci", "Loci", "flutter",
           "FlutterResult", "Interval", "divergence_speed", "stability", "mode_shape",
           "ModeShape", "flutter_boundary", "FlutterBoundary", "SolverError", "SolverTimeout",
           "residual", "__version__"]
