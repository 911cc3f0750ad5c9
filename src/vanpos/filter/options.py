"""How the filter runs, as one object built once (from a project file, a scenario or a caller), in SI.

:class:`FilterOptions` decides the state layout (the base layout plus the extension blocks its
options call for), the priors of the optional blocks by name, the chi-square gate, the longest
propagation step and when rejected measurements are forced in.
"""

from dataclasses import dataclass, replace

import numpy as np

from vanpos.errors import VanposInputError
from vanpos.filter.layout import SIZES, StateLayout, layout as get_layout
from vanpos.filter.noise import GnssErrorModel, NoiseModel

DEFAULT_GATE_PROBABILITY = 0.9999
"""Innovations beyond this chi-square quantile are rejected (a false rejection once in 10 000)."""
DEFAULT_MAX_INTERVAL_S = 1.0
"""Longest covariance propagation step without a measurement [s]."""
DEFAULT_MAX_REJECTIONS = 5
"""Consecutive rejections of one measurement source after which the next is forced in."""


@dataclass(frozen=True)
class FilterOptions:
    """The filter's settings (SI units).

    ``layout``: ``full21`` or ``paper19`` (:data:`vanpos.filter.layout.LAYOUTS`); ``gnss_error``: a
    correlated GNSS position error to estimate (adds ``gnss``; ``"auto"``: the default model derived from
    the primary antenna's solution by :meth:`GnssErrorModel.from_solution`, when the run starts); ``misalignment``: estimate the sensor
    axes' misalignment (adds ``mg`` and ``ma``; ``"gyro"``: ``mg`` only; None: when the noise model
    gives it a sigma); ``time_offset_sd_s``: estimate the IMU time offset (the IMU stamps run late by
    it) from ``time_offset_s`` with this sigma (adds ``dt``); ``time_drift_sd``: and its drift [s/s]
    (adds ``dtr``: an IMU clock at the wrong rate); ``lever_arm_sd_m``: estimate the primary
    antenna's lever arm residual (adds ``lever``); ``odometer_scale_sd``: estimate the odometer scale
    factor (adds ``odo``; set where odometer measurements are given); ``vehicle_misalignment_sd``: estimate
    the pitch and yaw of the vehicle frame the non-holonomic constraint and the odometer refer to from the
    IMU body frame, with this prior sigma [rad] (adds ``mv``); ``gate_probability``: chi-square
    gate (None: no gate); ``max_interval_s``: longest propagation step [s]; ``max_rejections``:
    consecutive rejections of one source before the next is forced in.
    """

    layout: str = "full21"
    gnss_error: GnssErrorModel | str | None = None
    misalignment: bool | str | None = None
    time_offset_s: float = 0.0
    time_offset_sd_s: float | None = None
    time_drift_sd: float | None = None
    lever_arm_sd_m: float | None = None
    odometer_scale_sd: float | None = None
    vehicle_misalignment_sd: float | None = None
    gate_probability: float | None = DEFAULT_GATE_PROBABILITY
    max_interval_s: float = DEFAULT_MAX_INTERVAL_S
    max_rejections: int = DEFAULT_MAX_REJECTIONS

    def __post_init__(self):
        if isinstance(self.gnss_error, str) and self.gnss_error != "auto":
            raise VanposInputError(f"expected a GnssErrorModel, 'auto' or None, got {self.gnss_error!r}",
                                   field="gnss_error")
        if not self.max_interval_s > 0:
            raise VanposInputError(f"expected a positive propagation interval, got {self.max_interval_s}",
                                   field="max_interval_s")
        if self.time_drift_sd is not None and self.time_offset_sd_s is None:
            raise VanposInputError("a time-offset drift needs the time offset estimated too", field="time_drift_sd")
        for name in ("time_offset_sd_s", "time_drift_sd", "lever_arm_sd_m", "odometer_scale_sd",
                     "vehicle_misalignment_sd"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                # a zero prior makes a state the filter cannot move and P singular for the smoother
                raise VanposInputError(f"expected a positive sigma (None: not estimated), got {value}", field=name)

    def state_layout(self, noise: NoiseModel) -> StateLayout:
        """The base layout with every extension block these options call for."""
        lay = get_layout(self.layout)
        blocks = []
        if self.gnss_error is not None:
            blocks.append("gnss")
        misalignment = noise.has_misalignment if self.misalignment is None else self.misalignment
        if misalignment:
            if not noise.has_misalignment:
                raise VanposInputError("misalignment estimation needs a misalignment sigma in the noise model",
                                       field="misalignment")
            blocks += ["mg"] if misalignment == "gyro" else ["mg", "ma"]
        for block, sd in self._optional_priors():
            if sd is not None:
                blocks.append(block)
        return lay.with_blocks(*blocks)

    def _optional_priors(self):
        return (("dt", self.time_offset_sd_s), ("dtr", self.time_drift_sd), ("odo", self.odometer_scale_sd),
                ("lever", self.lever_arm_sd_m), ("mv", self.vehicle_misalignment_sd))

    def priors(self):
        """Block name -> (initial estimate (k,), sigma (k,)) of the optional blocks these options carry."""
        out = {}
        for block, sd in self._optional_priors():
            if sd is not None:
                initial = self.time_offset_s if block == "dt" else 0.0
                out[block] = (np.full(SIZES[block], float(initial)), np.full(SIZES[block], float(sd)))
        return out

    def parked(self):
        """These options for a parked alignment: without the blocks a parked vehicle cannot observe
        (time offset and its drift, lever arm, odometer scale, vehicle misalignment)."""
        return replace(self, time_offset_sd_s=None, time_drift_sd=None, lever_arm_sd_m=None,
                       odometer_scale_sd=None, vehicle_misalignment_sd=None)
