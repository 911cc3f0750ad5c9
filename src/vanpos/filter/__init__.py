"""The loosely coupled error-state EKF with closed-loop feedback, and its RTS smoother.

``kalman`` (pure algebra) <- ``layout`` (the block registry), ``measurements`` (the kind registry and
the measurements of a run), ``noise`` (sensor-error model), ``options`` <- ``kernel`` (the compiled
forward loop and its Jacobians) <- ``forward`` (Python face) <- ``smoother`` <- ``alignment`` <-
``integration`` (alignment + forward + smoother of one drive).
"""

from importlib import import_module

from vanpos.filter.layout import LAYOUTS, layout
from vanpos.filter.measurements import Measurements
from vanpos.filter.noise import NoiseModel
from vanpos.filter.options import FilterOptions

_COMPILED = {"InitialConditions": "forward", "run_forward": "forward", "smooth": "smoother"}
"""Names whose modules load numba (~0.3 s): imported on first use, so that reading a project and its
inputs (which need the options and the noise model only) can run beside numba's start."""

__all__ = ["FilterOptions", "InitialConditions", "LAYOUTS", "Measurements", "NoiseModel", "layout", "run_forward",
           "smooth"]


def __getattr__(name):
    if name in _COMPILED:
        return getattr(import_module(f"vanpos.filter.{_COMPILED[name]}"), name)
    raise AttributeError(f"module 'vanpos.filter' has no attribute {name!r}")
