"""The filter's linear error model against finite differences of the nonlinear mechanization.

A nominal state is made from the truth by a known error (error = nominal minus truth, phi angle:
``C_nb(nominal) = exp(-[phi x]) C_nb(true)``) and both are propagated through the strapdown kernel;
the difference after a few seconds must match ``Phi dx0``, block by block. Likewise the
measurement Jacobians against differences of the measurement functions.
"""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vanpos.filter import kernel
from vanpos.filter.layout import BLOCKS, MISALIGNMENT_PAIRS, N_ESTIMATES, N_PHYSICAL, block_slice, estimate_slice
from vanpos.filter.measurements import BASELINE, FORCED, HEADING, HEIGHT, KIND_TABLE, NOT_REACHED, ODOMETER, REALIGN, RESET, \
    ODOMETER_UNSIGNED, POSITION, REJECTED, USED, ZERO_RATE
from vanpos.geodesy import lla_difference_ned
from vanpos.ins.strapdown import initial_state, integrate_states
from vanpos.rotation import mat_from_rph
from vanpos.sim import simulate

# 10 m of position error: enough for the 2g/R gravity-gradient term to show in five seconds
SCALES = {"pos": 10.0, "vel": 0.1, "att": 1e-3, "bg": 1e-4, "ba": 0.05, "sg": 2e-3, "sa": 2e-3, "mg": 2e-3,
          "ma": 2e-3}
FLOORS = {"pos": 2e-4, "vel": 2e-5, "att": 2e-7}
OFF = kernel.block_offsets()
PAIRS = kernel.misalignment_pairs()


@pytest.fixture(scope="module")
def moving(short_scenario):
    ds = simulate(short_scenario, np.random.default_rng(0), imu_grade="ideal")
    k0 = int(np.searchsorted(ds.truth.time, ds.truth.time[0] + 18.5))  # entering the 120 deg turn
    return ds, k0


def _error(nominal, true):
    """Physical navigation error (9,) of nominal state (10,) against the true one."""
    C_true = Rotation.from_quat(true[6:10], scalar_first=True).as_matrix()
    C_nom = Rotation.from_quat(nominal[6:10], scalar_first=True).as_matrix()
    return np.concatenate([lla_difference_ned(nominal[0:3], true[0:3]), nominal[3:6] - true[3:6],
                           Rotation.from_matrix(C_true @ C_nom.T).as_rotvec()])


def _sums(states, dtheta, dv, dt):
    C = Rotation.from_quat(states[:-1, 6:10], scalar_first=True).as_matrix()
    return (np.sum(C * dt[:, :, None], axis=0), np.einsum("kri,kj->rij", C, dv), np.einsum("kri,kj->rij", C, dtheta),
            np.einsum("kij,kj->i", C, dv))


def _residual(x, scale, mis):
    """Sensor output error of residual scale factors (3,) and misalignments (6,) on true increments (K, 3)."""
    M = np.diag(scale)
    for (i, j), m in zip(MISALIGNMENT_PAIRS, mis):
        M[i, j] = m
    return x @ M.T


@pytest.mark.parametrize("block", list(SCALES))
def test_transition_matches_the_perturbed_mechanization(moving, block):
    ds, k0 = moving
    imu, truth = ds.imu_ideal, ds.truth
    rng = np.random.default_rng(BLOCKS[block])
    dx0 = np.zeros(N_PHYSICAL)
    sl = block_slice(block)
    size = sl.stop - sl.start
    dx0[sl] = rng.choice([-1.0, 1.0], size) * rng.uniform(0.5, 1.0, size) * SCALES[block]
    true = initial_state(truth.lla[k0], truth.v_n[k0], truth.rph[k0])
    nominal = true.copy()
    kernel.apply_correction(nominal, np.zeros(N_ESTIMATES), -dx0, OFF)
    Phi_total = np.eye(N_PHYSICAL)
    tau = np.full(N_PHYSICAL, np.inf)
    A = np.zeros((N_PHYSICAL, N_PHYSICAL))
    k, step = k0, int(round(imu.rate_hz))
    for _ in range(5):  # five one-second propagations, as the filter does between GNSS epochs
        sl = slice(k, k + step + 1)
        dt = np.diff(imu.time[sl])[:, None]
        dth, dv = imu.dtheta_b[sl].copy(), imu.dv_b[sl].copy()
        # the nominal run sees the residual sensor errors: compensated = true + b dt + s * true
        dt_rows = np.vstack([dt[:1], dt])
        dth_n = dth + dx0[block_slice("bg")] * dt_rows + _residual(dth, dx0[block_slice("sg")], dx0[block_slice("mg")])
        dv_n = dv + dx0[block_slice("ba")] * dt_rows + _residual(dv, dx0[block_slice("sa")], dx0[block_slice("ma")])
        true_run = integrate_states(imu.time[sl], dth, dv, true)
        nom_run = integrate_states(imu.time[sl], dth_n, dv_n, nominal)
        sums = _sums(nom_run, dth_n[1:], dv_n[1:], dt)
        end = nom_run[-1]
        kernel.error_rate_matrix(end[0], end[2], end[3], end[4], end[5], *sums, 1.0, float(dt.sum()), tau, OFF,
                                 PAIRS, A)
        Phi_total = expm(A) @ Phi_total
        true, nominal, k = true_run[-1], nom_run[-1], k + step
    predicted = (Phi_total @ dx0)[:9]
    actual = _error(nominal, true)
    for name in ("pos", "vel", "att"):
        sl = slice(BLOCKS[name], BLOCKS[name] + 3)
        tol = 0.03 * np.max(np.abs(actual[sl])) + FLOORS[name]
        assert np.all(np.abs(predicted[sl] - actual[sl]) <= tol), (name, predicted[sl], actual[sl])


def _measure(kind, state, C_nb, lever, omega, value, estimates):
    rows = len(KIND_TABLE[kind].rows)
    z, H = np.zeros(rows), np.zeros((rows, N_PHYSICAL))
    kernel.measurement_model(kind, state[0:3], state[3:6], np.zeros(3), C_nb, lever, omega, value, estimates, 0.0,
                             OFF, PAIRS, np.zeros((kernel.WORK_ROWS, 3)), z, H)
    return z, H


@pytest.mark.parametrize("kind", [k.code for k in KIND_TABLE if k.name != "zero_velocity"])
def test_measurement_jacobian_matches_differences(moving, kind):
    ds, k0 = moving
    truth = ds.truth
    rng = np.random.default_rng(kind)
    true = initial_state(truth.lla[k0], truth.v_n[k0], truth.rph[k0])
    lever = np.array([1.0, 0.2, -1.5])
    omega = ds.imu_ideal.dtheta_b[k0] / ds.imu_ideal.dt[k0]
    value = np.zeros(len(KIND_TABLE[kind].rows))
    if kind == POSITION:
        value = truth.lla[k0] + [1e-7, -1e-7, 0.3]
    if kind == HEIGHT:
        value[0] = truth.lla[k0, 2] + 0.3
    if kind == HEADING:
        value[0] = truth.rph[k0, 2] + 0.01
    if kind == BASELINE:
        lever = np.array([1.5, -0.4, 0.3])  # a baseline off the body x axis, tilted
        u = mat_from_rph(truth.rph[k0]) @ lever
        value[0] = np.arctan2(u[1], u[0]) - 0.01
        value[1] = np.arctan2(-u[2], np.hypot(u[0], u[1])) + 0.01
    C_true = Rotation.from_quat(true[6:10], scalar_first=True).as_matrix()
    if kind == ODOMETER:
        value[0] = 1.02 * (C_true.T @ true[3:6])[0]  # a 2 % long odometer
    if kind == ODOMETER_UNSIGNED:
        value[0] = 1.02 * abs((C_true.T @ true[3:6])[0])
    # the zero rate corrects its measured mean rate with the estimated gyro errors themselves
    estimated = ("gnss", "odo", "lever") + (("bg", "sg", "mg") if kind == ZERO_RATE else ())
    if kind == ZERO_RATE:  # parked: the rate is the Earth's
        lat = truth.lla[k0, 0]
        omega = C_true.T @ (7.292115e-5 * np.array([np.cos(lat), 0.0, -np.sin(lat)]))
        value = omega.copy()
    z_true, H = _measure(kind, true, C_true, lever, omega, value, np.zeros(N_ESTIMATES))
    for block in ("pos", "vel", "att", "bg", "sg", "mg", "gnss", "odo", "lever"):
        dx = np.zeros(N_PHYSICAL)
        scale = {"pos": 0.5, "vel": 0.05, "att": 2e-3, "bg": 2e-3, "sg": 1e-2, "mg": 1e-2, "gnss": 0.3,
                 "odo": 1e-2, "lever": 0.2}[block]
        sl = block_slice(block)
        dx[sl] = rng.normal(0.0, scale, sl.stop - sl.start)
        nominal = true.copy()
        kernel.apply_correction(nominal, np.zeros(N_ESTIMATES), -dx, OFF)
        C_nom = Rotation.from_quat(nominal[6:10], scalar_first=True).as_matrix()
        omega_nom = omega + dx[block_slice("bg")] + _residual(omega[None], dx[block_slice("sg")],
                                                              dx[block_slice("mg")])[0]
        # the estimated blocks (GNSS error, odometer scale, lever-arm residual): the truth holds the
        # measured value, the filter's estimate is off by the residual dx
        estimates = np.zeros(N_ESTIMATES)
        for name in estimated:
            estimates[estimate_slice(name)] = -dx[block_slice(name)]
        z_nom, _ = _measure(kind, nominal, C_nom, lever, omega_nom, value, estimates)
        actual = z_nom - z_true
        predicted = H @ dx
        # second-order terms: a row that is flat to first order still moves by ~ scale^2 * |v|
        atol = 1e-3 * scale + 1e-9 + 2e-3 * np.max(np.abs(actual))
        assert np.allclose(predicted, actual, rtol=0.02, atol=atol), (block, predicted, actual)


def test_the_kernel_and_the_registries_agree():
    """The kernel's block identities name registry blocks; its kind codes are the registry's; the
    vertical-reset targets are the strapdown state's height and down velocity."""
    from vanpos.filter.measurements import _VERTICAL_NAV_STATE
    from vanpos.ins import strapdown

    assert [BLOCKS[name] for name in kernel.KERNEL_BLOCKS] == OFF.tolist()
    assert (kernel._POSITION, kernel._VELOCITY, kernel._ZERO_VELOCITY, kernel._HEADING, kernel._BASELINE,
            kernel._BODY_VELOCITY, kernel._ODOMETER, kernel._HEIGHT, kernel._ZERO_RATE, kernel._ODOMETER_UNSIGNED) == \
        tuple(k.code for k in KIND_TABLE)
    assert (kernel._USED, kernel._REJECTED, kernel._NOT_REACHED, kernel._FORCED, kernel._RESET, kernel._REALIGN) == \
        (USED, REJECTED, NOT_REACHED, FORCED, RESET, REALIGN)
    assert _VERTICAL_NAV_STATE == {"pos": strapdown.HEIGHT, "vel": strapdown.VD}


def test_an_unknown_measurement_kind_is_an_error():
    state = np.zeros(10)
    state[6] = 1.0
    with pytest.raises(ValueError, match="unknown measurement kind"):
        kernel.measurement_model(len(KIND_TABLE), state[0:3], state[3:6], np.zeros(3), np.eye(3), np.zeros(3),
                                 np.zeros(3), np.zeros(1), np.zeros(N_ESTIMATES), 0.0, OFF, PAIRS, np.zeros((kernel.WORK_ROWS, 3)),
                                 np.zeros(1), np.zeros((1, N_PHYSICAL)))
