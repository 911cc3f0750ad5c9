"""Rotation conversions outside the compiled loops, through :class:`scipy.spatial.transform.Rotation`.

Conventions (see the package docstring): quaternions Hamilton, scalar first ``(w, x, y, z)``;
``rph`` = (roll, pitch, heading) [rad] of the z-y-x sequence, ``C_nb = Rz(heading) Ry(pitch) Rx(roll)``.
Each function takes one item or a stack: ``(3,)``/``(N, 3)``, ``(4,)``/``(N, 4)``, ``(3, 3)``/``(N, 3, 3)``.
"""

import numpy as np
from scipy.spatial.transform import Rotation

# Intrinsic z-y-x: the first angle (heading) about z, then pitch about the new y, then roll.
_EULER_SEQUENCE = "ZYX"


def _rph_to_zyx(rph):
    rph = np.asarray(rph, dtype=float)
    return rph[..., ::-1]


def _zyx_to_rph(zyx):
    return np.asarray(zyx)[..., ::-1]


def _rph_of(rot: Rotation):
    """(roll, pitch, heading) [rad] of a scipy Rotation; heading wrapped to [0, 2 pi)."""
    with np.errstate(all="ignore"):
        rph = _zyx_to_rph(rot.as_euler(_EULER_SEQUENCE)).copy()
    rph[..., 2] = np.mod(rph[..., 2], 2.0 * np.pi)
    return rph


def mat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> C_nb."""
    return Rotation.from_euler(_EULER_SEQUENCE, _rph_to_zyx(rph)).as_matrix()


def angle_between_rph(rph_a, rph_b):
    """[rad] the angle of the rotation from attitude ``rph_b`` to ``rph_a`` ((roll, pitch, heading) [rad]
    each)."""
    a = Rotation.from_euler(_EULER_SEQUENCE, _rph_to_zyx(rph_a))
    b = Rotation.from_euler(_EULER_SEQUENCE, _rph_to_zyx(rph_b))
    return float((a * b.inv()).magnitude())


def rph_from_mat(mat):
    """C_nb -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    return _rph_of(Rotation.from_matrix(mat))


def quat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> q_nb (w, x, y, z)."""
    return Rotation.from_euler(_EULER_SEQUENCE, _rph_to_zyx(rph)).as_quat(scalar_first=True)


def rph_from_quat(quat):
    """q_nb (w, x, y, z) -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    return _rph_of(Rotation.from_quat(quat, scalar_first=True))


def mat_from_quat(quat):
    """Quaternion (w, x, y, z) -> rotation matrix (normalised first)."""
    return Rotation.from_quat(quat, scalar_first=True).as_matrix()


def quat_from_mat(mat):
    """Rotation matrix -> quaternion (w, x, y, z) with w >= 0."""
    return Rotation.from_matrix(mat).as_quat(canonical=True, scalar_first=True)


def mat_from_rotvec(rotvec):
    """Rotation vector (axis times angle) [rad] -> rotation matrix."""
    return Rotation.from_rotvec(rotvec).as_matrix()


def rotvec_from_mat(mat):
    """Rotation matrix -> rotation vector [rad], angle in [0, pi]."""
    return Rotation.from_matrix(mat).as_rotvec()


def skew(v):
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``; (3,) -> (3, 3), (N, 3) -> (N, 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def attitude_error(rph, rph_true):
    """Small-angle attitude error of ``rph`` against ``rph_true`` as (roll, pitch, heading) [rad].

    The Euler differences, heading wrapped to (-pi, pi]; what error tables and plots show.
    """
    d = np.asarray(rph, dtype=float) - np.asarray(rph_true, dtype=float)
    d[..., 2] = wrap_pi(d[..., 2])
    return d


def wrap_pi(angle):
    """Wrap angles [rad] to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)
