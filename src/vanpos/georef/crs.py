"""Mapping grids through pyproj: WGS-84 positions to a projected CRS, and the grid's rotation.

A mapping frame ``m`` is a projected CRS's grid: x grid east, y grid north, z the ellipsoidal height
(no geoid is applied: a height in another datum is the user's step). Grid north differs from true
north by the convergence of the meridians; :meth:`MappingGrid.rotation` gives ``C_m,enu`` at each
point, the rotation about up that carries local east-north-up into grid axes, found numerically from
the projection itself (so that it holds for any CRS, not only transverse Mercator).
"""

import numpy as np

from vanpos.errors import VanposInputError


def utm_epsg(lat, lon):
    """EPSG code of the WGS-84 UTM zone holding (lat, lon) [rad] (Norway / Svalbard exceptions not made)."""
    lon_deg = (np.degrees(lon) + 180.0) % 360.0 - 180.0
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


class MappingGrid:
    """A projected CRS (EPSG code), with forward and inverse transformation of WGS-84 positions."""

    def __init__(self, epsg):
        from pyproj import CRS, Transformer
        from pyproj.exceptions import CRSError

        try:
            self.crs = CRS.from_epsg(int(epsg))
        except (CRSError, ValueError, TypeError):
            raise VanposInputError(f"unknown EPSG code {epsg!r}", field="crs") from None
        if not self.crs.is_projected:
            raise VanposInputError(f"EPSG:{epsg} ({self.crs.name}) is not a projected CRS; expected a grid "
                                   "in metres", field="crs")
        self.epsg = int(epsg)
        self.name = self.crs.name
        self._forward = Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        self._inverse = Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)

    @classmethod
    def for_positions(cls, lla, epsg=None):
        """The CRS ``epsg``, or the UTM zone of the first position."""
        lla = np.atleast_2d(lla)
        return cls(epsg if epsg is not None else utm_epsg(lla[0, 0], lla[0, 1]))

    def to_grid(self, lla):
        """(N, 3) grid easting, northing [m] and ellipsoidal height from lla (N, 3)."""
        lla = np.atleast_2d(np.asarray(lla, dtype=float))
        x, y = self._forward.transform(np.degrees(lla[:, 1]), np.degrees(lla[:, 0]))
        return np.column_stack([x, y, lla[:, 2]])

    def to_lla(self, xyz):
        """Grid coordinates (M, 3) [m] -> lla (M, 3) [rad, rad, m]."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        lon, lat = self._inverse.transform(xyz[:, 0], xyz[:, 1])
        return np.column_stack([np.radians(lat), np.radians(lon), xyz[:, 2]])

    def convergence(self, lla):
        """(N,) grid azimuth of true north [rad], clockwise from grid north (negative where true
        north lies west of grid north)."""
        lla = np.atleast_2d(np.asarray(lla, dtype=float))
        step = 1e-7  # rad of latitude, ~0.6 m
        a = self.to_grid(lla)
        b = self.to_grid(lla + [step, 0.0, 0.0])
        return np.arctan2(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])

    def rotation(self, lla):
        """(N, 3, 3) ``C_m,enu``: local east-north-up to grid axes at each position."""
        g = self.convergence(lla)
        c, s = np.cos(g), np.sin(g)
        R = np.zeros((len(g), 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, s, -s, c, 1.0
        return R
