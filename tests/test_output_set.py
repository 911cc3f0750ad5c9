"""The output folder is a set: after a rerun with fewer products, a failure while writing, SIGTERM, SIGINT
or SIGKILL mid-write, the folder holds the previous complete set or the new one (its manifest's files,
checksums matching), and no staging folder or temporary file is left; writers die with their run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vanpos.errors import VanposInputError
from vanpos.io.outputset import OutputSet, file_entry
from vanpos import process as process_module
from vanpos.process import process_file
from vanpos.sim import parse_scenario, simulate, write_dataset

from .conftest import SHORT_VAN_SCENARIO
from .test_process import project_text

WEEK = 1170


def assert_complete_set(folder: Path, manifest="log.json"):
    """``folder`` holds exactly its manifest's files with their sizes and checksums, and nothing is
    staged beside it; returns the manifest."""
    listed = json.loads((folder / manifest).read_text())["outputs"]
    present = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())
    assert present == sorted([o["file"] for o in listed] + [manifest])
    for entry in listed:
        assert file_entry(folder, entry["file"]) == entry, entry["file"]
    assert not [p.name for p in folder.parent.iterdir() if ".staging-" in p.name]
    return listed


# --- the set on its own (no filter) ---

def _write_set(target, names, text="new"):
    with OutputSet(target) as outputs:
        for name in names:
            outputs.path(name).write_text(f"{text} {name}")
        entries = outputs.entries(names)
        outputs.path("log.json").write_text(json.dumps({"outputs": entries}))
        outputs.commit()


def test_a_rerun_replaces_the_set_as_a_whole(tmp_path):
    target = tmp_path / "out"
    _write_set(target, ["a.csv", "b.sbet"], "old")
    _write_set(target, ["a.csv"])  # fewer products: b.sbet goes with the old set
    assert_complete_set(target)
    assert (target / "a.csv").read_text() == "new a.csv"


def test_a_failed_run_leaves_the_previous_set(tmp_path):
    target = tmp_path / "out"
    _write_set(target, ["a.csv", "b.sbet"], "old")
    with pytest.raises(RuntimeError):
        with OutputSet(target) as outputs:
            outputs.path("a.csv").write_text("half")
            raise RuntimeError("writer failed")
    assert (target / "a.csv").read_text() == "old a.csv"
    assert_complete_set(target)


def test_a_folder_with_the_users_files_is_refused_before_any_work(tmp_path):
    target = tmp_path / "mine"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    with pytest.raises(VanposInputError, match="did not write .*notes.txt"):
        OutputSet(target).open()
    (tmp_path / "file").write_text("x")
    with pytest.raises(VanposInputError, match="is a file, not a folder"):
        OutputSet(tmp_path / "file").open()
    assert (target / "notes.txt").read_text() == "mine" and not list(tmp_path.glob(".*staging*"))


def test_kept_files_survive_and_a_dead_runs_staging_is_removed(tmp_path):
    target = tmp_path / "georef"
    target.mkdir()
    (target / "calibration_front.json").write_text("{}")  # written by `vanpos calibrate`
    stale = tmp_path / ".georef.staging-999999999-abc"
    stale.mkdir()
    (stale / ".x.part").write_text("left by kill -9")
    with OutputSet(target, "georef.json", keep=("calibration_*.json",)) as outputs:
        outputs.path("exterior.csv").write_text("eo")
        outputs.path("georef.json").write_text(json.dumps({"outputs": outputs.entries(["exterior.csv"])}))
        outputs.commit()
    assert (target / "calibration_front.json").is_file() and (target / "exterior.csv").is_file()
    assert not stale.exists()


def test_the_set_gets_the_umasks_modes(tmp_path):
    old = os.umask(0o027)
    try:
        _write_set(tmp_path / "out", ["a.csv"])
    finally:
        os.umask(old)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750


# --- vanpos process ---

@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    scenario = parse_scenario(SHORT_VAN_SCENARIO, path="short-van.toml")
    return write_dataset(simulate(scenario, np.random.default_rng(3), seed=3), tmp_path_factory.mktemp("sim"))


def _config(tmp_path, drive, extra=""):
    config = tmp_path / "sim.toml"
    config.write_text(project_text(drive, odometer=False).replace('dir = "out"', 'dir = "out"' + extra))
    return config


def test_process_rerun_with_fewer_products_and_a_failure_while_writing(drive, tmp_path, monkeypatch):
    config = _config(tmp_path, drive)
    process_file(config, progress=lambda m: None)
    first = assert_complete_set(tmp_path / "out")
    assert "smoothed.sbet" in [o["file"] for o in first]
    config.write_text(config.read_text().replace('dir = "out"', 'dir = "out"\nsbet = false\nreport = false'))
    process_file(config, progress=lambda m: None)
    second = assert_complete_set(tmp_path / "out")
    assert not {"smoothed.sbet", "report.html", "track.png"} & {o["file"] for o in second}

    import vanpos.io.track

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device", "track.kml")

    monkeypatch.setattr(vanpos.io.track, "write_kml", broken)
    with pytest.raises(OSError):
        process_file(config, progress=lambda m: None)
    assert assert_complete_set(tmp_path / "out") == second
    monkeypatch.undo()

    # the smoothed CSV is written in a thread beside the other files: its failure is the run's
    import vanpos.io.trajectory_csv

    def full(self, traj):
        raise OSError(28, "No space left on device", "smoothed.csv")

    monkeypatch.setattr(vanpos.io.trajectory_csv.TrajectoryCsvWriter, "write", full)
    with pytest.raises(OSError, match="No space left"):
        process_file(config, progress=lambda m: None)
    assert assert_complete_set(tmp_path / "out") == second


def test_a_forked_writer_on_a_full_disk_is_the_runs_oserror_naming_its_file(drive, tmp_path, monkeypatch):
    """The forward CSV is written in a forked process: its OSError (a full disk) comes back as itself, naming
    the file, so that the command line says 'cannot use <file>: No space left on device' (it was a RuntimeError,
    a traceback); the previous set stays."""
    import errno

    config = _config(tmp_path, drive)
    process_file(config, progress=lambda m: None)
    before = assert_complete_set(tmp_path / "out")

    def full(out, source, rate_hz=None):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "forward.csv"))

    monkeypatch.setattr(process_module, "write_forward_csv", full)
    with pytest.raises(OSError) as raised:
        process_file(config, progress=lambda m: None)
    assert raised.value.errno == errno.ENOSPC and raised.value.filename.endswith("forward.csv")
    assert assert_complete_set(tmp_path / "out") == before


def test_a_smoother_failing_beside_the_forward_writer_leaves_the_previous_set(drive, tmp_path, monkeypatch):
    """The forward CSV's writer is forked before the final smoother runs: a run that fails in the smoother
    stops that writer and keeps the previous set."""
    import vanpos.filter.integration

    config = _config(tmp_path, drive)
    process_file(config, progress=lambda m: None)
    before = assert_complete_set(tmp_path / "out")
    children = _children()
    started = []
    real = process_module._in_background

    def watched(outputs, fork, job, *args):
        started.append(job.__name__)
        return real(outputs, fork, job, *args)

    def broken(self):
        assert started == ["write_forward_csv"] and _children() - children  # the writer runs beside
        raise MemoryError("the backward pass ran out of memory")

    monkeypatch.setattr(process_module, "_in_background", watched)
    monkeypatch.setattr(vanpos.filter.integration.IntegrationResult, "smoothing", property(broken))
    with pytest.raises(MemoryError):
        process_file(config, progress=lambda m: None)
    assert assert_complete_set(tmp_path / "out") == before
    assert not _children() - children  # stopped and reaped


def _children():
    """The pids of this process's live children (Linux ``/proc``; zombies not counted)."""
    me, found = str(os.getpid()), set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, IndexError, ValueError):
            continue
        if ppid == me and state != "Z":
            found.add(int(stat.parent.name))
    return found


def test_a_long_runs_block_by_block_products_are_the_short_runs(drive, tmp_path, monkeypatch):
    """A run too long to hold its trajectories whole (:data:`vanpos.process.WHOLE_SAMPLES`, made small
    here) writes them block by block (blocks of 997 samples here), its forward CSV forked only with the
    report: the same files, byte for byte, as the run that holds them whole; so does a short run without the
    report, whose smoothed trajectory is made in blocks for its files."""
    import vanpos.filter.forward

    config = _config(tmp_path, drive)
    process_file(config, progress=lambda m: None)
    whole = {o["file"]: o["sha256"] for o in assert_complete_set(tmp_path / "out")}
    monkeypatch.setattr(process_module, "WHOLE_SAMPLES", 1000)
    monkeypatch.setattr(vanpos.filter.forward, "BLOCK_SAMPLES", 997)
    process_file(config, tmp_path / "blocks", progress=lambda m: None)
    blocks = {o["file"]: o["sha256"] for o in assert_complete_set(tmp_path / "blocks")}
    assert blocks == whole and "forward.csv" in whole
    # without the report a short run's smoothed trajectory is not made whole either: made for its files in
    # blocks (write_block_samples), each formatted for the CSV while the next is made
    monkeypatch.undo()
    config.write_text(config.read_text().replace('dir = "out"', 'dir = "out"\nreport = false'))
    log = process_file(config, tmp_path / "no_report", progress=lambda m: None)
    assert process_module.write_block_samples(log.inputs["imu"]["samples"]) < log.inputs["imu"]["samples"]
    no_report = {o["file"]: o["sha256"] for o in assert_complete_set(tmp_path / "no_report")}
    assert no_report == {f: h for f, h in whole.items() if f in no_report} and "smoothed.csv" in no_report


def _children_of_run(marker):
    """Processes whose command line names ``marker`` (a forked writer carries its parent's)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if marker.encode() in cmd:
                found.append(int(entry))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc as on Linux")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_a_signal_mid_write_leaves_the_previous_set(drive, tmp_path, sig):
    config = _config(tmp_path, drive)
    out = tmp_path / "out"
    process_file(config, progress=lambda m: None)
    before = assert_complete_set(out)
    # as from a terminal: SIGINT at its default (a process started with it ignored, as by a background
    # shell job or an earlier test's library, keeps ignoring it, and Python then installs no Ctrl-C)
    proc = subprocess.Popen([sys.executable, "-m", "vanpos.cli", "process", str(config)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        staged = [p for s in tmp_path.glob(".out.staging-*") for p in s.iterdir()]
        if staged:  # the writers have begun
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before it wrote: " + proc.stderr.read()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGKILL:
        # no handler runs: the writers die with their parent, the next run removes the staging folder
        time.sleep(0.5)
        assert not _children_of_run(str(config))
        assert list(tmp_path.glob(".out.staging-*"))
        assert [o["file"] for o in before] == [o["file"] for o in json.loads((out / "log.json").read_text())["outputs"]]
        process_file(config, progress=lambda m: None)
    else:
        assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
        assert "the output folder is as it was" in err and "Traceback" not in err
        assert assert_complete_set(out) == before
        assert not _children_of_run(str(config))
    assert_complete_set(out)


def test_output_rate(drive, tmp_path):
    """``[output] rate_hz``: the trajectory files at that rate (samples of the full-rate run, on the ticks of
    GPS time), the scores from every sample; beyond the IMU rate an error before any work."""
    from vanpos.io.sbet import read_sbet
    from vanpos.io.trajectory_csv import read_trajectory_csv

    full = process_file(_config(tmp_path, drive), progress=lambda m: None)
    everything = read_trajectory_csv(tmp_path / "out" / "smoothed.csv", WEEK)
    config = _config(tmp_path, drive, "\nrate_hz = 10.0")
    config.rename(tmp_path / "ten.toml")
    ten = tmp_path / "ten.toml"
    ten.write_text(ten.read_text().replace('dir = "out"', 'dir = "out10"'))
    log = process_file(ten, progress=lambda m: None)
    smoothed = read_trajectory_csv(tmp_path / "out10" / "smoothed.csv", WEEK)
    assert abs(len(smoothed) - (everything.time[-1] - everything.time[0]) * 10) <= 2
    np.testing.assert_allclose(np.diff(smoothed.time), 0.1, atol=0.021)  # the 50 Hz samples nearest the ticks
    k = np.searchsorted(everything.time, smoothed.time)
    np.testing.assert_array_equal(everything.lla[k], smoothed.lla)  # samples of the same run, not interpolated
    assert len(read_sbet(tmp_path / "out10" / "smoothed.sbet", WEEK)) == len(smoothed)
    assert log.evaluation.smoothed.rms_not_withheld_m == full.evaluation.smoothed.rms_not_withheld_m
    ten.write_text(ten.read_text().replace("rate_hz = 10.0", "rate_hz = 500.0").replace('"out10"', '"out500"'))
    with pytest.raises(VanposInputError, match="at most the IMU rate") as info:
        process_file(ten, progress=lambda m: None)
    assert info.value.field == "output.rate_hz" and not (tmp_path / "out500").exists()


def test_a_forked_job_hands_over_its_value_its_error_or_its_death_and_is_stopped_with_the_run(tmp_path):
    """``process._forked`` (``os.fork`` and a pipe, without ``multiprocessing``): the job's value, its exception
    as text, a value that does not pickle, a child that died (its exit code); a child still running when the run
    is abandoned is killed and reaped."""
    import threading

    from vanpos.io.outputset import OutputSet

    def dies():
        os._exit(3)

    with OutputSet(tmp_path / "a") as outputs:
        assert process_module._forked(outputs, lambda x: x * 2, np.arange(3))()[1].tolist() == [0, 2, 4]
        assert process_module._forked(outputs, lambda: 1 / 0)() == (False, "ZeroDivisionError: division by zero")
        ok, why = process_module._forked(outputs, lambda: threading.Lock())()
        assert not ok and why.startswith("the result could not be handed over")
        assert process_module._forked(outputs, dies)() == (False, "the process ended with code 3")
    children = _children()
    with pytest.raises(RuntimeError):
        with OutputSet(tmp_path / "b") as outputs:
            process_module._forked(outputs, time.sleep, 60)
            assert len(_children() - children) == 1
            raise RuntimeError("the run fails")
    assert not _children() - children
    code = ("import sys, vanpos.process as p\nfrom vanpos.io.outputset import OutputSet\n"
            f"with OutputSet({str(tmp_path / 'c')!r}) as o:\n    print(p._forked(o, sum, [1, 2])())\n"
            "print('multiprocessing' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.split("\n")[:2] == ["(True, 3)", "False"], out.stdout + out.stderr
