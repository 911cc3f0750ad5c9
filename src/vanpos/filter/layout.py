"""Error-state blocks and layouts: which physical error quantities a filter carries, addressed by name.

:data:`BLOCK_TABLE` is the one owner of the error-state schema: each :class:`Block` row gives the
name, the axes, the SI unit, the key its estimate is reported under and its meaning. Offsets in
the physical error vector, the physical-state count, state names, report keys and units are all
derived from it; the compiled loop receives the offsets as an argument
(:func:`vanpos.filter.kernel.block_offsets`), never as a global frozen in numba's cache.

Every layout is a selection from the one *physical* error vector, so the compiled model builds one
matrix and each layout picks its rows and columns. Error = filter's value minus truth.

A misalignment element ``m_ij`` adds ``m_ij x_j`` to sensor ``i`` (``x`` the true rate or specific
force); the six are ordered (x,y) (x,z) (y,x) (y,z) (z,x) (z,y) (:data:`MISALIGNMENT_PAIRS`).

``paper19`` is the paper's model: no vertical position and velocity errors (the vertical channel is
reset from DGPS), 21 - 2 = 19 states. ``full21`` keeps them. Either can carry extension blocks
(:meth:`StateLayout.with_blocks`): ``gnss`` when the GNSS positions have a declared correlated error,
``mg`` and ``ma`` when the sensor axes are not known to be orthogonal — a filter that treats a
time-correlated or systematic error as white noise, or ignores it, becomes overconfident.
"""

from dataclasses import dataclass

import numpy as np

from vanpos import units
from vanpos.errors import VanposInputError

_PAIR_AXES = ("xy", "xz", "yx", "yz", "zx", "zy")


@dataclass(frozen=True)
class Block:
    """One block of the physical error vector.

    ``axes``: one label per element (``"ned"`` is n, e, d); ``unit``: SI unit of the error;
    ``report_key``: the name of its estimate in results and ``log.json``; ``navigation``: the block is
    a correction to the navigation state (position, velocity, attitude), not an estimate the filter
    holds; ``datasheet``: (unit name, SI value of one unit) of the sensor blocks, reported in the units
    of a datasheet (``gyro_bias_deg_per_h``).
    """

    name: str
    axes: tuple
    unit: str
    report_key: str
    meaning: str
    navigation: bool = False
    datasheet: tuple | None = None

    @property
    def size(self):
        """Number of state components of the block."""
        return len(self.axes)

    @property
    def datasheet_key(self):
        """The report key with the datasheet unit (``gyro_bias_deg_per_h``), or the SI one."""
        return self.report_key if self.datasheet is None else f"{self.report_key}_{self.datasheet[0]}"

    def to_datasheet(self, value):
        """``value`` (SI) in the block's datasheet unit (unchanged where it has none)."""
        return np.asarray(value) if self.datasheet is None else np.asarray(value) / self.datasheet[1]


BLOCK_TABLE = (
    Block("pos", tuple("ned"), "m", "position", "position error of the IMU point, north / east / down", True),
    Block("vel", tuple("ned"), "m/s", "velocity", "velocity error, NED", True),
    Block("att", tuple("ned"), "rad", "attitude",
          "attitude error phi in n: C_nb(filter) = (I - [phi x]) C_nb(true)", True),
    Block("bg", tuple("xyz"), "rad/s", "gyro_bias", "residual gyro bias of the compensated output, body axes",
          datasheet=("deg_per_h", units.DEG_PER_H)),
    Block("ba", tuple("xyz"), "m/s^2", "accel_bias", "residual accelerometer bias, body axes",
          datasheet=("mg", units.MG)),
    Block("sg", tuple("xyz"), "1", "gyro_scale_factor", "residual gyro scale-factor error",
          datasheet=("ppm", units.PPM)),
    Block("sa", tuple("xyz"), "1", "accel_scale_factor", "residual accelerometer scale-factor error",
          datasheet=("ppm", units.PPM)),
    Block("gnss", tuple("ned"), "m", "gnss_error", "residual correlated GNSS position error (Gauss-Markov), NED"),
    Block("mg", _PAIR_AXES, "1", "gyro_misalignment", "residual gyro axis misalignment, off-diagonal m_ij"),
    Block("ma", _PAIR_AXES, "1", "accel_misalignment", "residual accelerometer axis misalignment"),
    Block("dt", ("s",), "s", "time_offset",
          "residual IMU time offset: the IMU stamps run late by tau, true = estimate + dt"),
    Block("odo", ("scale",), "1", "odometer_scale",
          "residual odometer scale-factor error: odometer distance = (1 + k) true distance"),
    Block("lever", tuple("xyz"), "m", "lever_arm", "residual IMU-to-antenna lever arm of the GNSS, b"),
    Block("dtr", ("rate",), "s/s", "time_drift",
          "residual drift of the IMU time offset: offset(t) = dt + dtr (t - t_start)"),
    Block("mv", ("pitch", "yaw"), "rad", "vehicle_misalignment",
          "pitch and yaw of the vehicle frame (the non-holonomic constraint's and the odometer's axes) from "
          "the IMU body frame: v_v = C_vb v_b, C_vb = I - [(0, pitch, yaw) x] to first order",
          datasheet=("deg", units.DEG)),
)
"""The physical error vector, block by block, in order."""

BLOCK = {b.name: b for b in BLOCK_TABLE}
"""Block by name."""
BLOCKS = {}
"""Start of each block in the physical error vector (derived from :data:`BLOCK_TABLE`)."""
_start = 0
for _b in BLOCK_TABLE:
    BLOCKS[_b.name] = _start
    _start += _b.size
N_PHYSICAL = _start
"""Length of the physical error vector."""
SIZES = {b.name: b.size for b in BLOCK_TABLE}
AXES = {b.name: b.axes for b in BLOCK_TABLE}
FIRST_ESTIMATE = sum(b.size for b in BLOCK_TABLE if b.navigation)
"""Physical states from here on are estimates the filter holds (sensor errors, GNSS error, ...), not
corrections to the navigation state."""
if any(b.navigation for b in BLOCK_TABLE[len([b for b in BLOCK_TABLE if b.navigation]):]):
    raise AssertionError("navigation blocks must come first in BLOCK_TABLE")
N_ESTIMATES = N_PHYSICAL - FIRST_ESTIMATE
"""Length of the estimates vector the filter holds (the physical order from the first estimate on)."""
SENSOR_BLOCKS = ("bg", "ba", "sg", "sa")
"""The sensor-error blocks compensated at the IMU rate (their smoothed values are kept per sample);
they are the first estimates, in this order."""
if [b.name for b in BLOCK_TABLE if not b.navigation][:len(SENSOR_BLOCKS)] != list(SENSOR_BLOCKS):
    raise AssertionError("the sensor blocks must be the first estimates in BLOCK_TABLE")
MISALIGNMENT_PAIRS = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
"""(sensor i, axis j) of the six misalignment elements of a block, in the order of their axes labels."""
POS_D = BLOCKS["pos"] + 2
VEL_D = BLOCKS["vel"] + 2


def block_slice(name):
    """Slice of block ``name`` in the physical error vector."""
    return slice(BLOCKS[name], BLOCKS[name] + SIZES[name])


def estimate_slice(name):
    """Slice of block ``name`` in the estimates vector (:data:`N_ESTIMATES`,)."""
    if BLOCK[name].navigation:
        raise ValueError(f"block '{name}' is a navigation correction, not an estimate")
    return slice(BLOCKS[name] - FIRST_ESTIMATE, BLOCKS[name] - FIRST_ESTIMATE + SIZES[name])


def physical_names():
    """Names of the physical error quantities, e.g. ``pos_n``, ``att_d``, ``bg_x``."""
    return [f"{b.name}_{axis}" for b in BLOCK_TABLE for axis in b.axes]


@dataclass(frozen=True)
class StateLayout:
    """A filter's state: the physical quantities it carries, in physical order.

    ``active``: (n,) physical indices kept; ``index``: (N_PHYSICAL,) state index of each physical quantity or
    -1; ``vertical_reset``: the vertical position and velocity are set from GNSS instead of estimated.
    """

    name: str
    active: tuple
    vertical_reset: bool = False

    @property
    def n(self):
        """Number of error states of the layout."""
        return len(self.active)

    @property
    def n_navigation(self):
        """How many of the states are navigation corrections (they come first)."""
        return sum(1 for i in self.active if i < FIRST_ESTIMATE)

    @property
    def index(self):
        """Slice of block ``name`` in this layout's error-state vector."""
        index = np.full(N_PHYSICAL, -1, dtype=np.int64)
        index[list(self.active)] = np.arange(self.n)
        return index

    def block(self, name):
        """State indices (k,) of block ``name`` that this layout carries."""
        idx = self.index[block_slice(name)]
        return idx[idx >= 0]

    def with_blocks(self, *names):
        """The same layout with extension blocks ``names`` (``gnss``, ``mg``, ``ma``, ``dt``, ``odo``, ``lever``, ``dtr``) added."""
        active = set(self.active)
        for name in names:
            sl = block_slice(name)
            active.update(range(sl.start, sl.stop))
        return StateLayout(self.name, tuple(sorted(active)), self.vertical_reset)

    def has(self, name):
        """Whether this layout carries block ``name``."""
        return BLOCKS[name] in self.active

    @property
    def extension_blocks(self):
        """Names of the blocks beyond the 21 of the paper's model that this layout carries, in order."""
        return [b.name for b in BLOCK_TABLE if BLOCKS[b.name] >= BLOCKS["gnss"] and self.has(b.name)]

    @property
    def description(self):
        """e.g. ``full21 + gnss (3) + mg (6) + ma (6) = 36 states``."""
        extra = [f"{b} ({SIZES[b]})" for b in self.extension_blocks]
        return " + ".join([self.name] + extra) + f" = {self.n} states"

    @property
    def names(self):
        """One name per error state (``bg_x``, ``ba_z``, ...), in state order."""
        every = physical_names()
        return [every[i] for i in self.active]


LAYOUTS = {
    "paper19": StateLayout("paper19", tuple(i for i in range(BLOCKS["gnss"]) if i not in (POS_D, VEL_D)),
                           vertical_reset=True),
    "full21": StateLayout("full21", tuple(range(BLOCKS["gnss"]))),
}


def layout(name) -> StateLayout:
    """The state layout called ``name`` (see :data:`LAYOUTS`)."""
    if isinstance(name, StateLayout):
        return name
    if name not in LAYOUTS:
        raise VanposInputError(f"unknown state layout '{name}'; expected one of: {', '.join(LAYOUTS)}",
                               field="layout")
    return LAYOUTS[name]
