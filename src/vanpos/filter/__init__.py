"""The loosely coupled error-state EKF with closed-loop feedback, and its RTS smoother.

``kalman`` (pure algebra) <- ``layout`` (named state blocks), ``noise`` (sensor-error model) <-
``kernel`` (the compiled forward loop and its Jacobians) <- ``forward`` (Python face) <- ``smoother``.
"""

from vanpos.filter.forward import InitialConditions, Measurements, run_forward
from vanpos.filter.layout import LAYOUTS, layout
from vanpos.filter.noise import NoiseModel
from vanpos.filter.smoother import smooth

__all__ = ["InitialConditions", "LAYOUTS", "Measurements", "NoiseModel", "layout", "run_forward", "smooth"]
