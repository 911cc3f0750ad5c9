"""Rotation conversions outside the compiled loops, in closed form (numpy only: a run that converts a few
attitudes does not pay scipy's import; the tests check every function against
:class:`scipy.spatial.transform.Rotation`).

Conventions (see the package docstring): quaternions Hamilton, scalar first ``(w, x, y, z)``;
``rph`` = (roll, pitch, heading) [rad] of the z-y-x sequence, ``C_nb = Rz(heading) Ry(pitch) Rx(roll)``.
Each function takes one item or a stack: ``(3,)``/``(N, 3)``, ``(4,)``/``(N, 4)``, ``(3, 3)``/``(N, 3, 3)``.
Rotation matrices given are taken as orthonormal (they are products of rotations here).
"""

import numpy as np

GIMBAL_COS = 1e-9
"""cos(pitch) below this is gimbal lock (pitch within 1e-9 rad of +-90 deg): roll is set to 0 and the heading
takes the whole rotation about the vertical (scipy's choice too)."""


def mat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> C_nb."""
    rph = np.asarray(rph, dtype=float)
    c, s = np.cos(rph), np.sin(rph)
    cr, cp, ch = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sh = s[..., 0], s[..., 1], s[..., 2]
    out = np.empty(rph.shape[:-1] + (3, 3))
    out[..., 0, 0] = cp * ch
    out[..., 0, 1] = sr * sp * ch - cr * sh
    out[..., 0, 2] = cr * sp * ch + sr * sh
    out[..., 1, 0] = cp * sh
    out[..., 1, 1] = sr * sp * sh + cr * ch
    out[..., 1, 2] = cr * sp * sh - sr * ch
    out[..., 2, 0] = -sp
    out[..., 2, 1] = sr * cp
    out[..., 2, 2] = cr * cp
    return out


def quat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> q_nb (w, x, y, z): the product q(heading about z) q(pitch about y)
    q(roll about x) of the half-angle quaternions, its sign as that product gives it."""
    half = 0.5 * np.asarray(rph, dtype=float)
    c, s = np.cos(half), np.sin(half)
    cr, cp, ch = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sh = s[..., 0], s[..., 1], s[..., 2]
    return np.stack([cr * cp * ch + sr * sp * sh, sr * cp * ch - cr * sp * sh,
                     cr * sp * ch + sr * cp * sh, cr * cp * sh - sr * sp * ch], axis=-1)


def rph_from_mat(mat):
    """C_nb -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    mat = np.asarray(mat, dtype=float)
    cos_p = np.hypot(mat[..., 0, 0], mat[..., 1, 0])
    locked = cos_p < GIMBAL_COS
    with np.errstate(all="ignore"):
        roll = np.where(locked, 0.0, np.arctan2(mat[..., 2, 1], mat[..., 2, 2]))
        heading = np.where(locked, np.arctan2(-mat[..., 0, 1], mat[..., 1, 1]),
                           np.arctan2(mat[..., 1, 0], mat[..., 0, 0]))
    rph = np.stack([roll, np.arctan2(-mat[..., 2, 0], cos_p), heading], axis=-1)
    rph[..., 2] = np.mod(rph[..., 2], 2.0 * np.pi)
    return rph


def mat_from_quat(quat):
    """Quaternion (w, x, y, z) -> rotation matrix (normalised first)."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[..., 0, 1] = 2.0 * (x * y - z * w)
    out[..., 0, 2] = 2.0 * (x * z + y * w)
    out[..., 1, 0] = 2.0 * (x * y + z * w)
    out[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[..., 1, 2] = 2.0 * (y * z - x * w)
    out[..., 2, 0] = 2.0 * (x * z - y * w)
    out[..., 2, 1] = 2.0 * (y * z + x * w)
    out[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def rph_from_quat(quat):
    """q_nb (w, x, y, z) -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    return rph_from_mat(mat_from_quat(quat))


def quat_from_mat(mat):
    """Rotation matrix -> quaternion (w, x, y, z) with w >= 0 (where w is 0, the first non-zero part positive).

    Shepperd's choice: the quaternion's largest component is found from the trace and the diagonal and the
    others divided by it, accurate for every rotation."""
    mat = np.asarray(mat, dtype=float)
    flat = mat.reshape(-1, 3, 3)
    d = np.stack([flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2], flat[:, 0, 0] + flat[:, 1, 1] + flat[:, 2, 2]], -1)
    choice = np.argmax(d, axis=1)
    q = np.empty((len(flat), 4))
    for k in range(4):
        sel = choice == k
        if not np.any(sel):
            continue
        m = flat[sel]
        if k == 3:  # w largest
            w = 1.0 + d[sel, 3]
            v = np.stack([w, m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], -1)
        else:
            i, j, l = k, (k + 1) % 3, (k + 2) % 3
            v = np.empty((len(m), 4))
            v[:, 1 + i] = 1.0 - d[sel, 3] + 2.0 * m[:, i, i]
            v[:, 1 + j] = m[:, j, i] + m[:, i, j]
            v[:, 1 + l] = m[:, l, i] + m[:, i, l]
            v[:, 0] = m[:, l, j] - m[:, j, l]
        q[sel] = v
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    first = np.argmax(q != 0.0, axis=1)
    flip = (q[:, 0] < 0.0) | ((q[:, 0] == 0.0) & (q[np.arange(len(q)), first] < 0.0))
    q[flip] *= -1.0
    return q.reshape(mat.shape[:-2] + (4,))


def angle_between_rph(rph_a, rph_b):
    """[rad] the angle of the rotation from attitude ``rph_b`` to ``rph_a`` ((roll, pitch, heading) [rad]
    each)."""
    return float(np.linalg.norm(rotvec_from_mat(mat_from_rph(rph_a) @ mat_from_rph(rph_b).T)))


def mat_from_rotvec(rotvec):
    """Rotation vector (axis times angle) [rad] -> rotation matrix."""
    r = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    small = angle < 1e-3
    # sin(angle / 2) / angle, its series where the angle is small
    scale = np.where(small, 0.5 - angle ** 2 / 48.0 + angle ** 4 / 3840.0,
                     np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    q = np.concatenate([np.cos(0.5 * angle), scale * r], axis=-1)
    return mat_from_quat(q)


def rotvec_from_mat(mat):
    """Rotation matrix -> rotation vector [rad], angle in [0, pi]."""
    q = quat_from_mat(mat)
    norm = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, q[..., :1])
    small = angle < 1e-3
    # angle / sin(angle / 2), its series where the angle is small
    scale = np.where(small, 2.0 + angle ** 2 / 12.0 + 7.0 * angle ** 4 / 2880.0,
                     angle / np.where(small, 1.0, np.sin(0.5 * angle)))
    return scale * q[..., 1:]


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
