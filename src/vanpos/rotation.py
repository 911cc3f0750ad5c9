"""Rotation conversions outside the compiled loops, in closed form with numpy (no scipy import: the
command starts faster; the tests check every function against :class:`scipy.spatial.transform.Rotation`).

Conventions (see the package docstring): quaternions Hamilton, scalar first ``(w, x, y, z)``;
``rph`` = (roll, pitch, heading) [rad] of the z-y-x sequence, ``C_nb = Rz(heading) Ry(pitch) Rx(roll)``.
Each function takes one item or a stack: ``(3,)``/``(N, 3)``, ``(4,)``/``(N, 4)``, ``(3, 3)``/``(N, 3, 3)``.
"""

import numpy as np


def _stack(*rows):
    """(…, 3, 3) from nine (…) arrays in row order."""
    return np.stack([np.stack(rows[0:3], -1), np.stack(rows[3:6], -1), np.stack(rows[6:9], -1)], -2)


def mat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> C_nb."""
    rph = np.asarray(rph, dtype=float)
    cr, sr = np.cos(rph[..., 0]), np.sin(rph[..., 0])
    cp, sp = np.cos(rph[..., 1]), np.sin(rph[..., 1])
    ch, sh = np.cos(rph[..., 2]), np.sin(rph[..., 2])
    return _stack(cp * ch, sr * sp * ch - cr * sh, cr * sp * ch + sr * sh,
                  cp * sh, sr * sp * sh + cr * ch, cr * sp * sh - sr * ch,
                  -sp, sr * cp, cr * cp)


def rph_from_mat(mat):
    """C_nb -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    mat = np.asarray(mat, dtype=float)
    roll = np.arctan2(mat[..., 2, 1], mat[..., 2, 2])
    pitch = -np.arcsin(np.clip(mat[..., 2, 0], -1.0, 1.0))
    heading = np.mod(np.arctan2(mat[..., 1, 0], mat[..., 0, 0]), 2.0 * np.pi)
    return np.stack([roll, pitch, heading], -1)


def quat_from_rph(rph):
    """(roll, pitch, heading) [rad] -> q_nb (w, x, y, z): q(heading about z) q(pitch about y) q(roll about x)."""
    half = 0.5 * np.asarray(rph, dtype=float)
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    ch, sh = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack([cr * cp * ch + sr * sp * sh, sr * cp * ch - cr * sp * sh,
                     cr * sp * ch + sr * cp * sh, cr * cp * sh - sr * sp * ch], -1)


def rph_from_quat(quat):
    """q_nb (w, x, y, z) -> (roll, pitch, heading) [rad]; heading wrapped to [0, 2 pi)."""
    return rph_from_mat(mat_from_quat(quat))


def mat_from_quat(quat):
    """Quaternion (w, x, y, z) -> rotation matrix (normalised first)."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _stack(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def quat_from_mat(mat):
    """Rotation matrix -> quaternion (w, x, y, z) with w >= 0 (Shepperd: from the largest of w, x, y, z)."""
    m = np.asarray(mat, dtype=float)
    single = m.ndim == 2
    m = m.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    choice = np.argmax(np.column_stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], trace]), axis=1)
    q = np.empty((len(m), 4))
    for i in range(3):  # x, y or z the largest
        k = choice == i
        j, l = (i + 1) % 3, (i + 2) % 3
        q[k, 1 + i] = 1 - trace[k] + 2 * m[k, i, i]
        q[k, 1 + j] = m[k, j, i] + m[k, i, j]
        q[k, 1 + l] = m[k, l, i] + m[k, i, l]
        q[k, 0] = m[k, l, j] - m[k, j, l]
    k = choice == 3
    q[k, 0] = 1 + trace[k]
    q[k, 1] = m[k, 2, 1] - m[k, 1, 2]
    q[k, 2] = m[k, 0, 2] - m[k, 2, 0]
    q[k, 3] = m[k, 1, 0] - m[k, 0, 1]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q[0] if single else q.reshape(np.shape(mat)[:-2] + (4,))


def mat_from_rotvec(rotvec):
    """Rotation vector (axis times angle) [rad] -> rotation matrix (Rodrigues; series near zero)."""
    v = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(v, axis=-1)[..., None, None]
    small = angle < 1e-4
    a2 = angle * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(small, 1 - a2 / 6 + a2 * a2 / 120, np.sin(angle) / np.where(small, 1.0, angle))
        c = np.where(small, 0.5 - a2 / 24 + a2 * a2 / 720, (1 - np.cos(angle)) / np.where(small, 1.0, a2))
    K = skew(v)
    return np.eye(3) + s * K + c * (K @ K)


def rotvec_from_mat(mat):
    """Rotation matrix -> rotation vector [rad], angle in [0, pi]."""
    q = quat_from_mat(mat)
    vec = q[..., 1:]
    sin_half = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sin_half, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(sin_half < 1e-12, 2.0 / np.maximum(q[..., :1], 1e-300), angle / np.where(sin_half < 1e-12, 1.0, sin_half))
    return vec * scale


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
