"""Kalman algebra against textbook formulas, and the closed-loop RTS smoother against the textbook RTS."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm

from vanpos.filter.kalman import chi2_gate, innovation_statistics, joseph_update, predict, rts_step, \
    transition_from_rate
from vanpos.filter.kalman import pack_stack
from vanpos.filter.smoother import smooth_epochs


def test_transition_matches_the_matrix_exponential(rng):
    A = rng.normal(0.0, 0.05, (6, 6))
    out = np.empty((6, 6))
    errors = []
    for scale in (1.0, 0.5):
        transition_from_rate(scale * A, out)
        errors.append(np.linalg.norm(out - expm(scale * A), 2))
        norm = np.linalg.norm(scale * A, 2)
        assert errors[-1] <= norm ** 4 / 24 * np.exp(norm)  # the Taylor remainder bound
    assert 12 < errors[0] / errors[1] < 20  # fourth order: halving A divides the error by ~16


def test_joseph_update_equals_the_textbook_update(rng):
    n, m = 5, 2
    L = rng.normal(size=(n, n))
    P = L @ L.T + np.eye(n)
    H = rng.normal(size=(m, n))
    R = np.diag([0.3, 0.5])
    z = rng.normal(size=m)
    S, nis = innovation_statistics(P, H, R, z)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    expected_P = (np.eye(n) - K @ H) @ P
    assert np.isclose(nis, z @ np.linalg.solve(H @ P @ H.T + R, z))
    P_new = P.copy()
    dx = joseph_update(P_new, H, R, S, z)
    assert np.allclose(dx, K @ z)
    assert np.allclose(P_new, expected_P)
    assert chi2_gate(nis, np.inf) and not chi2_gate(np.nan, np.inf) and not chi2_gate(nis, nis * 0.5)


def _linear_problem(rng, steps=60):
    """Constant-velocity target in 1-D with a drifting bias, position measured every 3rd step."""
    dt = 0.5
    Phi = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.98]])
    Q = np.diag([1e-4, 2e-3, 1e-3])
    H = np.array([[1.0, 0.0, 1.0]])
    R = np.array([[0.04]])
    truth = np.zeros((steps, 3))
    truth[0] = [0.0, 1.0, 0.3]
    for k in range(1, steps):
        truth[k] = Phi @ truth[k - 1] + rng.multivariate_normal(np.zeros(3), Q)
    z = truth @ H.T + rng.normal(0.0, 0.2, (steps, 1))
    measured = np.arange(steps) % 3 == 0
    return Phi, Q, H, R, truth, z, measured


def test_closed_loop_smoother_equals_the_textbook_rts(rng):
    Phi, Q, H, R, truth, z, measured = _linear_problem(rng)
    steps = len(truth)
    P0 = np.diag([1.0, 0.5, 0.2])
    # Textbook: open-loop filter on the state, then the RTS recursion.
    x = np.zeros(3)
    P = P0.copy()
    xf, Pf, xp, Pp = [], [], [], []
    for k in range(steps):
        if k > 0:
            x = Phi @ x
            P = Phi @ P @ Phi.T + Q
        xp.append(x.copy())
        Pp.append(P.copy())
        if measured[k]:
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            x = x + K @ (z[k] - H @ x)
            P = (np.eye(3) - K @ H) @ P
        xf.append(x.copy())
        Pf.append(P.copy())
    xs, Ps = [xf[-1]], [Pf[-1]]
    for k in range(steps - 2, -1, -1):
        x_k, P_k = rts_step(Pf[k], Pp[k + 1], Phi, xf[k], xs[0], xp[k + 1], Ps[0])
        xs.insert(0, x_k)
        Ps.insert(0, P_k)
    # Closed loop: a nominal state carries the estimate; the filter's error state is reset after each
    # correction (error = nominal - truth, correction dx = K (prediction - measurement), nominal -= dx).
    nominal = np.zeros(3)
    P = P0.copy()
    nominals, P_minus, P_plus, dxs = [], [], [], []
    for k in range(steps):
        if k > 0:
            nominal = Phi @ nominal
            predict(P, Phi, Q)
        P_minus.append(P.copy())
        dx = np.zeros(3)
        if measured[k]:
            S, _ = innovation_statistics(P, H, R, H @ nominal - z[k])
            dx = joseph_update(P, H, R, S, H @ nominal - z[k])
            nominal = nominal - dx
        nominals.append(nominal.copy())
        P_plus.append(P.copy())
        dxs.append(dx)
    result = SimpleNamespace(layout=SimpleNamespace(active=(0, 1, 2), n=3), dx=np.array(dxs),
                             epoch_k=np.arange(steps), P_minus=pack_stack(P_minus), P_plus=pack_stack(P_plus),
                             Phi_top=np.ascontiguousarray(np.broadcast_to(Phi, (steps, 3, 3))),
                             Phi_diag=np.ones((steps, 3)))
    err, P_s = smooth_epochs(result)
    smoothed = np.array(nominals) - err
    assert np.allclose(np.array(nominals), np.array(xf), atol=1e-10)
    assert np.allclose(smoothed, np.array(xs), atol=1e-9)
    assert np.allclose(P_s, np.array(Ps), atol=1e-10)
    # and the smoother helps: smaller error than the filter against the truth
    assert np.sqrt(np.mean((smoothed - truth) ** 2)) < np.sqrt(np.mean((np.array(xf) - truth) ** 2))


def test_structured_prediction_equals_the_dense_one(rng):
    from vanpos.filter.kalman import discrete_noise, predict_structured, transition_from_rate_structured

    n, m = 12, 5
    A = np.zeros((n, n))
    A[:m] = rng.normal(0.0, 0.05, (m, n))
    A[np.arange(m, n), np.arange(m, n)] = -rng.uniform(0.0, 0.01, n - m)
    dense, structured = np.empty((n, n)), np.empty((n, n))
    transition_from_rate(A, dense)
    transition_from_rate_structured(A, m, structured)
    assert np.allclose(dense, structured, atol=1e-15)
    L = rng.normal(size=(n, n))
    P = L @ L.T
    Q = np.diag(rng.uniform(0.0, 1e-3, n))
    Q[:3, :3] += 1e-4
    expected = P.copy()
    predict(expected, dense, discrete_noise(dense, Q))
    predict_structured(P, structured, Q, m)
    assert np.allclose(P, expected, rtol=1e-12, atol=1e-14)


def test_a_correlated_gnss_error_state_takes_its_share_of_the_reported_covariance_once():
    """The reported GNSS covariance is the total: with a correlated-error state of sigma s, the fix's R
    is the total minus s^2 on each axis (never below 10 % of the total), axis correlations kept."""
    from vanpos.containers import GnssSolution
    from vanpos.filter.measurements import WHITE_FLOOR, Measurements, white_part
    from vanpos.filter.noise import GnssErrorModel

    sd = np.array([0.05, 0.04, 0.08])
    corr = np.array([[1.0, 0.3, -0.2], [0.3, 1.0, 0.1], [-0.2, 0.1, 1.0]])
    total = (sd[:, None] * corr * sd[None, :])[None]
    white = white_part(total, (0.03, 0.04, 0.02))[0]
    np.testing.assert_allclose(np.diag(white), [0.05 ** 2 - 0.03 ** 2, WHITE_FLOOR * 0.04 ** 2, 0.08 ** 2 - 0.02 ** 2])
    d = np.sqrt(np.diag(white))
    np.testing.assert_allclose(white / np.outer(d, d), corr, atol=1e-12)
    gnss = GnssSolution(np.array([0.0, 1.0]), np.zeros((2, 3)), np.repeat(total, 2, axis=0))
    packed = Measurements().add_gnss("rover", gnss, np.zeros(3), correlated=GnssErrorModel((0.03, 0.04, 0.02), 60.0)).pack()
    np.testing.assert_allclose(packed.cov[:9].reshape(3, 3), white)
    plain = Measurements().add_gnss("rover", gnss, np.zeros(3)).pack()
    np.testing.assert_allclose(plain.cov[:9].reshape(3, 3), total[0])


def test_a_measurement_believed_exactly_or_never_usable_is_an_error():
    from vanpos.containers import GnssSolution
    from vanpos.errors import VanposInputError
    from vanpos.filter.measurements import Measurements

    cov = np.repeat(np.eye(3)[None] * 1e-4, 3, axis=0)
    cov[1, 2, 2] = 0.0  # a zero sigma in the file
    gnss = GnssSolution(np.array([0.0, 1.0, 2.0]), np.zeros((3, 3)), cov)
    with pytest.raises(VanposInputError, match="rover position.*week 0, 1.000 s of week"):
        Measurements().add_gnss("rover", gnss, np.zeros(3))
    with pytest.raises(VanposInputError, match="benchmark"):
        Measurements().add_height("benchmark", [0.0, 1.0], [1600.0, np.nan], 0.03)
    # an unused row may hold anything: the baseline's elevation row when only the azimuth is given
    Measurements().add_baseline("baseline", [0.0], [0.1], None, 0.01, None, np.array([1.0, 0.0, 0.0]))


def test_position_only_fixes_carry_their_course_for_realignment_but_not_across_a_gap():
    """Each position of a source without velocity measurements carries the 2 s difference of the fixes
    (north, east [m/s], the variance per axis): 10 m/s north-east at 1 Hz with 1 m fixes is that course,
    its variance 2 * 1 / 2^2 per axis (1 s and 2 / 1^2 on the edge of a gap); none at a lone fix in the gap,
    whose difference would be a chord from one side of it to the other, and none at all where the source
    has its own velocity measurements."""
    from vanpos import geodesy
    from vanpos.containers import GnssSolution
    from vanpos.filter.measurements import Measurements

    t = np.concatenate([np.arange(0.0, 20.0), [25.0], np.arange(30.0, 50.0)])
    ned = np.column_stack([7.0 * t, 7.0 * t, np.zeros_like(t)])
    lla0 = np.array([np.radians(45.0), np.radians(10.0), 100.0])
    lla = geodesy.ecef2lla(geodesy.lla2ecef(lla0) + ned @ geodesy.mat_en(lla0[0], lla0[1]).T)
    cov = np.repeat(np.eye(3)[None], len(t), axis=0)
    gnss = GnssSolution(t, lla, cov)
    course = Measurements().add_gnss("rover", gnss, np.zeros(3)).pack().course
    assert np.all(np.isnan(course[t == 25.0]))
    edge = (t == 0.0) | (t == 19.0) | (t == 30.0) | (t == 49.0)
    inner = ~edge & (t != 25.0)
    np.testing.assert_allclose(course[~np.isnan(course[:, 0]), :2], 7.0, rtol=1e-4)
    np.testing.assert_allclose(course[inner, 2], 0.5)
    np.testing.assert_allclose(course[edge, 2], 2.0)
    # positions the innovations found 4 times optimistic: the course as uncertain as the scaled fixes make it
    scaled = Measurements().add_gnss("rover", gnss, np.zeros(3), white_factor=np.full(len(t), 4.0)).pack().course
    np.testing.assert_allclose(scaled[inner, 2], 4.0 * 0.5)
    with_velocity = GnssSolution(t, lla, cov, np.tile([7.0, 7.0, 0.0], (len(t), 1)), cov * 0.01)
    assert np.all(np.isnan(Measurements().add_gnss("rover", with_velocity, np.zeros(3)).pack().course))
    assert np.all(np.isfinite(Measurements().add_gnss("rover", with_velocity, np.zeros(3), velocity=False)
                              .pack().course[inner]))


def test_chi_square_quantile_matches_scipy():
    """The gates' own chi-square quantile (scipy.special is not imported by a run) against scipy's, from the
    median to far tails, and its bad arguments refused."""
    from scipy.special import chdtri

    from vanpos.filter.forward import chi_square_quantile, chi_square_tail, gate_thresholds

    for dof in range(1, 41):
        for tail in (0.5, 0.05, 1e-4, 1e-8, 1e-14):
            x = chi_square_quantile(dof, tail)
            assert abs(x - chdtri(dof, tail)) <= 1e-13 * x, (dof, tail)
            assert abs(chi_square_tail(dof, x) - tail) <= 1e-12 * tail
    dof = np.array([3, 1, 2, 3, 0, 6])
    np.testing.assert_allclose(gate_thresholds(dof, 0.9999), chdtri(np.maximum(dof, 1), 1e-4), rtol=1e-13)
    assert np.all(np.isinf(gate_thresholds(dof, None)))
    for bad in ((0, 0.1), (2.5, 0.1), (2, 0.0), (2, 1.0)):
        with pytest.raises(ValueError):
            chi_square_quantile(*bad)


def test_reordered_products_give_the_dot_products_numbers_bit_for_bit(rng):
    """The congruence's loops ordered to run along rows, and a measurement's mostly zero rows taken by
    their non-zero entries, give the numbers of the plain dot products in the same order (k from 0), bit for
    bit; and Phi P Phi^T to rounding."""
    from vanpos.filter.kalman import congruence_into, noise_congruence_into, sparse_transpose_into, \
        times_transpose_into, transition_into

    def reference(Phi, P, m):  # each element a dot product (times_transpose_into), summed from 0 in k's order
        n = P.shape[0]
        T, out = np.empty((n, n)), np.empty((n, n))
        times_transpose_into(Phi, np.ascontiguousarray(P.T), T)
        T[m:] = np.diag(Phi)[m:, None] * P[m:]
        times_transpose_into(T, Phi, out)
        out[:, m:] = T[:, m:] * np.diag(Phi)[m:]
        return out

    for n, m in ((28, 9), (12, 5), (7, 7), (5, 0)):
        Phi = np.eye(n)
        Phi[:m] = rng.normal(0.0, 1.0, (m, n))
        Phi[np.arange(m, n), np.arange(m, n)] = rng.uniform(0.9, 1.0, n - m)
        L = rng.normal(size=(n, n))
        P = L @ L.T
        out = np.empty((n, n))
        congruence_into(Phi, P, m, np.empty((n, n)), np.empty((n, n)), np.empty((m, n)), out)
        assert np.array_equal(out, reference(Phi, P, m))
        np.testing.assert_allclose(out, Phi @ P @ Phi.T, rtol=1e-12, atol=1e-12 * np.abs(P).max())
        H = np.where(rng.random((3, n)) < 0.2, rng.normal(size=(3, n)), 0.0)
        H[:, 0] = -0.0  # a negative zero adds nothing either
        dense, sparse = np.empty((n, 3)), np.empty((n, 3))
        times_transpose_into(P, H, dense)
        sparse_transpose_into(P, H, sparse)
        assert np.array_equal(dense.view(np.int64), sparse.view(np.int64))  # the bits, signs of zeros too
        # the process noise's congruence, which leaves out the products of its zero blocks: the bits of the
        # whole congruence, with zeros in Phi and negative zeros in the noise's zero blocks
        Phi[:m][rng.random((m, n)) < 0.3] = 0.0
        Q = np.zeros((n, n))
        B = rng.normal(size=(m, m))
        Q[:m, :m] = B @ B.T
        Q[np.arange(m, n), np.arange(m, n)] = rng.uniform(0.0, 1e-3, n - m)
        held = np.arange(m, n, 3)  # states without noise
        Q[held, held] = 0.0
        Q[:m, m:][rng.random((m, n - m)) < 0.5] = -0.0
        Q[m:, :m] = Q[:m, m:].T
        whole, noise = np.empty((n, n)), np.empty((n, n))
        congruence_into(Phi, Q, m, np.empty((n, n)), np.empty((n, n)), np.empty((m, n)), whole)
        noise_congruence_into(Phi, Q, m, np.empty((n, m)), np.empty((m, n)), noise)
        assert np.array_equal(whole.view(np.int64), noise.view(np.int64)), (n, m)
        assert np.array_equal(whole.view(np.int64), reference(Phi, Q, m).view(np.int64))  # zeros of Phi skipped
        # the transition's rows from m on: their diagonal, zeros elsewhere, as the whole sum gives them
        A = np.zeros((n, n))
        A[:m] = np.where(rng.random((m, n)) < 0.3, 0.0, rng.normal(0.0, 0.05, (m, n)))
        A[np.arange(m, n), np.arange(m, n)] = -rng.uniform(0.0, 0.01, n - m)
        A2, A3, out = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
        transition_into(A, m, out, A2, A3)
        expected = A + 0.5 * A2 + A3 / 6.0 + np.eye(n)
        assert np.array_equal(out.view(np.int64), expected.view(np.int64)), (n, m)


def test_the_joseph_update_in_columns_gives_the_rows_numbers_bit_for_bit(rng):
    """The Joseph update with every state's gain solved at once (the state index innermost) gives the
    numbers of one row's substitution at a time, in the same order, bit for bit: P, the correction."""
    from numba import njit

    from vanpos.filter.kalman import innovation_into, joseph_update_into

    @njit
    def reference(P, PHt, S, L, innovation):  # row by row, each sum in the order of the measurement's rows
        n, m = P.shape[0], S.shape[0]
        K, KS, y, dx = np.empty((n, m)), np.empty((n, m)), np.empty(m), np.empty(n)
        for i in range(n):  # L L^T k_i = (P H^T)_i: forward, then back substitution
            for r in range(m):
                total = PHt[i, r]
                for k in range(r):
                    total -= L[r, k] * y[k]
                y[r] = total / L[r, r]
            for r in range(m - 1, -1, -1):
                total = y[r]
                for k in range(r + 1, m):
                    total -= L[k, r] * K[i, k]
                K[i, r] = total / L[r, r]
        for i in range(n):
            for a in range(m):
                total = 0.0
                for b in range(m):
                    total += K[i, b] * S[b, a]
                KS[i, a] = total
        for i in range(n):
            for j in range(i, n):
                value = P[i, j]
                for a in range(m):
                    value += -K[i, a] * PHt[j, a] - PHt[i, a] * K[j, a] + KS[i, a] * K[j, a]
                P[i, j] = value
                P[j, i] = value
        for i in range(n):
            total = 0.0
            for a in range(m):
                total += K[i, a] * innovation[a]
            dx[i] = total
        return dx

    for n, m in ((28, 3), (28, 2), (9, 1), (12, 6)):
        A = rng.normal(size=(n, n))
        P = A @ A.T + np.eye(n)
        H = np.where(rng.random((m, n)) < 0.3, rng.normal(size=(m, n)), 0.0)
        R = np.diag(rng.uniform(0.1, 1.0, m))
        z = rng.normal(size=m)
        PHt, S, L = np.empty((n, m)), np.empty((m, m)), np.empty((m, m))
        innovation_into(P, H, R, z, PHt, S, L, np.empty(m))
        expected_P = P.copy()
        expected_dx = reference(expected_P, PHt, S, L, z)
        dx = np.empty(n)
        joseph_update_into(P, PHt, S, L, z, np.empty((m, n)), np.empty((m, n)), np.empty((m, n)), dx)
        assert np.array_equal(P, expected_P) and np.array_equal(dx, expected_dx)


def test_the_epochs_covariance_parts_are_the_covariances_own_values(rng):
    """What a pass keeps per epoch of its packed covariances (the kernel's ``_epoch_parts``): the diagonal, the
    position and velocity variances in the physical order (NaN where the layout has none: here the vertical
    position) and the attitude block, read against the matrices before they were packed."""
    from vanpos.filter.kernel import _epoch_parts

    n, E = 9, 5
    active = np.array([0, 1, 3, 4, 5, 6, 7, 8, 12], np.int64)  # physical 2 (down position) absent
    att = np.array([5, 6, 7], np.int64)
    full_p, full_m = (np.stack([a @ a.T for a in rng.normal(size=(E, n, n))]) for _ in range(2))
    P_plus, P_minus = pack_stack(full_p), pack_stack(full_m)
    diag_p, diag_m, var_p, var_m = np.empty((E, n)), np.empty((E, n)), np.empty((E, 6)), np.empty((E, 6))
    att_p, att_m = np.empty((E, 3, 3)), np.empty((E, 3, 3))
    for e in range(E):
        _epoch_parts(P_plus, P_minus, e, active, att, diag_p, diag_m, var_p, var_m, att_p, att_m)
    for fulls, diag, var, block in ((full_p, diag_p, var_p, att_p), (full_m, diag_m, var_m, att_m)):
        for e in range(E):
            full = fulls[e]
            assert np.array_equal(diag[e], np.diag(full))
            assert np.array_equal(block[e], full[np.ix_(att, att)])
            expected = np.full(6, np.nan)
            expected[active[active < 6]] = np.diag(full)[active < 6]
            assert np.array_equal(var[e], expected, equal_nan=True)
