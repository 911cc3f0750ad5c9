"""Every column vanpos writes, with its unit and meaning: the one place they are named.

The writers take their column names from here (``trajectory_csv.COLUMNS``, ``sbet.SBET_FIELDS`` …) and
:mod:`vanpos.docgen` writes the tables of ``docs/formats.md`` and ``docs/georef.md`` from it. Times are
GPS seconds of week everywhere, the week said beside them (a header comment, the ``gps_week`` column,
``log.json`` → ``inputs``); a file crossing a week boundary keeps counting past 604800.
"""

TOW = "GPS seconds of week"

TRAJECTORY = (
    ("time", "s", TOW),
    ("lat_deg", "deg", "latitude of the IMU reference point (WGS-84)"),
    ("lon_deg", "deg", "longitude"),
    ("h_m", "m", "ellipsoidal height"),
    ("vn_mps", "m/s", "velocity north"),
    ("ve_mps", "m/s", "velocity east"),
    ("vd_mps", "m/s", "velocity down"),
    ("roll_deg", "deg", "roll of the IMU body frame (forward-right-down) from the local level"),
    ("pitch_deg", "deg", "pitch"),
    ("heading_deg", "deg", "heading from true north, in [0, 360)"),
    ("sd_north_m", "m", "1-sigma of the position, north"),
    ("sd_east_m", "m", "1-sigma east"),
    ("sd_down_m", "m", "1-sigma down"),
    ("sd_vn_mps", "m/s", "1-sigma of the velocity north"),
    ("sd_ve_mps", "m/s", "1-sigma east"),
    ("sd_vd_mps", "m/s", "1-sigma down"),
    ("sd_roll_deg", "deg", "1-sigma of the roll"),
    ("sd_pitch_deg", "deg", "1-sigma of the pitch"),
    ("sd_heading_deg", "deg", "1-sigma of the heading"),
)
"""``forward.csv``, ``smoothed.csv``, ``truth.csv`` (sigmas 0 where none is known)."""

PARQUET_EXTRA = (("gps_week", "week", "the GPS week ``time`` counts from (int32)"),)

SBET = (
    ("time", "s", TOW),
    ("lat", "rad", "latitude"),
    ("lon", "rad", "longitude"),
    ("height", "m", "ellipsoidal height"),
    ("vx", "m/s", "velocity along the wander-azimuth x axis (vanpos: north)"),
    ("vy", "m/s", "velocity along y (vanpos: east)"),
    ("vz", "m/s", "velocity along z (down)"),
    ("roll", "rad", "roll"),
    ("pitch", "rad", "pitch"),
    ("platform_heading", "rad", "platform heading (vanpos: the true heading; wander angle 0)"),
    ("wander", "rad", "wander angle (vanpos: 0)"),
    ("ax", "m/s²", "body acceleration x: specific force with gravity removed, C_bn (f_n + g_n)"),
    ("ay", "m/s²", "body acceleration y"),
    ("az", "m/s²", "body acceleration z"),
    ("wx", "rad/s", "compensated body angular rate x (omega_ib_b, forward-right-down)"),
    ("wy", "rad/s", "body angular rate y"),
    ("wz", "rad/s", "body angular rate z"),
)
"""``*.sbet``: headerless records of 17 little-endian float64."""

SMRMSG = (
    ("time", "s", TOW),
    ("sd_north", "m", "position RMS north"),
    ("sd_east", "m", "position RMS east"),
    ("sd_down", "m", "position RMS down"),
    ("sd_vn", "m/s", "velocity RMS north"),
    ("sd_ve", "m/s", "velocity RMS east"),
    ("sd_vd", "m/s", "velocity RMS down"),
    ("sd_roll", "arc-minutes", "roll RMS"),
    ("sd_pitch", "arc-minutes", "pitch RMS"),
    ("sd_heading", "arc-minutes", "heading RMS"),
)
"""``*_smrmsg.out``: records of 10 little-endian float64."""

KFGINS_NAV = (
    ("week", "week", "GPS week"),
    ("time", "s", TOW),
    ("lat_deg", "deg", "latitude"),
    ("lon_deg", "deg", "longitude"),
    ("h_m", "m", "ellipsoidal height"),
    ("vn", "m/s", "velocity north"),
    ("ve", "m/s", "velocity east"),
    ("vd", "m/s", "velocity down"),
    ("roll_deg", "deg", "roll"),
    ("pitch_deg", "deg", "pitch"),
    ("yaw_deg", "deg", "heading"),
)
"""``smoothed.nav`` (KF-GINS navigation result): whitespace-separated, no header."""

EXTERIOR = (
    ("name", "", "image name"),
    ("gps_tow_s", "s", TOW + " of the exposure (the week in the header comment)"),
    ("lat_deg", "deg", "projection centre latitude"),
    ("lon_deg", "deg", "projection centre longitude"),
    ("h_m", "m", "projection centre ellipsoidal height"),
    ("x_m", "m", "projection centre in the mapping grid (EPSG code in the header comment)"),
    ("y_m", "m", "grid y"),
    ("z_m", "m", "ellipsoidal height"),
    ("omega_deg", "deg", "photogrammetric omega of the camera (x right, y down, z forward) in the grid"),
    ("phi_deg", "deg", "phi"),
    ("kappa_deg", "deg", "kappa"),
    ("yaw_deg", "deg", "yaw of the camera"),
    ("pitch_deg", "deg", "pitch"),
    ("roll_deg", "deg", "roll"),
    ("sd_x_m", "m", "1-sigma of the projection centre, grid x"),
    ("sd_y_m", "m", "grid y"),
    ("sd_z_m", "m", "z"),
    ("sd_east_axis_deg", "deg", "1-sigma of the camera attitude about the grid's east axis"),
    ("sd_north_axis_deg", "deg", "about the north axis"),
    ("sd_up_axis_deg", "deg", "about the up axis"),
)
"""``exterior.csv`` of ``vanpos georef`` (one per camera)."""

POINTS = (
    ("point", "", "point id"),
    ("x_m", "m", "grid x (EPSG code in the header comment)"),
    ("y_m", "m", "grid y"),
    ("z_m", "m", "ellipsoidal height"),
    ("sd_x_m", "m", "1-sigma x, from pixel noise and the exterior orientations' sigmas"),
    ("sd_y_m", "m", "1-sigma y"),
    ("sd_z_m", "m", "1-sigma z"),
    ("cov_xy", "m²", "covariance x-y"),
    ("cov_xz", "m²", "covariance x-z"),
    ("cov_yz", "m²", "covariance y-z"),
    ("images", "", "images the point was measured in"),
    ("rms_px", "px", "RMS image residual"),
)
"""``points.csv`` of ``vanpos georef`` / ``vanpos intersect``."""

OUTPUTS = {"trajectory": TRAJECTORY, "parquet-extra": PARQUET_EXTRA, "sbet": SBET, "smrmsg": SMRMSG,
           "kfgins-nav": KFGINS_NAV, "exterior": EXTERIOR, "points": POINTS}


def names(columns):
    """The column names of one of the tables above."""
    return tuple(c[0] for c in columns)
