"""The compiled functions ahead of time (vanpos.aot, vanpos.numba_cache.Compiled): a value's argument key is
what numba's type of it depends on; a call the module does not hold goes to numba and is asked for; and a run
served by the module, built the way a run asks for it, writes every file byte for byte as numba's run does,
without numba in the process."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vanpos import aot, numba_cache
from vanpos.numba_cache import Compiled, argument_key

from .test_process import make_sim_drive, project_text

DTYPES = [np.float64, np.float32, np.int64, np.int32, np.uint8, np.bool_]


@st.composite
def values(draw, depth=0):
    kind = draw(st.sampled_from(["array", "float", "int", "bool", "none", "np_scalar"] + (["tuple"] if depth < 2 else [])))
    if kind == "array":
        shape = tuple(draw(st.lists(st.integers(0, 4), min_size=1, max_size=3)))
        a = np.zeros(shape, draw(st.sampled_from(DTYPES)))
        view = draw(st.sampled_from(["c", "f", "strided", "transposed"]))
        if view == "f":
            a = np.asfortranarray(a)
        elif view == "strided" and a.shape[0] > 1:
            a = a[::2]
        elif view == "transposed":
            a = a.T
        if draw(st.booleans()):
            a.flags.writeable = False
        return a
    if kind == "float":
        return draw(st.floats())
    if kind == "int":
        return draw(st.integers(-2**63, 2**63 - 1))
    if kind == "bool":
        return draw(st.booleans())
    if kind == "none":
        return None
    if kind == "np_scalar":
        return draw(st.sampled_from([np.float64(1.5), np.int64(3), np.int32(2), np.float32(0.5)]))
    return tuple(draw(st.lists(values(depth + 1), max_size=4)))


@given(values())
def test_an_argument_key_names_numbas_type_of_the_value(value):
    from numba import typeof

    assert aot.numba_type(argument_key(value)) == typeof(value)


def test_a_named_tuple_or_a_masked_array_keys_as_unknown():
    from collections import namedtuple

    pair = namedtuple("pair", "a b")(1.0, 2.0)
    assert argument_key(pair) == ("?",) and argument_key(np.ma.masked_array([1.0])) == ("?",)
    assert not aot._known(("t", ("?",))) and aot._known(argument_key((np.zeros(2), 1.0)))


def test_python_callers_keep_the_compiled_function_and_compiled_callers_get_numbas_dispatcher():
    from numba.core.registry import CPUDispatcher

    from vanpos.filter import kalman

    out = np.empty(3)
    kalman.pack_symmetric(np.eye(2), out)  # numba serves it (VANPOS_AOT=0 in the suite)
    assert isinstance(kalman.pack_symmetric, Compiled)
    namespace = numba_cache._JIT_GLOBALS["vanpos.filter.kalman"]
    assert isinstance(namespace["pack_symmetric"], CPUDispatcher)
    assert isinstance(namespace["unpack_symmetric"], CPUDispatcher)
    assert out.tolist() == [1.0, 0.0, 1.0]


def test_a_call_the_module_lacks_goes_to_numba_and_is_asked_for(monkeypatch):
    from vanpos.io import fixed_text

    f = fixed_text.format_rows
    table, decimals, buf = np.array([[2.5, 3.0]]), np.array([2, 2], np.int64), np.empty(64, np.uint8)
    full = (table, decimals, ord(","), buf, True)
    served = []
    monkeypatch.setattr(f, "_aot", {argument_key(full): lambda *args: served.append(args) or 7})
    monkeypatch.setattr(numba_cache, "AOT", True)
    monkeypatch.setattr(numba_cache, "WANTED", set())
    assert f(table, decimals, ord(","), buf, True) == 7 and len(served) == 1  # the module's
    assert f(table, decimals, ord(","), buf) == 7 and served[1][4] is False  # trim's default bound: the same types
    assert numba_cache.WANTED == set()
    used = f(table.astype(np.float32), decimals, ord(","), buf, True)  # another dtype: numba's, and asked for
    assert bytes(buf[:used]) == b"2.5,3\n" and len(served) == 2
    assert numba_cache.WANTED == {(f.qualified, argument_key((table.astype(np.float32), decimals, ord(","), buf, True)))}


def test_a_build_that_cannot_compile_is_written_down_and_not_retried(tmp_path, monkeypatch):
    paths = numba_cache.aot_paths(tmp_path)
    aot.write_json(paths["wanted"], [["vanpos.units.no_such_function", ["t"]]])
    monkeypatch.setattr(aot, "declared", lambda: set())
    with pytest.raises(RuntimeError, match="no function could be compiled"):
        aot.build(tmp_path, log=lambda text: None)
    assert paths["failed"].is_file() and not paths["lock"].exists() and not paths["manifest"].exists()
    monkeypatch.setattr(numba_cache, "AOT", True)
    monkeypatch.setattr(numba_cache, "WANTED", {("vanpos.units.no_such_function", ("t",))})
    started = []
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: started.append(a))
    assert aot.request_build(tmp_path) is False and not started  # the same wants failed within the day
    numba_cache.WANTED.add(("vanpos.units.other", ("t",)))
    assert aot.request_build(tmp_path) is True and len(started) == 1  # new wants: tried again


def test_a_held_lock_stops_a_second_build_and_a_stale_one_does_not(tmp_path):
    lock = numba_cache.aot_paths(tmp_path)["lock"]
    assert not aot.build_under_way(tmp_path)
    assert aot._take_lock(lock) and not aot._take_lock(lock) and aot.build_under_way(tmp_path)
    lock.write_text(f"{os.getpid()} {time.time() - 2 * aot.STALE_LOCK_S}")
    assert not aot.build_under_way(tmp_path) and aot._take_lock(lock)
    lock.write_text(f"{2**22 + 12345} {time.time()}")  # a process that does not exist
    assert not aot.build_under_way(tmp_path) and aot._take_lock(lock)


def _product_bytes(out):
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != "log.json"}


@pytest.fixture(scope="module")
def sim_drive(tmp_path_factory):
    return make_sim_drive(tmp_path_factory.mktemp("sim"))


def test_a_run_served_by_the_built_module_writes_numbas_files_without_numba(sim_drive, tmp_path):
    """The first run (numba) asks for the module and starts its build in the background, as a user's run does;
    the second is served by it: no numba imported (nor ``numpy.ma``, which numba's typing imports, and numpy's
    median, percentile and unique would: :mod:`vanpos.order_statistics`), every file the same bytes, the same
    log but for times."""
    folder, _ = sim_drive
    config = tmp_path / "sim.toml"
    config.write_text(project_text(folder).replace('dir = "out"', 'dir = "out"\nreport = false'))
    env = {**os.environ, "VANPOS_AOT": "1", "VANPOS_AOT_DIR": str(tmp_path / "aot")}
    (tmp_path / "aot").mkdir()
    first = subprocess.run([sys.executable, "-m", "vanpos.cli", "process", str(config), "--out", str(tmp_path / "a")],
                           capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    assert aot.BUILD_MESSAGE in first.stderr
    paths = numba_cache.aot_paths(tmp_path / "aot")
    deadline = time.time() + 900
    while not paths["manifest"].exists() and time.time() < deadline:
        time.sleep(1.0)
        if paths["failed"].exists():
            pytest.fail(paths["log"].read_text())
    assert paths["manifest"].exists(), paths["log"].read_text() if paths["log"].exists() else "no log"
    while aot.build_under_way(tmp_path / "aot") and time.time() < deadline:
        time.sleep(0.2)
    code = ("import sys\nfrom vanpos.cli import main\ncode = main(sys.argv[1:])\n"
            "print('imported:', *[m for m in ('numba', 'numpy.ma') if m in sys.modules])\nsys.exit(code)")
    second = subprocess.run([sys.executable, "-c", code, "process", str(config), "--out", str(tmp_path / "b")],
                            capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stderr
    assert second.stdout.strip().endswith("imported:"), second.stdout
    assert aot.BUILD_MESSAGE not in second.stderr
    log_a, log_b = (json.loads((tmp_path / x / "log.json").read_text()) for x in "ab")
    assert log_a["compiled"]["ahead_of_time"] == [] and "vanpos.filter.kernel.run_forward" in log_a["compiled"]["numba"]
    assert log_b["compiled"]["numba"] == [] and "vanpos.filter.kernel.run_forward" in log_b["compiled"]["ahead_of_time"]
    assert _product_bytes(tmp_path / "a") == _product_bytes(tmp_path / "b")
    for log in (log_a, log_b):
        for key in ("wall_time_s", "compiled", "outputs_dir", "outputs"):
            log.pop(key)
    assert log_a == log_b


def test_a_manifest_or_module_that_is_not_as_expected_leaves_every_call_to_numba(tmp_path):
    paths = numba_cache.aot_paths(tmp_path)
    assert numba_cache.load_aot(tmp_path) == (None, {})  # none built
    paths["manifest"].write_text("{not json")
    assert numba_cache.load_aot(tmp_path) == (None, {})
    manifest = {"format": numba_cache.FORMAT, "module": "vanpos_aot_x", "file": "vanpos_aot_x.so",
                "functions": {"vanpos.filter.kalman.pack_symmetric": [[["t"], "f0"]]}}
    aot.write_json(paths["manifest"], manifest)
    assert numba_cache.load_aot(tmp_path) == (None, {})  # its file missing
    (tmp_path / "vanpos_aot_x.so").write_bytes(b"\x7fELF truncated")
    assert numba_cache.load_aot(tmp_path) == (None, {})  # not a module
    aot.write_json(paths["manifest"], {**manifest, "format": numba_cache.FORMAT + 1})
    assert numba_cache.load_aot(tmp_path) == (None, {})  # another layout


def test_a_run_the_module_serves_is_not_announced_as_a_first_compile(tmp_path, monkeypatch):
    """numba's cache for another install of the same sources may be empty while the shared module serves it."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # an empty cache folder
    monkeypatch.setattr(numba_cache, "_AOT_TABLE", {})
    assert not numba_cache.filled()
    monkeypatch.setattr(numba_cache, "_AOT_TABLE", {"vanpos.filter.kernel.run_forward": {("t",): print}})
    assert numba_cache.filled() and not numba_cache.filled(tmp_path)


def test_a_call_from_another_thread_waits_until_the_modules_dispatchers_are_whole(tmp_path, monkeypatch):
    """A dispatcher handed out while its module's globals were still being copied compiled over a half-filled
    copy ("Untyped global name 'np'" in the smoother's gains, seen in a Dask worker of the batch test: a pass's
    gains thread and the caller's settle both call them). The second thread's call now waits for the first's
    making, then runs."""
    import threading

    import numba

    (tmp_path / "vanpos_race_b.py").write_text(
        "from vanpos.numba_cache import njit\n\n\n@njit(cache=False)\ndef g(x):\n    return x * 2.0\n")
    (tmp_path / "vanpos_race_a.py").write_text(
        "from vanpos.numba_cache import njit\nfrom vanpos_race_b import g\n\n\n@njit(cache=False)\ndef f(x):\n"
        "    return h(g(x))\n\n\n@njit(cache=False)\ndef h(x):\n    return x + 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    entered, release = threading.Event(), threading.Event()
    real = numba.njit

    def slow_njit(*args, **options):  # numba's njit, held up while making module b's (inside a's making)
        decorate = real(*args, **options)

        def wrapped(func):
            if func.__module__ == "vanpos_race_b":
                entered.set()
                release.wait(30)
            return decorate(func)

        return wrapped

    monkeypatch.setattr(numba, "njit", slow_njit)
    import vanpos_race_a

    results, errors = {}, []

    def call(label):
        try:
            results[label] = vanpos_race_a.f(1.0)
        except Exception as exc:  # noqa: BLE001 -- collected for the assertion
            errors.append(exc)

    first = threading.Thread(target=call, args=("first",))
    first.start()
    assert entered.wait(30)
    second = threading.Thread(target=call, args=("second",))
    second.start()
    second.join(0.5)
    assert not errors and second.is_alive()  # waiting for the lock, not compiling over a half-filled copy
    release.set()
    first.join(60)
    second.join(60)
    assert not errors and results == {"first": 3.0, "second": 3.0}


def test_at_hand_is_the_modules_function_else_numbas_only_where_numba_runs(monkeypatch):
    import numba

    from vanpos.io import number_text

    assert sys.modules["numba"] is numba  # running in this process

    f, args = number_text.parse_rows, number_text._example()
    monkeypatch.setattr(numba_cache, "AOT", True)
    monkeypatch.setattr(numba_cache, "WANTED", set())
    monkeypatch.setattr(f, "_aot", {argument_key(args): print})
    assert f.at_hand(args) is print and numba_cache.WANTED == set()
    monkeypatch.setattr(f, "_aot", None)
    assert f.at_hand(args) is f  # numba runs
    monkeypatch.delitem(sys.modules, "numba")
    assert f.at_hand(args) is None and numba_cache.WANTED == {(f.qualified, argument_key(args))}


def test_a_background_build_takes_the_lowest_priority_its_session_and_autogroup_too():
    """``--nice`` (the build a run starts, in a session of its own): nice 19, the idle scheduling class, and the
    session's autogroup at nice 19 where the kernel groups by session (else the group weighs like the user's)."""
    code = ("import os\nfrom vanpos import aot\naot.lowest_priority()\n"
            "idle = getattr(os, 'SCHED_IDLE', None)\n"
            "print(os.nice(0), idle is None or os.sched_getscheduler(0) == idle)\n"
            "try:\n    group = open('/proc/self/autogroup').read().split()[-1]\nexcept OSError:\n    group = '19'\n"
            "if group != '19':  # a kernel or container that refuses it: then writing it here fails too\n"
            "    try:\n        open('/proc/self/autogroup', 'w').write('19')\n    except OSError:\n        group = '19'\n"
            "print(group)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, start_new_session=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["19", "True", "19"], out.stdout
