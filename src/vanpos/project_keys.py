"""What each project-file key means: the one place its explanation is written.

Types, defaults, allowed values and bounds are not written here: :mod:`vanpos.docgen` takes them from
the loaders themselves (what :func:`vanpos.project.load_project` and
:func:`vanpos.georef.project.load_georef` ask of each key) and writes the tables of
``docs/project-file.md`` and ``docs/georef.md``. An entry may give ``default`` where the loader's is
computed from the file (its name, say) and ``kind`` where a key is read without a typed getter.
``tests/test_docs.py`` fails when a key the loaders accept has no entry here, or an entry names a key
they do not accept.
"""


def _d(text, **extra):
    return {"text": text, **extra}


_TIME_KEYS = "as for the IMU table"

KEY_DOCS = {
    # [project]
    "project.name": _d("used in the report and the tracks", default="the file's stem"),
    # [imu]
    "imu.file": _d("the IMU record"),
    "imu.format": _d("`table` (any CSV or whitespace table, declared by the keys below), `vanpos` (our IMU CSV: "
                     "body-frame increments), `kfgins` (KF-GINS increments, seconds of week)"),
    "imu.columns": _d("with `table`: `{ time, gx, gy, gz, ax, ay, az }` (and optionally `week`) mapped to header "
                      "names, or to 0-based column numbers with `header = false`", default="required for `table`"),
    "imu.header": _d("whether the first row names the columns"),
    "imu.delimiter": _d("the column separator"),
    "imu.gps_week": _d("the week when the time column is seconds of week and has no week column; required for "
                       "`kfgins`"),
    "imu.time_unit": _d("unit of the time column"),
    "imu.time_tag": _d("an RTKLIB demo5 time-tag file (`<log>.tag`): its start is the GPS time of the first row, "
                       "the time column counts from there"),
    "imu.time_tag_scale": _d("stretch the time column to the tag's span (trust the logger's clock over the "
                             "sensor's counter)"),
    "imu.time_origin_s": _d("added to the time column (in seconds, after the unit): the time of a counter's zero, "
                            "for stamps counted since power-up"),
    "imu.time_reference": _d("`gps_week_seconds`, `gps_seconds` (since 1980-01-06), `unix_gpst` (Unix seconds "
                             "counted in GPST), `unix_utc`, `device` (the logger's clock, mapped to GPS time by a "
                             "GNSS table that stamps its rows with it: `gnss.columns.device_time`)"),
    "imu.gyro_unit": _d("rates `deg/s`, `rad/s`; increments `deg`, `rad`"),
    "imu.accel_unit": _d("rates `g`, `m/s^2`; increments `m/s`"),
    "imu.g_mps2": _d("the g of the accelerometer's unit"),
    "imu.sensor_to_body_rph_deg": _d("`[roll, pitch, yaw]` or a list of them applied in order: "
                                     "`v_b = R_n … R_1 v_sensor`, `R = Rz(yaw) Ry(pitch) Rx(roll)`; body = the "
                                     "vehicle's forward-right-down", kind="one or more [roll, pitch, yaw]"),
    "imu.time_offset_s": _d("the IMU stamps run late by this: it is taken off them (at most 10 s)"),
    "imu.estimate_time_offset": _d("estimate the rest (the `dt` state)"),
    "imu.time_offset_sd_s": _d("its prior sigma [s]"),
    "imu.estimate_time_drift": _d("also estimate a drift of the offset (the `dtr` state: an IMU clock at the "
                                  "wrong rate), offset(t) = dt + dtr (t − t_start); needs "
                                  "`estimate_time_offset`"),
    "imu.time_drift_sd_ppm": _d("its prior sigma [ppm]"),
    "imu.noise": _d("the filter's IMU error model: below"),
    # [imu.noise]
    "imu.noise.preset": _d("a named grade (`docs/imu-grades.md`) instead of the figures below"),
    "imu.noise.arw_deg_per_sqrt_h": _d("angle random walk; one number or three (per body axis)",
                                       kind="a number or 3", default="required (without `preset`)"),
    "imu.noise.vrw_mps_per_sqrt_h": _d("velocity random walk; one number or three", kind="a number or 3",
                                       default="required (without `preset`)"),
    "imu.noise.gyro_bias_deg_per_h": _d("gyro turn-on bias (initial sigma)", default="required (without `preset`)"),
    "imu.noise.accel_bias_mg": _d("accelerometer turn-on bias (initial sigma)", default="required (without `preset`)"),
    "imu.noise.gyro_bias_instability_deg_per_h": _d("gyro bias drift, as the random walk `2 sigma^2 / tau`",
                                                    default="`0`"),
    "imu.noise.accel_bias_instability_ug": _d("accelerometer bias drift, likewise", default="`0`"),
    "imu.noise.bias_correlation_time_s": _d("the `tau` of the instabilities", default="`3600`"),
    "imu.noise.gyro_bias_walk_deg_per_h_per_sqrt_h": _d("the gyro drift given directly (overrides the "
                                                        "instability's)"),
    "imu.noise.accel_bias_walk_ug_per_sqrt_h": _d("the accelerometer drift given directly"),
    "imu.noise.gyro_scale_factor_ppm": _d("gyro scale-factor error (prior sigma)", default="`0`"),
    "imu.noise.accel_scale_factor_ppm": _d("accelerometer scale-factor error (prior sigma)", default="`0`"),
    "imu.noise.gyro_misalignment_mrad": _d("gyro axis misalignment (prior sigma), with `filter.misalignment`",
                                           default="`0`"),
    "imu.noise.accel_misalignment_mrad": _d("accelerometer axis misalignment, likewise", default="`0`"),
    # [[gnss]]
    "gnss.name": _d("the antenna's name in the log and report", default="`gnss1`, `gnss2`, …"),
    "gnss.file": _d("the solution file"),
    "gnss.format": _d("`rtklib` (`.pos`: llh or xyz, with or without velocity, GPST or UTC, calendar or week + "
                      "seconds), `nmea` (GGA / RMC / VTG / HDT / GST), `kfgins` (`time lat lon h sd_n sd_e sd_d`), "
                      "`table` (any CSV / TSV, declared by the keys below)"),
    "gnss.lever_arm_m": _d("IMU to the antenna phase centre, body axes [m]"),
    "gnss.velocity": _d("use the solution's velocity too (the stops are found from it either way)"),
    "gnss.date": _d("`\"yyyy-mm-dd\"` for an NMEA log without RMC"),
    "gnss.gps_week": _d("required for `kfgins`, and for a `table` in seconds of week without a week column"),
    "gnss.accept_quality": _d("RTKLIB Q flags kept (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP)"),
    "gnss.sd_scale": _d("multiplies the solution's sigmas"),
    "gnss.heading": _d("use NMEA HDT headings (a GNSS compass) as heading measurements"),
    "gnss.heading_sd_deg": _d("their sigma [deg]"),
    "gnss.heading_offset_deg": _d("taken off them: the compass baseline's angle from the body x axis"),
    "gnss.columns": _d("with `table`: `{ key = \"header name\" }` (or 0-based numbers with `header = false`): "
                       "`time`; `lat`, `lon` [deg], `height` [m, ellipsoidal] or `x`, `y`, `z` [ECEF m]; optional "
                       "`week`, `sd_n`, `sd_e` or `sd_h`, `sd_u` [m], `quality` (RTKLIB Q), `n_sat`, `hdop`, `vn`, "
                       "`ve`, `vd` or `vu` [m/s], or `speed` and `course` [deg from north], with `sd_vn`, `sd_ve`, `sd_vu` [m/s], "
                       "`device_time` (the "
                       "logger's own clock on the same rows: offset and drift are fitted on the pairs, reported in "
                       "`log.json` → `inputs.device_clock`, and map every IMU or odometer table declared with "
                       "`time_reference = \"device\"`)", default="required for `table`"),
    "gnss.header": _d("with `table`: whether the first row names the columns"),
    "gnss.delimiter": _d("with `table`: the column separator"),
    "gnss.time_unit": _d(f"with `table`: {_TIME_KEYS}"),
    "gnss.time_origin_s": _d(f"with `table`: {_TIME_KEYS}"),
    "gnss.time_reference": _d(f"with `table`: {_TIME_KEYS}"),
    "gnss.speed_unit": _d("with `table`: unit of the `speed` column"),
    "gnss.quality": _d("with `table`: the fix class (RTKLIB Q) of every row without a quality column"),
    "gnss.device_time_unit": _d("with `table`: unit of the `device_time` column"),
    # [odometer]
    "odometer.file": _d("the odometer record: with `vanpos`, `gps_week, gps_tow_s, distance_m` (distance over the "
                        "interval since the previous row)"),
    "odometer.format": _d("`vanpos`, or `table` (any CSV declared by the keys below)"),
    "odometer.lever_arm_m": _d("IMU to the wheel on the road, body axes [m]"),
    "odometer.sd_mps": _d("speed sigma [m/s]"),
    "odometer.scale_sd": _d("prior sigma of the scale-factor state `odo`"),
    "odometer.min_interval_s": _d("increments are summed over at least this"),
    "odometer.signed": _d("whether the wheel speed counts down when reversing (an encoder with a direction); "
                          "`false` for a speed without a sign (a CAN bus's); absent: signed where any value is "
                          "negative, else without a sign"),
    "odometer.columns": _d("with `table`: `time` and one of `distance` (increments [m]), `speed`, or the wheel "
                           "speeds `fl`, `fr`, `rl`, `rr` (a car's CAN bus); optional `week`; speeds are "
                           "integrated between rows by the trapezoid rule", default="required for `table`"),
    "odometer.wheels": _d("with wheel speeds: `rear` (their mean is the rear axle's middle — put `lever_arm_m` "
                          "there), `front`, `all`"),
    "odometer.speed_unit": _d("with `table`: unit of the speeds"),
    "odometer.gps_week": _d(f"with `table`: {_TIME_KEYS}"),
    "odometer.header": _d("with `table`: whether the first row names the columns"),
    "odometer.delimiter": _d("with `table`: the column separator"),
    "odometer.time_unit": _d(f"with `table`: {_TIME_KEYS}"),
    "odometer.time_origin_s": _d(f"with `table`: {_TIME_KEYS}"),
    "odometer.time_reference": _d(f"with `table`: {_TIME_KEYS}"),
    # [aiding]
    "aiding.zero_velocity": _d("`auto` (stops from the GNSS speed and body rate), `windows`, `off`"),
    "aiding.zero_velocity_windows": _d("`[[start, end], …]` GPS seconds of week, with `windows`"),
    "aiding.zero_velocity_sd_mps": _d("sigma of a zero-velocity measurement [m/s]"),
    "aiding.zero_rate": _d("zero angular rate in the same stops: the gyro's mean rate over each 0.1 s is the Earth "
                           "rate (sigma: the gyro's white noise, or the stop's scatter where larger), which holds the "
                           "gyro biases and the heading while parked"),
    "aiding.nonholonomic": _d("the non-holonomic constraint (no sideways or vertical slip)"),
    "aiding.nonholonomic_lever_arm_m": _d("IMU to the point that does not slide (rear axle on the road), body axes"),
    "aiding.nonholonomic_sd_mps": _d("lateral, vertical sigma [m/s]"),
    "aiding.vehicle_misalignment_sd_deg": _d("prior sigma of the vehicle frame's pitch and yaw from the IMU body "
                                             "frame (the `mv` state), estimated whenever the non-holonomic "
                                             "constraint or the odometer is on: an IMU mounted a few degrees off "
                                             "the car is helped by them, not bent (0: not estimated; the reported "
                                             "attitude is always the IMU body frame's)"),
    "aiding.twin_antenna": _d("the antenna baseline in the alignment only (the paper), or `always`"),
    "aiding.heading_deg": _d("a known initial heading instead of antennas or the course (parked, or at a "
                             "moving start, where it also settles forward against reversing)"),
    "aiding.heading_sd_deg": _d("its sigma (a moving start takes the course instead where it is above 30)"),
    # [filter]
    "filter.layout": _d("`full21`, or `paper19` (the paper's: vertical channel reset from GNSS)"),
    "filter.misalignment": _d("estimate the axis misalignments (`mg`, `ma`; sigmas from the noise model)"),
    "filter.gnss_error": _d("the correlated GNSS position error (Gauss–Markov state) when `gnss_error_sd_m` is not "
                            "given: `auto` takes 1.5 × the stated sigma of the best fix class, 30 s (formal sigmas of "
                            "carrier-phase solutions are 1.5–3 × optimistic because they ignore multipath's time "
                            "correlation; multipath decorrelates in 10–100 s), and every epoch's total error as "
                            "1.5 × its stated sigma; `off`: none (the stated covariance as white noise)"),
    "filter.gnss_error_sd_m": _d("a correlated GNSS position error declared by hand: N, E, D sigmas [m] (a list of "
                                 "three); the stated covariance is then the total"),
    "filter.gnss_error_tau_s": _d("its correlation time [s]"),
    "filter.adapt_gnss_sigmas": _d("scale the primary antenna's white position and velocity noise per fix class "
                                   "where the innovations show them too small (mean NIS per degree of freedom "
                                   "significantly above 1; never scaled down; reported in `log.json` → "
                                   "`gnss_model`)"),
    "filter.lever_arm_sd_m": _d("> 0: estimate the primary antenna's lever arm with this prior sigma [m]",
                                default="`0`"),
    "filter.gate_probability": _d("the chi-square gate (below 1)"),
    "filter.max_interval_s": _d("longest covariance step without a measurement [s]"),
    "filter.max_rejections": _d("consecutive rejections before one is forced in"),
    "filter.smoother": _d("run the RTS smoother"),
    # [output]
    "output.dir": _d("the output folder, relative to the project file", default="`<stem>-out`"),
    "output.forward_csv": _d("the forward trajectory `forward.csv`"),
    "output.smoothed_csv": _d("the final trajectory `smoothed.csv`"),
    "output.sbet": _d("the final trajectory as Applanix SBET and smrmsg"),
    "output.kml": _d("the track as KML"),
    "output.geojson": _d("the track as GeoJSON"),
    "output.kfgins_nav": _d("the final trajectory as a KF-GINS navigation file too"),
    "output.report": _d("`report.html`: one self-contained page with interactive plots"),
    "output.png": _d("PNG copies of the report's plots (matplotlib)"),
    "output.track_interval_s": _d("vertex spacing of the KML / GeoJSON tracks [s]"),
    "output.rate_hz": _d("rate of `forward.csv`, `smoothed.csv`, the SBET / smrmsg and the KF-GINS nav file: the "
                         "sample at or first after each tick of a `rate_hz` grid of GPS time (no interpolation); at "
                         "most the IMU rate. The scores and the report use every sample", default="the IMU rate"),
    "output.parquet": _d("the final trajectory as `smoothed.parquet` too (needs `pip install 'vanpos[parquet]'`: "
                         "pyarrow)"),
    # [evaluation]
    "evaluation.outages": _d("GPS seconds of week in which GNSS is withheld (all antennas and headings) and the "
                             "coast is scored; windows may not overlap"),
    "evaluation.outage_file": _d("one `START:END` (or `START END`) per line, `#` comments"),
    # [georef]
    "georef.trajectory": _d(".csv (vanpos), .sbet (Applanix, sigmas from `<stem>_smrmsg.out` beside it), .nav "
                            "(KF-GINS); required in a file without `[imu]`", default="`<output.dir>/smoothed.csv`"),
    "georef.trajectory_sigmas": _d("an SBET's smrmsg elsewhere"),
    "georef.crs_epsg": _d("the mapping grid", default="the UTM zone of the trajectory"),
    "georef.out": _d("the output folder, relative to the project file"),
    "georef.exports": _d("any of `metashape`, `pix4d`, `odm`, `colmap`, `csv`, `gpkg`"),
    "georef.pixel_sd_px": _d("pixel noise of the image measurements"),
    "georef.catalogue": _d("the fleet catalogue the images and the drive's track are appended to (the drive's "
                           "rows replaced): a `.gpkg` path (relative to the project file) or a `postgresql://` URL "
                           "(`docs/fleet.md`)"),
    "georef.points": _d("image measurements of object points (`image,point,u_px,v_px`) → `points.csv`"),
    # [[camera]]
    "camera.name": _d("the camera's name (its output folder)", default="`camera1`, `camera2`, …"),
    "camera.exposures": _d("`image,gps_week,gps_tow_s` per exposure"),
    "camera.fx_px": _d("focal length x, OpenCV model [px]"),
    "camera.fy_px": _d("focal length y [px]"),
    "camera.cx_px": _d("principal point x [px]"),
    "camera.cy_px": _d("principal point y [px]"),
    "camera.width_px": _d("image width [px]"),
    "camera.height_px": _d("image height [px]"),
    "camera.k1": _d("radial distortion (OpenCV)", default="`0`"),
    "camera.k2": _d("radial distortion", default="`0`"),
    "camera.p1": _d("tangential distortion", default="`0`"),
    "camera.p2": _d("tangential distortion", default="`0`"),
    "camera.k3": _d("radial distortion", default="`0`"),
    "camera.axes": _d("the nominal camera axes in the body frame (`docs/georef.md`)"),
    "camera.lever_arm_m": _d("IMU to the projection centre, body axes [m]"),
    "camera.boresight_rph_deg": _d("the boresight rotation on the nominal axes [deg]"),
    "camera.sd_lever_arm_m": _d("its sigma (from `vanpos calibrate`) [m]"),
    "camera.sd_boresight_deg": _d("the boresight's sigma [deg]", default="`0`"),
    # [[scanner]]
    "scanner.name": _d("the scanner's name (its LAS file)", default="`scanner1`, `scanner2`, …"),
    "scanner.points": _d("`gps_week,gps_tow_s,x_m,y_m,z_m[,intensity]` in the scanner frame"),
    "scanner.axes": _d("the scanner's nominal axes: the body axes"),
    "scanner.lever_arm_m": _d("IMU to the scanner origin, body axes [m]"),
    "scanner.boresight_rph_deg": _d("scanner axes = body axes rotated by this [deg]"),
    "scanner.sd_lever_arm_m": _d("its sigma [m]"),
    "scanner.sd_boresight_deg": _d("the boresight's sigma [deg]", default="`0`"),
    # [calibration]
    "calibration.camera": _d("the camera `vanpos calibrate` calibrates", default="the first camera"),
    "calibration.targets": _d("`id,lat_deg,lon_deg,h_m` (WGS-84, ellipsoidal)"),
    "calibration.measurements": _d("`image,point,u_px,v_px`"),
}
