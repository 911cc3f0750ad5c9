"""A simulated data set handed to the filter as a user's data would be: the one place for that glue.

``filter_inputs(scenario, gnss, time0, imu_rate_hz)`` gives the antennas with their lever arms, the
static windows of the scenario's parked segments (the operator's log), the filter's noise model from
the scenario's IMU grade at the IMU's rate, and the correlated GNSS error the scenario declares. The
demo, the georeferencing demo, the tests and the benchmarks all start from it.
"""

from dataclasses import dataclass

from vanpos.filter.integration import Antenna
from vanpos.filter.noise import GnssErrorModel, NoiseModel
from vanpos.grades import grade
from vanpos.sim.scenario import build_segments


@dataclass
class FilterInputs:
    """``antennas`` (list of :class:`vanpos.filter.integration.Antenna`, primary first),
    ``static_windows`` ((start, end) GPS s), ``noise`` (the filter's IMU model), ``gnss_error``
    (the scenario's correlated GNSS error as a :class:`GnssErrorModel`)."""

    antennas: list
    static_windows: list
    noise: NoiseModel
    gnss_error: GnssErrorModel


def static_windows(scenario, gps_time0):
    """(start, end) GPS-second windows of the scenario's static segments (the operator's log)."""
    segments = build_segments(scenario)
    return [(gps_time0 + segments.start[i], gps_time0 + segments.start[i] + segments.duration[i])
            for i, seg in enumerate(scenario.segments) if seg.kind == "static"]


def filter_inputs(scenario, gnss, time0, imu_rate_hz, imu_grade=None) -> FilterInputs:
    """The filter's inputs for ``scenario``: ``gnss`` maps antenna names to their solutions, ``time0`` is
    the GPS time of the scenario's start [s]; ``imu_grade``: the grade the filter assumes (default the
    scenario's own)."""
    antennas = [Antenna(a.name, gnss[a.name], a.lever_arm_m) for a in scenario.gnss.antennas]
    noise = NoiseModel.from_grade(grade(imu_grade or scenario.imu.grade), imu_rate_hz)
    gnss_error = GnssErrorModel(tuple(scenario.gnss.sd_correlated_ned_m), scenario.gnss.correlation_time_s)
    return FilterInputs(antennas, static_windows(scenario, time0), noise, gnss_error)


def dataset_inputs(ds, scenario, imu_grade=None) -> FilterInputs:
    """:func:`filter_inputs` of a simulated data set ``ds`` (:func:`vanpos.sim.simulate`)."""
    return filter_inputs(scenario, ds.gnss, ds.truth.time[0], ds.imu.rate_hz, imu_grade)
