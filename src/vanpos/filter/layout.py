"""Error-state layouts: which physical error quantities a filter carries, addressed by named blocks.

Every layout is a selection from one *physical* error vector, so the compiled model builds one
matrix and each layout picks its rows and columns. Physical order (21; later issues append lever-arm,
time-offset and odometer-scale blocks at the end):

=====  =======  ==========================================================================
block  size     meaning (error = filter's value minus truth)
=====  =======  ==========================================================================
pos    3        position error of the IMU point, north / east / down [m]
vel    3        velocity error, NED [m/s]
att    3        attitude error phi in n [rad]: ``C_nb(filter) = (I - [phi x]) C_nb(true)``
bg     3        residual gyro bias of the compensated output, body axes [rad/s]
ba     3        residual accelerometer bias [m/s^2]
sg     3        residual gyro scale-factor error [-]
sa     3        residual accelerometer scale-factor error [-]
gnss   3        residual correlated GNSS position error (Gauss-Markov), NED [m]
=====  =======  ==========================================================================

``paper19`` is the paper's model: no vertical position and velocity errors (the vertical channel is
reset from DGPS), 21 - 2 = 19 states. ``full21`` keeps them. Either can carry the ``gnss`` block
besides (:meth:`StateLayout.with_gnss_error`) when the GNSS positions have a declared correlated error:
a filter that treats time-correlated errors as white becomes overconfident.
"""

from dataclasses import dataclass

import numpy as np

from vanpos.errors import VanposInputError

BLOCKS = {"pos": 0, "vel": 3, "att": 6, "bg": 9, "ba": 12, "sg": 15, "sa": 18, "gnss": 21}
"""Start of each 3-element block in the physical error vector."""
N_PHYSICAL = 24
FIRST_ESTIMATE = 9
"""Physical states from here on are estimates the filter holds (sensor errors, GNSS error), not
corrections to the navigation state."""
AXES = {"pos": "ned", "vel": "ned", "att": "ned", "bg": "xyz", "ba": "xyz", "sg": "xyz", "sa": "xyz",
        "gnss": "ned"}
POS_D = BLOCKS["pos"] + 2
VEL_D = BLOCKS["vel"] + 2


def physical_names():
    """Names of the physical error quantities, e.g. ``pos_n``, ``att_d``, ``bg_x``."""
    return [f"{block}_{axis}" for block, axes in AXES.items() for axis in axes]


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
        return len(self.active)

    @property
    def index(self):
        index = np.full(N_PHYSICAL, -1, dtype=np.int64)
        index[list(self.active)] = np.arange(self.n)
        return index

    def block(self, name):
        """State indices (k,) of block ``name`` that this layout carries."""
        start = BLOCKS[name]
        idx = self.index[start:start + 3]
        return idx[idx >= 0]

    def with_gnss_error(self):
        """The same layout with the correlated GNSS position error block added."""
        if BLOCKS["gnss"] in self.active:
            return self
        return StateLayout(self.name, self.active + tuple(range(BLOCKS["gnss"], BLOCKS["gnss"] + 3)),
                           self.vertical_reset)

    @property
    def has_gnss_error(self):
        return BLOCKS["gnss"] in self.active

    @property
    def names(self):
        every = physical_names()
        return [every[i] for i in self.active]


LAYOUTS = {
    "paper19": StateLayout("paper19", tuple(i for i in range(21) if i not in (POS_D, VEL_D)),
                           vertical_reset=True),
    "full21": StateLayout("full21", tuple(range(21))),
}


def layout(name) -> StateLayout:
    """The state layout called ``name`` (see :data:`LAYOUTS`)."""
    if isinstance(name, StateLayout):
        return name
    if name not in LAYOUTS:
        raise VanposInputError(f"unknown state layout '{name}'; expected one of: {', '.join(LAYOUTS)}",
                               field="layout")
    return LAYOUTS[name]
