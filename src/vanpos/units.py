"""Datasheet-unit constants: multiply a datasheet figure by one to get SI units (radians, seconds)."""

import numpy as np

DEG = np.pi / 180.0
"""One degree in radians."""
DEG_PER_S = DEG
DEG_PER_H = DEG / 3600.0
DEG_PER_SQRT_H = DEG / 60.0
"""Angle random walk: deg/sqrt(h) -> rad/sqrt(s) (root-PSD of rate white noise)."""
DEG_PER_S_PER_SQRT_HZ = DEG
"""Rate noise density: (deg/s)/sqrt(Hz) -> (rad/s)/sqrt(Hz) = rad/sqrt(s)."""
G0 = 9.80665
"""Standard gravity [m/s^2], used only to convert datasheet g and mg figures."""
MG = 1e-3 * G0
UG = 1e-6 * G0
UG_PER_SQRT_HZ = UG
"""Accelerometer noise density: ug/sqrt(Hz) -> (m/s^2)/sqrt(Hz)."""
MPS_PER_SQRT_H = 1.0 / 60.0
"""Velocity random walk: (m/s)/sqrt(h) -> (m/s)/sqrt(s)."""
PPM = 1e-6
PERCENT = 1e-2
ARCMIN = DEG / 60.0
