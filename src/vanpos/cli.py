"""The ``vanpos`` command: thin glue over the library. A user's mistake prints one line, never a traceback."""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from vanpos.errors import VanposInputError


def _progress(message):
    print(f"[vanpos] {message}", file=sys.stderr, flush=True)


def cmd_simulate(args):
    """``vanpos simulate SCENARIO``: simulate a scenario and write its data set (IMU, GNSS, odometer, truth)."""
    from vanpos.sim import load_scenario, simulate, write_dataset

    scenario = load_scenario(args.scenario)
    _progress(f"simulating '{scenario.name}' (seed {args.seed})")
    start = time.perf_counter()
    ds = simulate(scenario, np.random.default_rng(args.seed), imu_rate_hz=args.imu_rate,
                  imu_grade=args.imu_grade, seed=args.seed)
    _progress(f"truth, IMU ({len(ds.imu)} samples at {ds.imu.rate_hz:.0f} Hz, grade {ds.imu_errors.grade.name}), "
              f"GNSS ({', '.join(f'{k}: {len(v)} epochs' for k, v in ds.gnss.items())}) "
              f"in {time.perf_counter() - start:.1f} s; writing files")
    out = write_dataset(ds, args.out)
    print(f"wrote {out}/: imu.csv, " + ", ".join(f"gnss_{k}.pos" for k in ds.gnss)
          + (", odometer.csv" if ds.odometer is not None else "")
          + "".join(f", camera_{n}_times.csv, camera_{n}_targets_uv.csv, camera_{n}_points_uv.csv" for n in ds.cameras)
          + (", targets.csv" if ds.targets else "") + (", roadside_truth.csv" if ds.roadside else "")
          + ", truth.csv, dataset.json")
    return 0


def _parse_init(text):
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 9:
        raise VanposInputError("expected 9 comma-separated numbers: lat_deg,lon_deg,h_m,vn_mps,ve_mps,vd_mps,"
                               f"roll_deg,pitch_deg,heading_deg; got {text!r}", field="--init")
    lla = np.array([np.radians(values[0]), np.radians(values[1]), values[2]])
    return lla, np.array(values[3:6]), np.radians(values[6:9])


def cmd_ins(args):
    """``vanpos ins IMU``: free-inertial mechanisation of an IMU file from a given start (a check of the strapdown)."""
    from vanpos.geodesy import lla_difference_ned
    from vanpos.ins import mechanize
    from vanpos.io.imu_csv import read_imu_csv
    from vanpos.io.trajectory_csv import write_trajectory_csv
    from vanpos.rotation import attitude_error

    truth = None
    if args.dataset is not None:
        from vanpos.sim import read_dataset

        data = read_dataset(args.dataset)
        imu, truth = data["imu"], data["truth"]
        default_out = Path(args.dataset) / "pure_ins.csv"
    elif args.imu is not None:
        imu = read_imu_csv(args.imu)
        default_out = Path("pure_ins.csv")
    else:
        raise VanposInputError("give a simulated data set folder, or --imu FILE with --init", field="DATASET")
    if args.init is not None:
        lla0, v0, rph0 = _parse_init(args.init)
    elif truth is not None:
        lla0, v0, rph0 = truth.lla[0], truth.v_n[0], truth.rph[0]
    else:
        raise VanposInputError("the initial state is needed: --init lat_deg,lon_deg,h_m,vn,ve,vd,roll,pitch,heading",
                               field="--init")
    _progress(f"pure INS over {len(imu)} samples ({imu.time[-1] - imu.time[0]:.0f} s)")
    start = time.perf_counter()
    nav = mechanize(imu, lla0, v0, rph0)
    _progress(f"integrated in {time.perf_counter() - start:.2f} s")
    out = Path(args.out) if args.out else default_out
    write_trajectory_csv(out, nav)
    print(f"wrote {out}")
    if truth is not None and np.array_equal(truth.time, nav.time):
        pos = lla_difference_ned(nav.lla, truth.lla)
        att = np.degrees(attitude_error(nav.rph, truth.rph))
        print(f"error against truth at the end: horizontal {np.hypot(*pos[-1, :2]):.3f} m, down {pos[-1, 2]:.3f} m, "
              f"roll {att[-1, 0]:.3f} deg, pitch {att[-1, 1]:.3f} deg, heading {att[-1, 2]:.3f} deg")
        print(f"largest: horizontal {np.hypot(pos[:, 0], pos[:, 1]).max():.3f} m, attitude "
              f"{np.abs(att).max(axis=0).round(3).tolist()} deg (roll, pitch, heading)")
    if args.plot:
        from vanpos.report.plots import plot_against_truth

        if truth is None:
            raise VanposInputError("--plot compares with the truth of a simulated data set", field="--plot")
        plot_against_truth(truth, {"pure INS": nav}, args.plot, title="pure INS against truth")
        print(f"wrote {args.plot}")
    return 0


def _note_first_compile():
    """Say so where this run compiles the loops first (:func:`vanpos.numba_cache.filled`): a minute without
    output looks like a hang."""
    from vanpos import numba_cache

    if not numba_cache.filled():
        _progress(numba_cache.FIRST_RUN_MESSAGE)


def cmd_demo(args):
    """``vanpos demo``: the paper's simulation end to end (:func:`vanpos.demo.run_demo`), its table printed."""
    from vanpos.demo import format_table, run_demo

    _note_first_compile()
    summary = run_demo(args.out, args.seed, progress=_progress, twin_antenna=args.twin_antenna)
    print(format_table(summary))
    print(f"wrote {args.out}/ (report.html, summary.json, trajectory CSVs, plots, the simulated data set) "
          f"in {summary['wall_time_s']:.1f} s")
    return 0


def cmd_process(args):
    """``vanpos process CONFIG``: a drive's project file to trajectories, log and report; prints the scores."""
    from vanpos.process import process_file

    _note_first_compile()
    log = process_file(args.config, args.out, args.outages, args.outage_file, progress=_progress)
    for label, e in log.evaluation.scores():
        line = f"{label}: RMS {e.rms_not_withheld_m:.3f} m from the GNSS fixes not withheld" \
            if e.rms_not_withheld_m is not None else f"{label}:"
        if e.mean_of_max_m is not None:
            line += (f"; outages: mean of max {e.mean_of_max_m:.3f} m, worst {e.worst['max_m']:.3f} m "
                     f"({e.worst['start']:.3f}:{e.worst['end']:.3f})")
        print(line)
    if log.time_offset is not None:
        _, est = log.time_offset.best
        line = f"IMU time offset: {est.offset_s * 1e3:.1f} ms (sigma {est.sd_s * 1e3:.1f} ms)"
        if est.drift_ppm is not None:
            line += (f" at the start, drifting {est.drift_ppm:.0f} ppm (sigma {est.drift_sd_ppm:.0f}): "
                     f"{est.at_end_s * 1e3:.1f} ms at the end")
        print(line)
    alignment = log.alignment or {}
    hypotheses = alignment.get("hypotheses")
    if alignment.get("heading_source") and not hypotheses:
        sd = (alignment.get("sd_deg") or {}).get("heading")
        print(f"start heading: {alignment['heading_source']}" + (f", sigma {sd:.1f} deg" if sd is not None else ""))
    if hypotheses:
        scores = ", ".join(f"{h['label']} {h['score']:.0f}" for h in hypotheses)
        chosen = next(h["label"] for h in hypotheses if h["chosen"])
        print(f"moving start: {chosen} (summed NIS over {hypotheses[0]['span_s']:.0f} s: {scores}"
              f"{'; AMBIGUOUS' if alignment.get('ambiguous') else ''})")
    for name, m in log.measurements.items():
        extra = "".join(f", {m[k]} {k}" for k in ("reset", "realign") if m.get(k))
        print(f"  {name}: {m['used']} used, {m['rejected']} rejected, {m['forced']} forced{extra}")
    for period in log.doubtful:
        where = f", {period.source}" if period.source else ""
        print(f"  {'SEVERE ' if period.severe else ''}doubtful {period.start_tow_s:.1f}-{period.end_tow_s:.1f} s of week "
              f"({period.kind}{where}): {period.message}")
    if log.trustworthy is not None:
        print("verdict: trustworthy (no severe doubt, innovations consistent with the sigmas)" if log.trustworthy
              else "verdict: NOT TRUSTWORTHY until checked: " + "; ".join(log.reasons))
    names = [o["file"] for o in log.outputs] + ["log.json"]
    print(f"wrote {log.outputs_dir}/: {', '.join(names)} in {log.wall_time_s['total']:.1f} s")
    return 0


def cmd_init(args):
    """``vanpos init IMU GNSS...``: a project file written from the files (:func:`vanpos.init.write_init`)."""
    from vanpos.init import write_init

    notes, check = write_init(args.imu, args.gnss, args.out, args.odometer, args.force, progress=_progress)
    for note in notes:
        print(f"  guessed: {note}")
    for item in check:
        print(f"  CHECK: {item}")
    print(f"wrote {args.out}; run: vanpos process {args.out}")
    return 0


def cmd_georef(args):
    """``vanpos georef CONFIG`` (and ``intersect``): exterior orientations, point clouds and exports."""
    from vanpos.georef.run import run_georef

    summary = run_georef(args.config, args.out, progress=_progress, only_points=args.command == "intersect",
                         catalogue=getattr(args, "catalogue", None))
    print(f"grid EPSG:{summary['grid_epsg']}; wrote {', '.join(summary['outputs'])}")
    return 0


def _gps_time_arg(text, field):
    """GPS time from ``WEEK:SECONDS`` (seconds of week), as every vanpos output writes it."""
    from vanpos.timescale import gps_seconds

    week, _, tow = text.partition(":")
    try:
        return gps_seconds(int(week), float(tow))
    except ValueError:
        raise VanposInputError(f"expected WEEK:SECONDS_OF_WEEK (e.g. 1170:259300.5), got {text!r}",
                               field=field) from None


def cmd_query(args):
    """``vanpos query CATALOGUE``: the images near a point between two times (CSV on stdout), or the drives."""
    import csv

    from vanpos.catalogue import DRIVE_FIELDS, open_catalogue

    writer = csv.writer(sys.stdout, lineterminator="\n")
    if not 0.0 < args.radius < float("inf"):  # checked before the catalogue is opened
        raise VanposInputError(f"expected a radius above 0 m, got {args.radius:g}", field="--radius")
    with open_catalogue(args.catalogue, create=False) as cat:
        if args.drives:
            writer.writerow(DRIVE_FIELDS)
            for d in cat.drives():
                writer.writerow([d[f] for f in DRIVE_FIELDS])
            return 0
        if args.near is None:
            raise VanposInputError("expected --near LAT,LON (or --drives)", field="--near")
        try:
            lat, lon = (float(v) for v in args.near.split(","))
        except ValueError:
            raise VanposInputError(f"expected LAT,LON in degrees, got {args.near!r}", field="--near") from None
        start = None if args.start is None else _gps_time_arg(args.start, "--from")
        end = None if args.end is None else _gps_time_arg(args.end, "--to")
        hits = cat.images_near(lat, lon, args.radius, start, end)
        writer.writerow(("drive", "camera", "name", "gps_week", "gps_tow_s", "distance_m"))
        for h in hits:
            writer.writerow((h.drive, h.camera, h.name, h.gps_week, f"{h.gps_tow_s:.6f}", f"{h.distance_m:.3f}"))
    _progress(f"{len(hits)} image(s) within {args.radius:g} m")
    return 0


def cmd_batch(args):
    """``vanpos batch PROJECTS... --out DIR``: every drive on Dask (:func:`vanpos.batch.run_batch`); exit 1
    when a drive failed."""
    from vanpos.batch import run_batch

    rows = run_batch(args.projects, args.out, workers=args.workers, scheduler=args.scheduler,
                     catalogue=args.catalogue, force=args.force, progress=_progress)
    failed = [r for r in rows if r["status"] == "failed"]
    for r in failed:
        print(f"  FAILED {r['drive']}: {r['error']}")
    done = sum(r["status"] == "done" for r in rows)
    skipped = sum(r["status"] == "skipped" for r in rows)
    print(f"{len(rows)} drive(s): {done} processed, {skipped} up to date, {len(failed)} failed; wrote "
          f"{args.out}/ (batch.csv, batch.gpkg, report.html and a folder per drive)")
    return 1 if failed else 0


def cmd_montecarlo(args):
    """``vanpos montecarlo SCENARIO --runs N``: the NEES over N seeds (:func:`vanpos.montecarlo.run_montecarlo`)."""
    from vanpos.montecarlo import format_summary, run_montecarlo

    stats = run_montecarlo(args.scenario, args.runs, args.out, workers=args.workers, scheduler=args.scheduler,
                           seed=args.seed, imu_grade=args.imu_grade, progress=_progress)
    print(format_summary(stats))
    print(f"wrote {args.out}/ (montecarlo.json, nees.csv, report.html, nees.png) in {stats['wall_time_s']:.1f} s")
    return 0


def cmd_calibrate(args):
    """``vanpos calibrate CONFIG``: a camera's boresight and lever arm from surveyed targets."""
    from vanpos.georef.run import run_calibrate

    r = run_calibrate(args.config, args.out, progress=_progress)
    print(f"{r['camera']}: {r['images']} images, sigma0 {r['sigma0']:.2f}, worst image RMS "
          f"{max(r['rms_px_per_image'].values()):.2f} px")
    print("paste into the [[camera]] table:")
    print("lever_arm_m = [" + ", ".join(f"{x:.4f}" for x in r["lever_arm_m"]) + "]")
    print("sd_lever_arm_m = [" + ", ".join(f"{x:.4f}" for x in r["sd_lever_arm_m"]) + "]")
    print("boresight_rph_deg = [" + ", ".join(f"{x:.5f}" for x in r["boresight_rph_deg"]) + "]")
    print(f"sd_boresight_deg = {max(r['sd_boresight_deg']):.5f}")
    return 0


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def build_parser():
    """The ``vanpos`` argument parser with every subcommand."""
    from vanpos.grades import PRESETS

    parser = argparse.ArgumentParser(
        prog="vanpos", description="vanpos: a mobile-mapping van's trajectory from IMU, GNSS and odometer records, "
        "with honest sigmas, and the exterior orientation of its images. The conventions (frames, units, time) and "
        "every file format are in the docs folder; 'vanpos COMMAND --help' tells each command's options.")
    parser.add_argument("--version", action="version", version=f"vanpos {__import__('vanpos').__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="the paper's experiment on built-in simulated data (no input files)")
    p.add_argument("--out", default="vanpos-demo", help="output folder (default ./vanpos-demo)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--twin-antenna", choices=("alignment", "always"), default="alignment",
                   help="use the antenna baseline in the alignment only, as the paper (default), or "
                        "throughout for the 21-state filter")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("init", help="inspect a drive's files and write a project file that runs as it is")
    p.add_argument("imu", help="the IMU file (a CSV with a header, our IMU CSV or KF-GINS increments)")
    p.add_argument("gnss", nargs="+", help="the GNSS solution(s): RTKLIB .pos or NMEA, the primary antenna first")
    p.add_argument("--odometer", help="an odometer CSV (gps_week, gps_tow_s, distance_m)")
    p.add_argument("--out", default="vanpos.toml", help="the project file to write (default ./vanpos.toml)")
    p.add_argument("--force", action="store_true", help="replace the project file if it exists")
    p.set_defaults(func=cmd_init)

    p = sub.add_parser("process", help="process a drive described by a project file (TOML)")
    p.add_argument("config", help="the project file, e.g. examples/drive_0708.toml")
    p.add_argument("--out", help="output folder (default: the project's output.dir)")
    p.add_argument("--outages", help="withhold GNSS in these windows: START:END[,START:END...] (GPS seconds of week)")
    p.add_argument("--outage-file", help="a file of outage windows, one START:END per line")
    p.set_defaults(func=cmd_process)

    for name, help_text in (("georef", "exterior orientation of every image, exports, catalogue, object points, LAS"),
                            ("intersect", "object points from image measurements (the project's georef.points)")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("config", help="the project file with [georef] and [[camera]] / [[scanner]] tables")
        p.add_argument("--out", help="output folder (default: georef.out)")
        if name == "georef":
            p.add_argument("--catalogue", help="append the images and the track to this catalogue (a .gpkg file or "
                                               "a postgresql:// URL; default: georef.catalogue)")
        p.set_defaults(func=cmd_georef)
    p = sub.add_parser("batch", help="process many drives on Dask (a local cluster or a scheduler)")
    p.add_argument("projects", nargs="+", help="project files, folders of them, or globs")
    p.add_argument("--out", required=True, help="output folder: one folder per drive, batch.csv, batch.gpkg, report")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--catalogue", help="append every drive's track and images to this catalogue (.gpkg or "
                                       "postgresql:// URL)")
    p.add_argument("--force", action="store_true", help="rerun drives whose outputs are up to date")
    p.set_defaults(func=cmd_batch)
    p = sub.add_parser("montecarlo", help="N seeds of a scenario through the whole chain: the NEES against its band")
    p.add_argument("scenario", help="a built-in scenario (4s-van, mapping-van, short-van) or a scenario file")
    p.add_argument("--runs", type=int, default=50, help="number of seeds (default 50)")
    p.add_argument("--out", default="vanpos-montecarlo", help="output folder (default ./vanpos-montecarlo)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--imu-grade", choices=list(PRESETS), default=None, help="IMU grade preset, overriding the scenario's")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler instead")
    p.set_defaults(func=cmd_montecarlo)
    p = sub.add_parser("query", help="the images of a catalogue near a point between two times (CSV)")
    p.add_argument("catalogue", help="a catalogue: .gpkg file or postgresql:// URL")
    p.add_argument("--near", help="LAT,LON [deg] of the point")
    p.add_argument("--radius", type=float, default=50.0, help="horizontal radius [m] (default 50)")
    p.add_argument("--from", dest="start", help="from GPS time WEEK:SECONDS_OF_WEEK")
    p.add_argument("--to", dest="end", help="to GPS time WEEK:SECONDS_OF_WEEK")
    p.add_argument("--drives", action="store_true", help="list the drives instead")
    p.set_defaults(func=cmd_query)
    p = sub.add_parser("calibrate", help="boresight and lever arm of a camera from surveyed targets")
    p.add_argument("config", help="the project file with [georef], [[camera]] and [calibration] tables")
    p.add_argument("--out", help="output folder (default: georef.out)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("simulate", help="simulate a scenario and write its data set as files")
    p.add_argument("scenario", help="a built-in scenario (4s-van) or a scenario TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--imu-rate", type=_positive_float, default=None, help="IMU rate [Hz], overriding the scenario's")
    p.add_argument("--imu-grade", choices=list(PRESETS), default=None, help="IMU grade preset, overriding the scenario's")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("ins", help="pure inertial navigation from a known initial state")
    p.add_argument("dataset", nargs="?", help="a folder written by 'vanpos simulate' (initial state from its truth)")
    p.add_argument("--imu", help="an IMU CSV instead of a data set")
    p.add_argument("--init", help="initial state lat_deg,lon_deg,h_m,vn_mps,ve_mps,vd_mps,roll_deg,pitch_deg,heading_deg")
    p.add_argument("--out", help="trajectory CSV to write (default DATASET/pure_ins.csv)")
    p.add_argument("--plot", help="PNG of the track and attitude error against truth")
    p.set_defaults(func=cmd_ins)
    return parser


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwinds like Ctrl-C, so no half-written output is left."""


def _terminate(signum, frame):
    raise Terminated(signum)


def main(argv=None):
    """Run the command line; a user's mistake (:class:`VanposInputError`) is one line on stderr and exit 2.
    SIGTERM and SIGHUP unwind as Ctrl-C does (exit 143 / 129): the output folder keeps its previous set."""
    import signal

    args = build_parser().parse_args(argv)
    if args.command != "process":  # a run decides for itself, once it knows its length
        from vanpos.process import return_freed_memory

        return_freed_memory()
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, _terminate)
    try:
        return args.func(args)
    except VanposInputError as exc:
        print(f"vanpos {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output folder that cannot be made or written, a file that vanished
        where = f" '{exc.filename}'" if exc.filename else ""
        print(f"vanpos {args.command}: error: cannot use{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vanpos: interrupted; the output folder is as it was", file=sys.stderr)
        return 130
    except Terminated as exc:
        print("vanpos: terminated; the output folder is as it was", file=sys.stderr)
        return 128 + int(exc.args[0])


def run():
    """The ``vanpos`` command: :func:`main`; where numba served compiled calls the ahead-of-time module lacks, a
    build of it started in the background (:func:`vanpos.aot.request_build`); then an exit without the
    interpreter's teardown (freeing a run's arrays and compiled code one by one costs ~0.3 s, and every output
    is already complete and closed by then: the output set committed, the writers joined, the Dask client
    closed). An exception :func:`main` did not turn into an exit code unwinds as usual, with its traceback."""
    import os

    code = main()
    from vanpos import aot

    if aot.request_build():
        _progress(aot.BUILD_MESSAGE)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    run()
