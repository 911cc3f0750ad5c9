import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vanpos import earth, geodesy

lats = st.floats(-np.pi / 2 + 1e-9, np.pi / 2 - 1e-9)
lons = st.floats(-np.pi, np.pi)
heights = st.floats(-10_000.0, 1_000_000.0)


def test_ecef_reference_points():
    np.testing.assert_allclose(geodesy.lla2ecef([0.0, 0.0, 0.0]), [earth.A, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodesy.lla2ecef([np.pi / 2, 0.0, 0.0]), [0, 0, earth.B], atol=1e-9)
    np.testing.assert_allclose(geodesy.lla2ecef([0.0, np.pi / 2, 100.0]), [0, earth.A + 100, 0], atol=1e-9)
    np.testing.assert_allclose(geodesy.ecef2lla([0.0, 0.0, -earth.B - 5.0]), [-np.pi / 2, 0.0, 5.0], atol=1e-9)


@given(lats, lons, heights)
def test_lla_ecef_round_trip(lat, lon, h):
    back = geodesy.ecef2lla(geodesy.lla2ecef([lat, lon, h]))
    assert abs(back[0] - lat) < 1e-12
    assert abs(np.angle(np.exp(1j * (back[1] - lon)))) * np.cos(lat) < 1e-12
    assert abs(back[2] - h) < 1e-5


@given(st.floats(-1.4, 1.4), lons, st.lists(st.floats(-5000, 5000), min_size=3, max_size=3))
def test_ned_enu_round_trips(lat, lon, offset):
    origin = np.array([lat, lon, 50.0])
    lla = geodesy.ned2lla(offset, origin)
    np.testing.assert_allclose(geodesy.lla2ned(lla, origin), offset, atol=1e-6)
    np.testing.assert_allclose(geodesy.lla2enu(lla, origin), np.array(offset)[[1, 0, 2]] * [1, 1, -1], atol=1e-6)
    np.testing.assert_allclose(geodesy.enu2lla(geodesy.lla2enu(lla, origin), origin), lla, atol=1e-9)


def test_ned_axes_and_small_offsets():
    origin = np.array([np.radians(40.0), np.radians(-105.0), 1600.0])
    north = geodesy.ned2lla([1.0, 0.0, 0.0], origin)
    east = geodesy.ned2lla([0.0, 1.0, 0.0], origin)
    down = geodesy.ned2lla([0.0, 0.0, 1.0], origin)
    d = earth.d_matrix(origin)
    np.testing.assert_allclose((north - origin)[0] * d[0, 0], 1.0, rtol=1e-6)
    np.testing.assert_allclose((east - origin)[1] * d[1, 1], 1.0, rtol=1e-6)
    np.testing.assert_allclose(down[2] - origin[2], -1.0, atol=1e-6)
    np.testing.assert_allclose(geodesy.lla_difference_ned(geodesy.lla_offset(origin, [3.0, -4.0, 2.0]), origin),
                               [3.0, -4.0, 2.0], atol=1e-8)
    # C_en is a rotation and maps NED down to minus the ellipsoid normal.
    C_en = geodesy.mat_en(origin[0], origin[1])
    np.testing.assert_allclose(C_en @ C_en.T, np.eye(3), atol=1e-15)
    up_e = geodesy.lla2ecef(origin + [0, 0, 1]) - geodesy.lla2ecef(origin)
    np.testing.assert_allclose(C_en @ [0, 0, -1], up_e, atol=1e-9)
