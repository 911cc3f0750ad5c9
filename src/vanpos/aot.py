"""The compiled loops ahead of time: an extension module that runs them without numba in the process.

A run's compiled functions cost it ~0.6 s before the first is called: numba's import (~0.3 s), its start
(its registries, ~0.2 s) and the loading of each function from its cache. The same machine code compiled once
into an extension module (numba's ``pycc``) is imported in under a millisecond and needs neither numba nor
LLVM. Each :class:`vanpos.numba_cache.Compiled` function called from Python takes the module's code where the
module has it for the call's argument types (:func:`vanpos.numba_cache.argument_key`), else numba's, exactly
as before. Same compiler, same code, for this machine's CPU: the numbers are numba's, bit for bit (a test
compares a run's every file).

What the module holds is what runs asked for: numba serving a call from Python records the function and its
argument types (:data:`vanpos.numba_cache.WANTED`); at the run's exit, where that is anything the module lacks,
:func:`request_build` writes it down and starts ``python -m vanpos.aot build FOLDER`` in the background, at a
low priority, detached from the run (the run does not wait for it, and its files are made under temporary
names and renamed: a build stopped half way leaves nothing in use). The build (~40 s, one core) compiles the
module's old functions and the new ones into a new module and then its manifest; a later run loads it. So
the first runs of an install are as before (the first compiles numba's cache, a minute), and a later one
finds the module. ``python -m vanpos.aot build FOLDER`` builds in the foreground what runs asked for.

Everything lives in numba's cache folder for these sources (:func:`vanpos.numba_cache.configure`, whose name
changes with any compiled source), under names carrying :func:`machine_tag` (the CPU's features, the Python,
numpy and numba the module is built for and with): another machine sharing the folder (a home on a network share) never
loads a module built for a CPU it lacks. Where the build fails (no C compiler, no ``setuptools``), the
failure is written in the folder's log and not retried for the same wants; runs go on with numba.
``VANPOS_AOT=0`` turns the whole of it off.

The builder is ``numba.pycc``, which numba has marked for deprecation since 0.57 and still ships; where it is
gone the build fails as above and runs use numba.
"""

import hashlib
import json
import os
import sys
import time
from pathlib import Path

from vanpos import numba_cache
from vanpos.io.atomic import atomic_open
from vanpos.numba_cache import FORMAT, aot_entries, aot_paths, key_tuples, machine_tag, read_json

STALE_LOCK_S = 3600.0
"""A build's lock this old (its builder killed, say) no longer stops another."""
BUILD_MESSAGE = ("building the compiled loops ahead of time in the background (about a minute, once): later runs "
                 "start ~0.5 s sooner")
"""What the command says where it starts a build."""
RETRY_FAILED_S = 86400.0
"""A build that failed is not tried again for the same wants before this long."""


def write_json(path, value):
    """``value`` as JSON into ``path``, atomically (:func:`vanpos.io.atomic.atomic_open`)."""
    with atomic_open(path) as handle:
        json.dump(value, handle)


def _held(paths):
    """The manifest in ``paths`` (``{}`` where there is none of this layout) and its (name, key) entries."""
    manifest = read_json(paths["manifest"]) or {}
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return {}, set()
    return manifest, {(name, key) for name, key, _ in aot_entries(manifest)}


def _written(paths):
    """The (name, key) wants written down in ``paths``."""
    return {(name, key_tuples(key)) for name, key in (read_json(paths["wanted"]) or [])}


def numba_type(key):
    """numba's type of a value whose :func:`vanpos.numba_cache.argument_key` is ``key``."""
    import numpy as np
    from numba.core import types
    from numba.np.numpy_support import from_dtype

    if isinstance(key, tuple) and key[0] == "a":
        _, dtype, ndim, layout, readonly, aligned = key
        return types.Array(from_dtype(np.dtype(dtype)), ndim, layout, readonly=readonly, aligned=aligned)
    if isinstance(key, tuple) and key[0] == "t":
        return types.BaseTuple.from_types([numba_type(k) for k in key[1:]])
    named = {"f8": types.float64, "b1": types.boolean, "i8": types.int64, "none": types.none}
    if key in named:
        return named[key]
    if isinstance(key, str) and key.startswith("s"):
        return from_dtype(np.dtype(key[1:]))
    raise ValueError(f"no numba type for the argument key {key!r}")


def _wanted_now(paths):
    """What this run's numba calls (:data:`vanpos.numba_cache.WANTED`) add to the manifest's entries and the
    wants already written down: the set of (name, key) a build should hold, or None where there is nothing new."""
    _, have = _held(paths)
    written = _written(paths)
    new = {(name, key) for name, key in numba_cache.WANTED if _known(key)} - have
    if not new - written:
        return None
    return written | new


def _known(key):
    """Whether ``key`` names only types :func:`numba_type` knows (no unknown member)."""
    if isinstance(key, tuple):
        return key != ("?",) and (key[0] == "a" or all(_known(k) for k in key[1:]))
    return True


def request_build(folder=None):
    """At a run's exit: where numba served calls the module lacks, write them down and start a build in the
    background (unless one runs, or one failed for the same wants within :data:`RETRY_FAILED_S`); returns
    whether one was started. Never raises (nothing of the run depends on it)."""
    try:
        folder = folder or numba_cache.aot_folder()
        if not (numba_cache.AOT and folder and numba_cache.WANTED):
            return False
        paths = aot_paths(folder)
        wanted = _wanted_now(paths)
        if wanted is None:
            return False
        write_json(paths["wanted"], sorted([list(k) for k in wanted], key=json.dumps))
        failed = read_json(paths["failed"]) or {}
        if failed.get("wanted") == _digest(wanted) and time.time() - failed.get("time", 0) < RETRY_FAILED_S:
            return False
        if _locked(paths["lock"]):
            return False
        import subprocess

        with open(paths["log"], "ab") as log:
            subprocess.Popen([sys.executable, "-m", "vanpos.aot", "build", str(folder), "--nice"],
                             stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True,
                             close_fds=True)
        return True
    except Exception:  # noqa: BLE001 -- see the docstring
        return False


def _digest(wanted):
    return hashlib.sha1(json.dumps(sorted(json.dumps(list(k)) for k in wanted)).encode()).hexdigest()


def _locked(lock):
    """Whether a build holds ``lock`` (a fresh lock file whose process is alive)."""
    try:
        pid, started = (float(v) for v in lock.read_text().split())
    except (OSError, ValueError):
        return False
    if time.time() - started > STALE_LOCK_S:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except OSError:
        pass
    return True


def build_under_way(folder=None):
    """Whether a build of the module in ``folder`` (default: this install's) runs now: a lock whose process is
    alive, not merely a lock file (a build killed with its machine leaves one behind)."""
    folder = folder or numba_cache.aot_folder()
    return bool(folder) and _locked(aot_paths(folder)["lock"])


def _take_lock(lock):
    """Take ``lock`` (made exclusively; a stale one replaced); False where another build holds it."""
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if _locked(lock):
                return False
            try:
                os.unlink(lock)
            except OSError:
                pass
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()} {time.time()}")
        return True
    return False


def build(folder, log=print):
    """Build the module for this machine in ``folder``: the manifest's functions and the wants written down,
    each compiled by numba's ``pycc`` for the argument types it was called with; then the new manifest. Returns
    the number of functions in it (0: nothing to build, or another build holds the lock). Raises where
    compiling fails (the failure is then written down, see :func:`request_build`)."""
    paths = aot_paths(folder)
    if not _take_lock(paths["lock"]):
        log("another build is under way")
        return 0
    try:
        manifest, entries = _held(paths)
        wanted = _written(paths)
        entries |= wanted | declared()
        if not entries:
            log("nothing asked for")
            return 0
        try:
            made = _compile(folder, sorted(entries, key=json.dumps), log)
        except Exception as exc:
            write_json(paths["failed"], {"time": time.time(), "wanted": _digest(wanted), "error": repr(exc)})
            raise
        old = manifest.get("file")
        write_json(paths["manifest"], made)
        if old and old != made["file"]:
            try:
                os.unlink(Path(folder) / old)  # a process that has it loaded keeps its mapping
            except OSError:
                pass
        try:
            os.unlink(paths["failed"])
        except OSError:
            pass
        return sum(len(v) for v in made["functions"].values())
    finally:
        try:
            os.unlink(paths["lock"])
        except OSError:
            pass


def declared():
    """(qualified name, argument key) of the functions every module holds
    (:func:`vanpos.numba_cache.declare_ahead_of_time`), every compiled module imported to find them."""
    import importlib

    for source in numba_cache.COMPILED_SOURCES:
        importlib.import_module("vanpos." + source[:-3].replace("/", "."))
    return {(compiled.qualified, numba_cache.argument_key(example())) for compiled, example in numba_cache.DECLARED}


def _compile(folder, entries, log):
    """Compile ``entries`` ((qualified name, argument key), sorted) into an extension module in ``folder``;
    returns its manifest."""
    import importlib
    import shutil
    import tempfile
    import warnings

    import numpy as np

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation: see the module's docstring
        from numba.core.compiler import Flags
        from numba.pycc import CC
        import numba.pycc.compiler as pycc_compiler

    tag = machine_tag()
    digest = hashlib.sha1(json.dumps([list(e) for e in entries]).encode()).hexdigest()[:10]
    name = f"vanpos_aot_{tag}_{digest}"
    cc = CC(name)
    cc.target_cpu = "host"  # numba's JIT compiles for this CPU too; the tag keeps it to this machine
    cc.verbose = False
    functions, symbols = {}, 0
    for qualified, key in entries:
        module_name, _, function_name = qualified.rpartition(".")
        try:
            compiled = getattr(importlib.import_module(module_name), function_name)
            if not isinstance(compiled, numba_cache.Compiled) or key[0] != "t":
                raise TypeError(f"{qualified} is not a compiled function called with arguments")
            dispatcher = numba_cache.dispatcher(compiled)
            argtypes = tuple(numba_type(k) for k in key[1:])
            dispatcher.compile(argtypes)
            signature = dispatcher.overloads[argtypes].signature
        except Exception as exc:  # noqa: BLE001 -- one function numba cannot type is left to numba's JIT
            log(f"left out {qualified} {key}: {exc}")
            continue
        symbol = f"f{symbols}"
        symbols += 1
        cc.export(symbol, signature)(dispatcher.py_func)
        functions.setdefault(qualified, []).append([key, symbol])
    if not functions:
        raise RuntimeError("no function could be compiled")

    class GilFreeFlags(Flags):  # the module's functions release the GIL, as the package's nogil ones do in numba
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    from numba.core import codegen

    work = Path(tempfile.mkdtemp(prefix=".aot-build-", dir=folder))
    saved = pycc_compiler.Flags, codegen.AOTCPUCodegen._customize_tm_features
    try:
        pycc_compiler.Flags = GilFreeFlags
        # the CPU's own features, as numba's JIT has them (pycc takes those its model name implies)
        codegen.AOTCPUCodegen._customize_tm_features = lambda self: codegen.get_host_cpu_features()
        cc.output_dir = str(work)
        started = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        built = next(work.glob(f"{name}*"))
        final = Path(folder) / built.name
        os.replace(built, final)
    finally:
        pycc_compiler.Flags, codegen.AOTCPUCodegen._customize_tm_features = saved
        shutil.rmtree(work, ignore_errors=True)
    log(f"built {final.name}: {symbols} function(s) in {time.perf_counter() - started:.0f} s")
    return {"format": FORMAT, "module": name, "file": final.name, "machine": tag, "numpy": np.__version__,
            "python": sys.version, "built": time.time(), "functions": functions}


def lowest_priority():
    """This process at the lowest CPU priority it can give itself: nice 19, the idle scheduling class where there
    is one, and (Linux) its autogroup's nice 19. The build runs in a session of its own (detached from the run's
    terminal), and where the kernel groups tasks by session (``/proc/sys/kernel/sched_autogroup_enabled``) it
    weighs that group like the user's whole session, whatever its processes' own nice values: a nice-19 build
    took a core from the next run of the drive (2.3 s instead of ~1.5 s on the 2-core machine it was measured
    on). Each step is skipped where the system does not have it."""
    for step in (lambda: os.nice(19),
                 lambda: os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0)),
                 lambda: Path("/proc/self/autogroup").write_text("19")):
        try:
            step()
        except (AttributeError, OSError):
            pass


def main(argv=None):
    """``python -m vanpos.aot build FOLDER [--nice]``: what :func:`request_build` starts."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m vanpos.aot")
    parser.add_argument("command", choices=["build"])
    parser.add_argument("folder")
    parser.add_argument("--nice", action="store_true", help="at the lowest priority (a background build)")
    args = parser.parse_args(argv)
    if args.nice:
        lowest_priority()

    def log(text):
        print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {text}", flush=True)

    try:
        build(args.folder, log=log)
    except Exception as exc:  # noqa: BLE001 -- written to the log the run left beside the module
        log(f"build failed: {exc!r}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
