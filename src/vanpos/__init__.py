"""vanpos — position and orientation for mobile-mapping vehicles.

Conventions (stated once here and in ``docs/conventions.md``; nothing in the package contradicts them)
---------------------------------------------------------------------------------------------------

Frames
    ``i``  inertial (Earth-centred, non-rotating);
    ``e``  Earth-centred Earth-fixed (ECEF, WGS-84);
    ``n``  local navigation frame: x north, y east, z down (NED), at the IMU reference point;
    ``b``  IMU body frame: x forward, y right, z down;
    ``v``  vehicle frame (forward, right, down), ``s`` scanner (its own axes, given by its mount);
    ``c``  camera: x right, y down, z forward along the optical axis (OpenCV's); photogrammetry's
           ``p`` (x right, y up, z back) appears only in omega-phi-kappa;
    ``m``  mapping frame (a projected grid: x grid east, y grid north, z up; or a local ENU, always
           named where it is used).

Names
    A vector in frame *a* is ``x_a`` (``v_n``, ``f_b``, ``omega_ib_b``: rate of b relative to i,
    resolved in b). A rotation matrix ``C_ab`` maps b-vectors into a: ``v_a = C_ab @ v_b``, so inner
    indices cancel (``C_en @ C_nb == C_eb``). A lever arm is always ``lever_arm_m``: IMU centre to
    the sensor's reference point, resolved in the body frame b, in metres (files, code and log.json).

Rotations
    Quaternions are Hamilton, scalar first ``(w, x, y, z)``; ``q_nb`` rotates b-vectors into n like
    ``C_nb``. Euler angles are ``rph`` = (roll, pitch, heading), the z-y-x sequence:
    ``C_nb = Rz(heading) @ Ry(pitch) @ Rx(roll)``; heading from north, clockwise seen from above
    (towards east is +90 deg). A rotation vector is axis times angle in radians.

Units
    SI and radians inside the package. Degrees and datasheet units appear only at the edges (files,
    command line, configuration), and then in the field's name (``lat_deg``, ``arw_deg_per_sqrt_h``).
    White noise is given as a root power spectral density, and said so.

Position
    ``lla`` = (latitude [rad], longitude [rad], ellipsoidal height [m]) on WGS-84 everywhere;
    any other height gets another name.

Time
    GPS time in seconds since the GPS epoch (1980-01-06 00:00:00 GPST), float64, inside the package;
    GPS week + seconds of week (or calendar GPST) at the file boundary — every output writes week +
    seconds of week, except LAS (adjusted standard GPS time, as its format fixes). An IMU time offset ``tau``
    means the IMU's stamps run late: the GPS time of a sample is its stamp minus ``tau``.

IMU samples
    ``ImuData`` row *k* holds the increments ``dtheta_b`` [rad] and ``dv_b`` [m/s] integrated over
    ``(time[k-1], time[k]]``; row 0 is the interval before the first time stamp and is not used by the
    mechanization.

Arrays
    Functions take ``(3,)`` or ``(N, 3)`` and return the same rank; stacks of matrices are
    ``(N, 3, 3)``.
"""

__version__ = "0.1.0"

from vanpos import numba_cache

numba_cache.configure()  # before any compiled function is defined

# after the cache folder is set
from vanpos.containers import GnssSolution, ImuData, OdometerData, Trajectory  # noqa: E402
from vanpos.errors import VanposInputError  # noqa: E402

__all__ = ["GnssSolution", "ImuData", "OdometerData", "Trajectory", "VanposInputError", "__version__"]
