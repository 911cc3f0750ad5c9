"""WGS-84 Earth model: constants, radii of curvature, normal gravity, Earth and transport rates.

Constants and the normal-gravity formulas follow NIMA TR8350.2 (3rd ed., 2000), "Department of
Defense World Geodetic System 1984", sections 3 and 4. Latitude in radians, heights in metres.
The scalar kernels in :mod:`vanpos.ins.strapdown` repeat these few formulas in compiled form and are
tested against the functions here.
"""

import numpy as np

A = 6378137.0
"""Semi-major axis [m]."""
F = 1.0 / 298.257223563
"""Flattening."""
B = A * (1.0 - F)
"""Semi-minor axis [m]."""
E2 = F * (2.0 - F)
"""First eccentricity squared."""
RATE = 7.292115e-5
"""Earth rotation rate [rad/s]."""
GM = 3.986004418e14
"""Geocentric gravitational constant [m^3/s^2]."""
GAMMA_EQUATOR = 9.7803253359
"""Normal gravity on the ellipsoid at the equator [m/s^2]."""
GAMMA_POLE = 9.8321849378
"""Normal gravity on the ellipsoid at the poles [m/s^2]."""
SOMIGLIANA_K = (B * GAMMA_POLE) / (A * GAMMA_EQUATOR) - 1.0
M_RATIO = RATE**2 * A**2 * B / GM
"""m = omega^2 a^2 b / GM, in the height correction of normal gravity."""


def principal_radii(lat, h=0.0):
    """Meridian and transverse (prime-vertical) radii of curvature.

    Parameters
    ----------
    lat : (...) latitude [rad].
    h : (...) ellipsoidal height [m]; when given, ``R + h`` is returned for both radii.

    Returns
    -------
    rm, rn : meridian radius M (+ h) and transverse radius N (+ h) [m], shaped like ``lat``.
    """
    s2 = np.sin(lat) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    rn = A / w
    rm = rn * (1.0 - E2) / (w * w)
    return rm + h, rn + h


def gravity(lat, h=0.0):
    """Magnitude of WGS-84 normal gravity (gravitation plus centrifugal) at latitude and height.

    Somigliana's closed formula on the ellipsoid, with the second-order height correction of
    TR8350.2 eq. 4-3. The normal-gravity vector is taken along the ellipsoid normal (down in n);
    its deflection with height (< 1e-8 rad per metre) is neglected here and in the mechanization alike.

    Parameters
    ----------
    lat : (...) latitude [rad].
    h : (...) ellipsoidal height [m].

    Returns
    -------
    (...) gravity [m/s^2].
    """
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_RATIO - 2.0 * F * s2) * h + 3.0 / A**2 * h * h)


def gravity_n(lat, h=0.0):
    """Normal-gravity vector in n (NED) [m/s^2], shape ``lat.shape + (3,)``."""
    g = np.asarray(gravity(lat, h))
    out = np.zeros(g.shape + (3,))
    out[..., 2] = g
    return out


def rate_n(lat):
    """Earth rate omega_ie_n resolved in n [rad/s], shape ``lat.shape + (3,)``."""
    lat = np.asarray(lat, dtype=float)
    out = np.zeros(lat.shape + (3,))
    out[..., 0] = RATE * np.cos(lat)
    out[..., 2] = -RATE * np.sin(lat)
    return out


def transport_rate_n(lla, v_n):
    """Transport rate omega_en_n: rate of n relative to e, resolved in n [rad/s].

    Parameters
    ----------
    lla : (3,) or (N, 3) latitude [rad], longitude [rad], height [m].
    v_n : (3,) or (N, 3) velocity north, east, down [m/s].

    Returns
    -------
    (3,) or (N, 3), same rank as the input.
    """
    lla = np.asarray(lla, dtype=float)
    v_n = np.asarray(v_n, dtype=float)
    lat, h = lla[..., 0], lla[..., 2]
    rm, rn = principal_radii(lat, h)
    out = np.empty(np.broadcast_shapes(lla.shape, v_n.shape))
    out[..., 0] = v_n[..., 1] / rn
    out[..., 1] = -v_n[..., 0] / rm
    out[..., 2] = -v_n[..., 1] * np.tan(lat) / rn
    return out


def d_matrix(lla):
    """The paper's D = diag(M + h, (N + h) cos(lat), -1): maps lla rates to NED velocity.

    ``v_n = D @ d(lla)/dt`` and, for small differences, ``delta_ned = D @ delta_lla``.

    Parameters
    ----------
    lla : (3,) or (N, 3).

    Returns
    -------
    (3, 3) or (N, 3, 3).
    """
    lla = np.asarray(lla, dtype=float)
    rm, rn = principal_radii(lla[..., 0], lla[..., 2])
    out = np.zeros(lla.shape[:-1] + (3, 3))
    out[..., 0, 0] = rm
    out[..., 1, 1] = rn * np.cos(lla[..., 0])
    out[..., 2, 2] = -1.0
    return out
