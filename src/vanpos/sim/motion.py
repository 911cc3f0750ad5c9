"""True motion of a scenario in continuous time, and the ideal IMU by inverse mechanization.

A scenario is a sequence of segments. Within a segment each of the four motion channels — speed along
the body x axis, heading, pitch and roll — moves by a smooth window, so speed, attitude and their first
two derivatives are continuous at every boundary:

* a *step* of size ``d`` over duration ``T``: ``q(t) = q0 + d W(tau)``, ``W(tau) = tau - sin(2 pi tau) / (2 pi)``,
  ``tau = (t - t_start) / T``; the rate ``d / T * 2 sin^2(pi tau)`` has mean ``d / T`` and peaks at twice it;
* a *bump* of amplitude ``a``: ``q(t) = q0 + a sin^2(pi tau)``, back to ``q0`` at the end (a climb).

The vehicle moves along its body x axis (no side slip): ``v_n = s (cos p cos y, cos p sin y, -sin p)``, backwards
where the speed ``s`` is negative (reversing).
Position (lla) is the solution of ``d(lla)/dt = D^-1 v_n``, integrated per segment with DOP853 at a
relative tolerance of 1e-13 and dense output, so it is known at any time.

The ideal IMU is the paper's inverse mechanization (eqs. 11-12) in continuous time,
``f_b = C_bn (dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n)`` and
``omega_ib_b = C_bn (omega_ie_n + omega_en_n) + omega_nb_b``, integrated over each sampling interval
by 4-point Gauss-Legendre quadrature into the increments an integrating IMU outputs.
"""

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from vanpos import earth, geodesy, rotation
from vanpos.containers import ImuData, Trajectory

SPEED, HEADING, PITCH, ROLL = range(4)
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(4)


@dataclass
class MotionSegments:
    """Per-segment parameters of the four channels (speed [m/s], heading, pitch, roll [rad]).

    Attributes
    ----------
    start : (S,) start time of each segment, seconds from the scenario start.
    duration : (S,) [s], > 0.
    value0 : (S, 4) channel values at each segment start.
    step : (S, 4) change over the segment by the W window.
    bump : (S, 4) amplitude of a sin^2 bump (returns to the start value).
    """

    start: np.ndarray
    duration: np.ndarray
    value0: np.ndarray
    step: np.ndarray
    bump: np.ndarray

    @property
    def end(self):
        """Time of the end of the last segment [s from the start]."""
        return float(self.start[-1] + self.duration[-1])

    def channels(self, t):
        """Channel values and rates at times ``t`` (M,) [s from start]: two (M, 4) arrays."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.start, t, side="right") - 1, 0, len(self.start) - 1)
        T = self.duration[i]
        tau = np.clip((t - self.start[i]) / T, 0.0, 1.0)[:, None]
        two_pi_tau = 2.0 * np.pi * tau
        w = tau - np.sin(two_pi_tau) / (2.0 * np.pi)
        w_rate = (1.0 - np.cos(two_pi_tau)) / T[:, None]
        b = 0.5 * (1.0 - np.cos(two_pi_tau))
        b_rate = np.pi * np.sin(two_pi_tau) / T[:, None]
        value = self.value0[i] + self.step[i] * w + self.bump[i] * b
        rate = self.step[i] * w_rate + self.bump[i] * b_rate
        return value, rate


def _velocity_and_acceleration(value, rate):
    """v_n and dv_n/dt (M, 3) from channel values and rates (M, 4)."""
    s, y, p = value[:, SPEED], value[:, HEADING], value[:, PITCH]
    s_dot, y_dot, p_dot = rate[:, SPEED], rate[:, HEADING], rate[:, PITCH]
    cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
    u = np.stack([cp * cy, cp * sy, -sp], axis=-1)
    u_dot = np.stack([-sp * p_dot * cy - cp * sy * y_dot, -sp * p_dot * sy + cp * cy * y_dot, -cp * p_dot], axis=-1)
    return s[:, None] * u, s_dot[:, None] * u + s[:, None] * u_dot


def _omega_nb_b(value, rate):
    """Body rate relative to n, resolved in b, from the Euler angles and their rates (M, 3)."""
    roll, pitch = value[:, ROLL], value[:, PITCH]
    roll_dot, pitch_dot, yaw_dot = rate[:, ROLL], rate[:, PITCH], rate[:, HEADING]
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return np.stack(
        [roll_dot - yaw_dot * sp, pitch_dot * cr + yaw_dot * sr * cp, -pitch_dot * sr + yaw_dot * cr * cp],
        axis=-1,
    )


class Motion:
    """Continuous-time truth of one scenario.

    Parameters
    ----------
    segments : the channel profiles.
    lla0 : (3,) position at the scenario start [rad, rad, m].
    """

    def __init__(self, segments: MotionSegments, lla0):
        self.segments = segments
        self.lla0 = np.asarray(lla0, dtype=float)
        self._solutions = []
        lla = self.lla0.copy()
        for k in range(len(segments.start)):
            t0, t1 = segments.start[k], segments.start[k] + segments.duration[k]
            if segments.value0[k, SPEED] == 0.0 and segments.step[k, SPEED] == 0.0:  # parked
                self._solutions.append((t0, t1, lla.copy(), None))
                continue
            sol = solve_ivp(
                self._lla_rate, (t0, t1), lla, method="DOP853", rtol=1e-13,
                atol=[1e-15, 1e-15, 1e-9], dense_output=True,
            )
            if not sol.success:  # pragma: no cover - the right-hand side is smooth and bounded
                raise RuntimeError(f"truth integration failed in segment {k}: {sol.message}")
            self._solutions.append((t0, t1, lla.copy(), sol.sol))
            lla = sol.y[:, -1].copy()
        self.lla_end = lla

    def _lla_rate(self, t, lla):
        value, rate = self.segments.channels(np.array([t]))
        v_n, _ = _velocity_and_acceleration(value, rate)
        rm, rn = earth.principal_radii(lla[0], lla[2])
        return np.array([v_n[0, 0] / rm, v_n[0, 1] / (rn * np.cos(lla[0])), -v_n[0, 2]])

    @property
    def duration(self):
        """Length of the motion [s]."""
        return self.segments.end

    def position(self, t):
        """lla (M, 3) at times ``t`` (M,) [s from start]."""
        t = np.asarray(t, dtype=float)
        out = np.empty((t.shape[0], 3))
        starts = np.array([s[0] for s in self._solutions])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        for k in np.unique(idx):
            sel = idx == k
            t0, t1, lla_start, sol = self._solutions[k]
            out[sel] = lla_start if sol is None else sol(np.clip(t[sel], t0, t1)).T
        return out

    def state(self, t) -> "MotionState":
        """Every truth quantity at times ``t`` (M,) [s from start], evaluated once."""
        t = np.asarray(t, dtype=float)
        value, rate = self.segments.channels(t)
        v_n, a_n = _velocity_and_acceleration(value, rate)
        rph = np.stack([value[:, ROLL], value[:, PITCH], value[:, HEADING]], axis=-1)
        lla = self.position(t)
        omega_nb_b = _omega_nb_b(value, rate)
        C_nb = rotation.mat_from_rph(rph)
        omega_ie_n = earth.rate_n(lla[:, 0])
        omega_en_n = earth.transport_rate_n(lla, v_n)
        f_n = a_n + np.cross(2.0 * omega_ie_n + omega_en_n, v_n) - earth.gravity_n(lla[:, 0], lla[:, 2])
        omega_eb_b = np.einsum("nji,nj->ni", C_nb, omega_en_n) + omega_nb_b
        return MotionState(
            lla=lla, v_n=v_n, rph=rph, C_nb=C_nb,
            f_b=np.einsum("nji,nj->ni", C_nb, f_n),
            omega_ib_b=np.einsum("nji,nj->ni", C_nb, omega_ie_n) + omega_eb_b,
            omega_eb_b=omega_eb_b,
        )

    def point(self, t, lever_arm_m):
        """lla (M, 3), v_n (M, 3) and C_nb (M, 3, 3) of a point fixed to the body at ``lever_arm_m`` (3,) [m]
        from the IMU: position through the lever arm, velocity with ``C_nb (omega_eb_b x lever_arm_m)``."""
        st = self.state(t)
        lever_arm_m = np.asarray(lever_arm_m, dtype=float)
        offset_n = np.einsum("nij,j->ni", st.C_nb, lever_arm_m)
        v_n = st.v_n + np.einsum("nij,nj->ni", st.C_nb, np.cross(st.omega_eb_b, lever_arm_m))
        return geodesy.lla_offset(st.lla, offset_n), v_n, st.C_nb

    def trajectory(self, t, gps_time0=0.0):
        """Truth Trajectory at times ``t`` (M,) [s from start], time column = ``gps_time0 + t``."""
        st = self.state(t)
        rph = st.rph.copy()
        rph[:, 2] = np.mod(rph[:, 2], 2.0 * np.pi)
        return Trajectory(gps_time0 + np.asarray(t, float), st.lla, st.v_n, rph)

    def ideal_imu(self, t, gps_time0=0.0, chunk=50_000):
        """Ideal increments at sample times ``t`` (N,) [s from start]: row k over (t[k-1], t[k]].

        Row 0 (before the first sample) is the increment over the interval of the same length
        ending at ``t[0]``.
        """
        t = np.asarray(t, dtype=float)
        t_prev = np.concatenate([[t[0] - (t[1] - t[0])], t[:-1]])
        increments = np.empty((t.shape[0], 6))

        def rate_and_force(times):
            st = self.state(times)
            return np.hstack([st.omega_ib_b, st.f_b])

        for lo in range(0, t.shape[0], chunk):
            increments[lo:lo + chunk] = integrate_intervals(t_prev[lo:lo + chunk], t[lo:lo + chunk],
                                                            rate_and_force)
        return ImuData(gps_time0 + t, increments[:, :3], increments[:, 3:])


@dataclass
class MotionState:
    """Truth at M times: lla, v_n [m/s], rph [rad], C_nb (M, 3, 3), and the ideal inertial quantities
    f_b [m/s^2], omega_ib_b and omega_eb_b [rad/s], each (M, 3)."""

    lla: np.ndarray
    v_n: np.ndarray
    rph: np.ndarray
    C_nb: np.ndarray
    f_b: np.ndarray
    omega_ib_b: np.ndarray
    omega_eb_b: np.ndarray


def integrate_intervals(t_prev, t, quantity):
    """Integral of ``quantity(times) -> (M, ...)`` over each (t_prev[j], t[j]] by 4-point Gauss-Legendre."""
    t_prev, t = np.asarray(t_prev, dtype=float), np.asarray(t, dtype=float)
    half = 0.5 * (t - t_prev)
    nodes = (0.5 * (t + t_prev))[:, None] + half[:, None] * _GL_NODES[None, :]
    values = quantity(nodes.ravel())
    values = values.reshape(nodes.shape + values.shape[1:])
    return np.einsum("nj,nj...->n...", half[:, None] * _GL_WEIGHTS[None, :], values)
