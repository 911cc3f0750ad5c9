"""The loosely coupled error-state EKF with closed-loop feedback, and its RTS smoother.

``kalman`` (pure algebra) <- ``layout`` (the block registry), ``measurements`` (the kind registry and
the measurements of a run), ``noise`` (sensor-error model), ``options`` <- ``kernel`` (the compiled
forward loop and its Jacobians) <- ``forward`` (Python face) <- ``smoother`` <- ``alignment`` <-
``integration`` (alignment + forward + smoother of one drive).
"""

from vanpos.filter.forward import InitialConditions, run_forward
from vanpos.filter.layout import LAYOUTS, layout
from vanpos.filter.measurements import Measurements
from vanpos.filter.noise import NoiseModel
from vanpos.filter.options import FilterOptions
from vanpos.filter.smoother import smooth

__all__ = ["FilterOptions", "InitialConditions", "LAYOUTS", "Measurements", "NoiseModel", "layout", "run_forward",
           "smooth"]
