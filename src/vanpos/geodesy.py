"""Conversions between lla (WGS-84 geodetic), ECEF and local NED / ENU frames.

Names follow ``<from>2<to>``. ``lla`` is (latitude [rad], longitude [rad], ellipsoidal height [m]).
All functions accept ``(3,)`` or ``(N, 3)`` and return the same rank. Map projections (pyproj) come
with the georeferencing products, not here.
"""

import numpy as np

from vanpos import earth


def lla2ecef(lla):
    """Geodetic lla -> ECEF position r_e [m]."""
    lla = np.asarray(lla, dtype=float)
    lat, lon, h = lla[..., 0], lla[..., 1], lla[..., 2]
    _, rn = earth.principal_radii(lat)
    cos_lat = np.cos(lat)
    return np.stack(
        [
            (rn + h) * cos_lat * np.cos(lon),
            (rn + h) * cos_lat * np.sin(lon),
            (rn * (1.0 - earth.E2) + h) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef2lla(r_e):
    """ECEF position r_e [m] -> geodetic lla.

    Bowring's parametric start followed by three fixed-point refinements of latitude, which
    converges to below 1e-12 rad for heights from -10 km to 1000 km (tested by round trips).
    """
    r_e = np.asarray(r_e, dtype=float)
    x, y, z = r_e[..., 0], r_e[..., 1], r_e[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    ep2 = earth.E2 / (1.0 - earth.E2)
    beta = np.arctan2(z * earth.A, p * earth.B)
    lat = np.arctan2(z + ep2 * earth.B * np.sin(beta) ** 3, p - earth.E2 * earth.A * np.cos(beta) ** 3)
    for _ in range(3):
        beta = np.arctan2((1.0 - earth.F) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + ep2 * earth.B * np.sin(beta) ** 3, p - earth.E2 * earth.A * np.cos(beta) ** 3)
    _, rn = earth.principal_radii(lat)
    cos_lat, sin_lat = np.cos(lat), np.sin(lat)
    # Height by the projection formula that stays well conditioned at the poles and the equator.
    h = p * cos_lat + z * sin_lat - earth.A * np.sqrt(1.0 - earth.E2 * sin_lat**2)
    return np.stack([lat, lon, h], axis=-1)


def mat_en(lat, lon):
    """C_en: maps NED vectors at (lat, lon) into ECEF axes; shape ``lat.shape + (3, 3)``."""
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    out = np.empty(np.broadcast_shapes(lat.shape, lon.shape) + (3, 3))
    out[..., 0, 0] = -sl * co
    out[..., 0, 1] = -so
    out[..., 0, 2] = -cl * co
    out[..., 1, 0] = -sl * so
    out[..., 1, 1] = co
    out[..., 1, 2] = -cl * so
    out[..., 2, 0] = cl
    out[..., 2, 1] = 0.0
    out[..., 2, 2] = -sl
    return out


_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ned2enu(x_ned):
    """Swap axis order NED <-> ENU (the map is its own inverse)."""
    return np.asarray(x_ned, dtype=float) @ _NED_TO_ENU.T


enu2ned = ned2enu


def ecef2ned(r_e, lla_origin):
    """ECEF position -> NED coordinates [m] relative to the origin ``lla_origin`` (3,)."""
    lla_origin = np.asarray(lla_origin, dtype=float)
    C_en = mat_en(lla_origin[0], lla_origin[1])
    return (np.asarray(r_e, dtype=float) - lla2ecef(lla_origin)) @ C_en


def ned2ecef(x_ned, lla_origin):
    """NED coordinates [m] relative to ``lla_origin`` (3,) -> ECEF position."""
    lla_origin = np.asarray(lla_origin, dtype=float)
    C_en = mat_en(lla_origin[0], lla_origin[1])
    return lla2ecef(lla_origin) + np.asarray(x_ned, dtype=float) @ C_en.T


def lla2ned(lla, lla_origin):
    """Geodetic lla -> NED coordinates [m] relative to ``lla_origin`` (3,)."""
    return ecef2ned(lla2ecef(lla), lla_origin)


def ned2lla(x_ned, lla_origin):
    """NED coordinates [m] relative to ``lla_origin`` (3,) -> geodetic lla."""
    return ecef2lla(ned2ecef(x_ned, lla_origin))


def lla2enu(lla, lla_origin):
    """Geodetic lla -> ENU coordinates [m] relative to ``lla_origin`` (3,)."""
    return ned2enu(lla2ned(lla, lla_origin))


def enu2lla(x_enu, lla_origin):
    """ENU coordinates [m] relative to ``lla_origin`` (3,) -> geodetic lla."""
    return ned2lla(enu2ned(x_enu), lla_origin)


def ecef2enu(r_e, lla_origin):
    """ECEF position -> ENU coordinates [m] relative to ``lla_origin``."""
    return ned2enu(ecef2ned(r_e, lla_origin))


def enu2ecef(x_enu, lla_origin):
    """ENU coordinates [m] relative to ``lla_origin`` -> ECEF position."""
    return ned2ecef(enu2ned(x_enu), lla_origin)


def lla_offset(lla, offset_n):
    """Position displaced by a small NED vector ``offset_n`` [m] from ``lla`` (lever arms, < 100 m).

    Exact through ECEF: the displacement is applied in the n frame at ``lla`` itself.
    """
    lla = np.asarray(lla, dtype=float)
    C_en = mat_en(lla[..., 0], lla[..., 1])
    r_e = lla2ecef(lla) + np.einsum("...ij,...j->...i", C_en, np.asarray(offset_n, dtype=float))
    return ecef2lla(r_e)


def lla_difference_ned(lla, lla_reference):
    """NED vector [m] from ``lla_reference`` to ``lla``, resolved in n at each reference point.

    Both (3,) or both (N, 3); for errors and innovations between nearby points.
    """
    lla = np.asarray(lla, dtype=float)
    lla_reference = np.asarray(lla_reference, dtype=float)
    C_en = mat_en(lla_reference[..., 0], lla_reference[..., 1])
    d_e = lla2ecef(lla) - lla2ecef(lla_reference)
    return np.einsum("...ji,...j->...i", C_en, d_e)
