import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vanpos import earth
from vanpos.ins import strapdown


def test_normal_gravity_reference_values():
    # NIMA TR8350.2 table 3.4: normal gravity at the equator and the poles on the ellipsoid.
    assert earth.gravity(0.0) == np.float64(9.7803253359)
    np.testing.assert_allclose(earth.gravity(np.pi / 2), 9.8321849378, atol=1e-10)
    np.testing.assert_allclose(earth.gravity(-np.pi / 2), 9.8321849378, atol=1e-10)
    # Free-air gradient ~ -3.086e-6 s^-2 near the equator (TR8350.2 eq. 4-3).
    gradient = (earth.gravity(0.0, 100.0) - earth.gravity(0.0, 0.0)) / 100.0
    np.testing.assert_allclose(gradient, -3.0877e-6, rtol=2e-3)


def test_radii_reference_values():
    rm, rn = earth.principal_radii(0.0)
    np.testing.assert_allclose(rn, earth.A, rtol=1e-15)
    np.testing.assert_allclose(rm, earth.A * (1 - earth.E2), rtol=1e-15)
    rm, rn = earth.principal_radii(np.pi / 2)
    np.testing.assert_allclose([rm, rn], earth.A**2 / earth.B, rtol=1e-12)


@given(st.floats(-1.5, 1.5), st.floats(-500.0, 9000.0))
def test_compiled_earth_model_matches_reference(lat, h):
    np.testing.assert_allclose(strapdown.gravity(lat, h), earth.gravity(lat, h), rtol=1e-15)
    np.testing.assert_allclose(strapdown.radii(lat, h), earth.principal_radii(lat, h), rtol=1e-15)


def test_transport_rate_and_d_matrix_agree():
    lla = np.array([0.6, 2.0, 300.0])
    v_n = np.array([12.0, -7.0, 0.5])
    lla_rate = np.linalg.solve(earth.d_matrix(lla), v_n)
    w = earth.transport_rate_n(lla, v_n)
    # omega_en_n = (lon_rate cos lat, -lat_rate, -lon_rate sin lat).
    np.testing.assert_allclose(w, [lla_rate[1] * np.cos(lla[0]), -lla_rate[0], -lla_rate[1] * np.sin(lla[0])],
                               rtol=1e-12)
    assert earth.d_matrix(np.stack([lla, lla])).shape == (2, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(earth.rate_n(0.7)), earth.RATE)
