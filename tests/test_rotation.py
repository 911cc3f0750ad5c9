import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vanpos import rotation


def test_heading_pitch_roll_meaning():
    east = rotation.mat_from_rph([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(east @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # body forward points east
    nose_up = rotation.mat_from_rph([0.0, np.radians(10), 0.0])
    assert (nose_up @ [1, 0, 0])[2] < 0  # forward axis rises: its down component is negative
    right_down = rotation.mat_from_rph([np.radians(10), 0.0, 0.0])
    assert (right_down @ [0, 1, 0])[2] > 0  # positive roll lowers the right side


def test_matches_explicit_zyx_product():
    r, p, y = 0.1, -0.2, 2.5
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    np.testing.assert_allclose(rotation.mat_from_rph([r, p, y]), rz @ ry @ rx, atol=1e-15)


angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(0.0, 6.28))


@given(angles)
def test_round_trips_and_scipy_consistency(rph):
    rph = np.array(rph)
    q = rotation.quat_from_rph(rph)
    np.testing.assert_allclose(rotation.mat_from_quat(q), rotation.mat_from_rph(rph), atol=1e-12)
    np.testing.assert_allclose(rotation.attitude_error(rotation.rph_from_quat(q), rph), 0.0, atol=1e-9)
    mat = rotation.mat_from_rph(rph)
    np.testing.assert_allclose(rotation.mat_from_rotvec(rotation.rotvec_from_mat(mat)), mat, atol=1e-12)
    q_scipy = Rotation.from_matrix(mat).as_quat(scalar_first=True)
    assert min(np.abs(q - q_scipy).max(), np.abs(q + q_scipy).max()) < 1e-12


def test_stacks_and_skew():
    rph = np.random.default_rng(0).uniform(-1, 1, (5, 3))
    assert rotation.mat_from_rph(rph).shape == (5, 3, 3)
    assert rotation.quat_from_rph(rph).shape == (5, 4)
    a, b = rph[0], rph[1]
    np.testing.assert_allclose(rotation.skew(a) @ b, np.cross(a, b))
    np.testing.assert_allclose(rotation.wrap_pi(np.array([3 * np.pi, -3 * np.pi / 2])), [np.pi, np.pi / 2])


def test_every_conversion_matches_scipy():
    """The closed forms against scipy's Rotation (which the package no longer imports) over random stacks,
    small rotation vectors and angles near pi included."""
    rng = np.random.default_rng(7)
    n = 2000
    rph = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n), rng.uniform(0, 2 * np.pi, n)])
    ref = Rotation.from_euler("ZYX", rph[:, ::-1])
    mat = ref.as_matrix()
    np.testing.assert_allclose(rotation.mat_from_rph(rph), mat, atol=1e-14)
    np.testing.assert_allclose(rotation.quat_from_rph(rph), ref.as_quat(scalar_first=True), atol=1e-14)
    np.testing.assert_allclose(rotation.attitude_error(rotation.rph_from_mat(mat), rph), 0.0, atol=1e-13)
    np.testing.assert_allclose(rotation.quat_from_mat(mat), ref.as_quat(canonical=True, scalar_first=True), atol=1e-14)
    q = rng.normal(size=(n, 4))
    np.testing.assert_allclose(rotation.mat_from_quat(q), Rotation.from_quat(q, scalar_first=True).as_matrix(),
                               atol=1e-14)
    np.testing.assert_allclose(rotation.attitude_error(rotation.rph_from_quat(q),
                                                       rotation.rph_from_mat(rotation.mat_from_quat(q))), 0.0, atol=0)
    rotvec = rng.normal(size=(n, 3)) * rng.choice([1e-7, 1e-3, 0.5, 1.8], size=(n, 1))
    rotvec[0] = [0.0, 0.0, np.pi]
    rot = Rotation.from_rotvec(rotvec)
    np.testing.assert_allclose(rotation.mat_from_rotvec(rotvec), rot.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(rotation.rotvec_from_mat(rot.as_matrix()), rot.as_rotvec(), atol=1e-13)
    other = rph + rng.normal(size=rph.shape) * rng.choice([1e-9, 1e-3, 1.0], size=(n, 1))
    got = [rotation.angle_between_rph(a, b) for a, b in zip(other[:200], rph[:200])]
    want = (Rotation.from_euler("ZYX", other[:200, ::-1]) * ref[:200].inv()).magnitude()
    np.testing.assert_allclose(got, want, atol=1e-14)


def test_gimbal_lock_puts_the_vertical_rotation_in_the_heading():
    mat = rotation.mat_from_rph([0.0, np.pi / 2, 1.0])
    np.testing.assert_allclose(rotation.rph_from_mat(mat), [0.0, np.pi / 2, 1.0], atol=1e-12)
    np.testing.assert_allclose(rotation.mat_from_rph(rotation.rph_from_mat(mat)), mat, atol=1e-12)
