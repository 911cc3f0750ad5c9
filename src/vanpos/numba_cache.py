"""Where numba keeps the compiled loops, keyed by the sources they are built from.

numba's own cache is invalidated only by a change of the file that defines a function, not by a
change of a module whose functions it calls or whose constants it reads (a block offset in
``filter/layout.py``, an Earth constant in ``earth.py``). So the cache folder's name carries a
hash of every source the compiled code depends on: any edit there gives a fresh folder, and a stale
machine code is never loaded. The folder is under the user's cache folder (``$XDG_CACHE_HOME`` or
``~/.cache``), or a temporary one where that cannot be written (a read-only home or package).
A ``NUMBA_CACHE_DIR`` set by the user is left alone.

The compiled modules take ``njit`` from here (``from vanpos.numba_cache import njit``), not from numba: it
makes a :class:`Compiled`, which imports numba only when a call from Python is not served by the
ahead-of-time module (:mod:`vanpos.aot`, built beside numba's cache from the machine code runs asked for), and
then first loads the two BLAS/LAPACK extension modules numba's start looks for (:func:`load_blas`) without
the 0.1 s of their package's ``__init__``.

Every upgrade (and every edit of a compiled source) makes a new folder of a few megabytes, so each run marks
its folder as used and removes the sibling ``numba-*`` folders unused for :data:`KEEP_DAYS` days (another
vanpos installed beside this one and run within that time keeps its own).
"""

import hashlib
import json
import os
import platform
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

COMPILED_SOURCES = ("earth.py", "ins/strapdown.py", "filter/kalman.py", "filter/layout.py", "filter/measurements.py",
                    "filter/kernel.py", "filter/smoother.py", "io/fixed_text.py", "io/number_text.py")
"""The package's files (relative to the package folder) that compiled code is built from or reads."""
KEEP_DAYS = 30.0
"""A cache folder of another key not used for this many days is removed."""


def load_blas():
    """Load ``scipy.linalg.cython_blas`` and ``cython_lapack``, the C function pointers numba calls for
    ``@`` and ``np.linalg``, by their files, without running ``scipy.linalg``'s ``__init__`` (nor, where scipy is
    not imported yet, ``scipy``'s); returns whether they are loaded (False: numba imports them, and those
    ``__init__``, itself).

    numba's first compiled call imports ``scipy.linalg.cython_blas`` to check that a BLAS is there; Python
    imports a submodule's package first, and ``scipy.linalg``'s ``__init__`` (~0.1 s, a third of numba's start)
    imports the whole of scipy.linalg and its array-API layer, whose copy of numpy's namespace imports
    ``numpy.f2py`` and ``numpy.testing``. ``scipy``'s own (18-33 ms: its test utilities import ``subprocess`` and
    ``sysconfig``) runs because the modules' Cython code imports their shared utility module
    ``scipy._cyutility`` through the package: that module is loaded by its file too, and the package is there
    meanwhile as its module object alone (``__init__`` not run), removed again once they are loaded. Nothing
    compiled here needs more than the two extension modules. Once in ``sys.modules`` they are found there (by
    numba, and by a later ``import scipy.linalg``, which then runs as usual, as does a later ``import scipy``). A
    module found there is not made an attribute of its package by a later import, as one loaded through the
    package is: :class:`_AttachToPackage` does that when ``scipy.linalg`` is imported, so that
    ``scipy.linalg.cython_blas`` works as it would have. Never raises: where anything is not as expected (another
    scipy layout, the package imported already), numba's own import does the job."""
    names = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")
    if "scipy.linalg" in sys.modules or all(name in sys.modules for name in names):
        return all(name in sys.modules for name in names)
    bare = None  # the package's module without its __init__, while it stands in for scipy
    try:
        import importlib.machinery
        import importlib.util

        def found(folder, name):
            finder = importlib.machinery.FileFinder(
                folder, (importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES))
            return finder.find_spec(name)

        def load(spec):
            name = spec.name
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
            return module

        scipy = importlib.util.find_spec("scipy")
        root = os.path.dirname(scipy.origin)
        specs = [found(os.path.join(root, "linalg"), name) for name in names]
        if None in specs:
            return False
        utility = None if "scipy" in sys.modules or "scipy._cyutility" in sys.modules \
            else found(root, "scipy._cyutility")  # none where the modules carry their own: __init__ runs, as before
        if utility is not None:
            bare = importlib.util.module_from_spec(scipy)
            sys.modules["scipy"] = bare
            bare._cyutility = load(utility)
        for spec in specs:
            load(spec)
        sys.meta_path.insert(0, _AttachToPackage("scipy.linalg", names))
    except Exception:  # noqa: BLE001 -- an optimisation: numba's own import is the fallback
        return False
    finally:
        if bare is not None and sys.modules.get("scipy") is bare:
            del sys.modules["scipy"]  # a later import runs scipy's __init__
    return True


class _AttachToPackage:
    """A finder (first in ``sys.meta_path``, once) that lets the others find the package ``package`` and makes the
    submodules ``names`` that are in ``sys.modules`` by then its attributes after its ``__init__`` has run, as an
    import through the package would have (:func:`load_blas`). It finds nothing itself, and leaves
    ``sys.meta_path`` at the package's import."""

    def __init__(self, package, names):
        self.package, self.names = package, names

    def find_spec(self, fullname, path=None, target=None):
        """The other finders' spec of ``fullname``, its loader's ``exec_module`` wrapped, where it is the package;
        else None (the next finder's turn)."""
        if fullname != self.package:
            return None
        import importlib.util

        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run, names = spec.loader.exec_module, self.names

        def exec_module(module):
            run(module)
            for name in names:
                sub = sys.modules.get(name)
                short = name.rpartition(".")[2]
                if sub is not None and not hasattr(module, short):
                    setattr(module, short, sub)

        spec.loader.exec_module = exec_module
        return spec


AOT = os.environ.get("VANPOS_AOT", "1") != "0"
"""Whether compiled functions are taken from the ahead-of-time module where it has them (:mod:`vanpos.aot`), and
runs that called numba for want of it ask for one to be built. ``VANPOS_AOT=0`` turns both off (numba only);
``VANPOS_AOT_DIR`` puts the module elsewhere than numba's cache folder (:func:`aot_folder`)."""

_LOCK = threading.RLock()
_BY_MODULE = {}  # module name -> its Compiled functions, in definition order
_JIT_GLOBALS = {}  # module name -> the globals numba compiles that module's functions with
_PENDING = {}  # Compiled -> its dispatcher, made but not handed out yet (its globals being filled)
_MAKING = 0  # depth of _jit_module calls under way (in the thread holding _LOCK)
_AOT_TABLE = None  # None: not looked for yet; else {qualified name: {argument key: ahead-of-time function}}
_AOT_MODULE = None
SERVED = {}
"""Qualified name -> who served its last call from Python in this process: ``ahead_of_time`` or ``numba``."""
WANTED = set()
"""(qualified name, argument key) of the calls numba served this run where :data:`AOT` is on: what the next
ahead-of-time module should hold (:func:`vanpos.aot.request_build` writes them down at exit)."""


def njit(**options):
    """``numba.njit(**options)`` for the package's compiled functions, made lazily: a :class:`Compiled`, which
    imports numba only when a call is not served by the ahead-of-time module (:mod:`vanpos.aot`)."""
    return lambda func: Compiled(func, options)


class Compiled:
    """A compiled function of the package: called from Python, it runs the ahead-of-time module's machine code
    where that module has it for the arguments' types (:func:`argument_key`), else numba's (which is imported,
    and the module's compiled functions made its dispatchers, at the first such call). Compiled code calling it
    calls numba's dispatcher: numba compiles each module's functions with a copy of the module's globals in
    which every :class:`Compiled` is its dispatcher (:func:`dispatcher`), so the module's own names stay
    Compiled for Python callers."""

    def __init__(self, func, options):
        self.py_func = func
        self.options = options
        self.qualified = f"{func.__module__}.{func.__qualname__}"
        self._dispatcher = None
        self._aot = False  # False: not looked up yet; None: the ahead-of-time module has nothing for it
        self._nargs = func.__code__.co_argcount
        self.__doc__, self.__name__, self.__qualname__ = func.__doc__, func.__name__, func.__qualname__
        self.__module__, self.__wrapped__ = func.__module__, func
        _BY_MODULE.setdefault(func.__module__, []).append(self)

    def __repr__(self):
        return f"<compiled {self.qualified}>"

    def __call__(self, *args, **kwargs):
        if kwargs or len(args) < self._nargs:
            args = self._bound(args, kwargs)
        function = self._ahead(args)
        if function is not None:
            return function(*args)
        SERVED[self.qualified] = "numba"
        return (self._dispatcher or dispatcher(self))(*args)

    def _ahead(self, args):
        """The ahead-of-time module's function for ``args`` (every argument given), or None (and, where
        :data:`AOT` is on, the want of it written down for the next build)."""
        table = self._aot
        if table is False:
            table = self._aot = aot_table().get(self.qualified)
        key = argument_key(args)
        function = None if table is None else table.get(key)
        if function is not None:
            SERVED[self.qualified] = "ahead_of_time"
        elif AOT:
            WANTED.add((self.qualified, key))
        return function

    def at_hand(self, args):
        """What runs this function on ``args`` (a tuple, every argument given) without a start of numba's: the
        ahead-of-time module's function, or this one where numba is running already; else None (the want of
        the module's written down). For a caller with a plain-Python or numpy way beside it."""
        function = self._ahead(args)
        if function is None and "numba" in sys.modules:
            return self
        return function

    def _bound(self, args, kwargs):
        import inspect

        bound = inspect.signature(self.py_func).bind(*args, **kwargs)
        bound.apply_defaults()
        return bound.args

    def __getattr__(self, name):  # numba's dispatcher's own (signatures, overloads, ...)
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(dispatcher(self), name)


DECLARED = []
"""(compiled function, a function giving example arguments) that every ahead-of-time module holds, whether or
not numba served them in a run: those a caller takes only from that module (a forked reader's)."""


def declare_ahead_of_time(compiled, example):
    """Have every ahead-of-time module hold ``compiled`` for the argument types of ``example()``'s arguments."""
    DECLARED.append((compiled, example))


def dispatcher(compiled):
    """numba's dispatcher of ``compiled``, made with its module's others on the first call (numba imported).

    A dispatcher is handed out only once the globals it compiles with are complete: another thread's call
    meanwhile (a smoother's gains thread, a Dask worker's second task) waits for the lock instead of compiling
    over a half-filled copy (numba then says "Untyped global name"). Modules made while filling another's
    globals are handed out with it, at the end of the outermost making."""
    made = compiled._dispatcher
    if made is not None:
        return made
    with _LOCK:
        if compiled._dispatcher is None:
            if compiled in _PENDING:  # this thread is filling its module's globals (a cycle of imports)
                return _PENDING[compiled]
            _jit_module(compiled.py_func.__module__)
        return compiled._dispatcher if compiled._dispatcher is not None else _PENDING[compiled]


def _jit_module(name):
    """Make numba's dispatchers of module ``name``'s compiled functions, over a copy of the module's globals
    in which every :class:`Compiled` (its own and those it imported) is numba's dispatcher; called holding
    :data:`_LOCK`."""
    import types

    load_blas()
    import numba

    global _MAKING
    namespace = {}
    for compiled in _BY_MODULE.get(name, ()):
        f = compiled.py_func
        copy = types.FunctionType(f.__code__, namespace, f.__name__, f.__defaults__, f.__closure__)
        copy.__qualname__, copy.__module__, copy.__doc__ = f.__qualname__, f.__module__, f.__doc__
        copy.__kwdefaults__ = f.__kwdefaults__
        _PENDING[compiled] = numba.njit(**compiled.options)(copy)
    _MAKING += 1
    whole = False
    try:
        for key, value in vars(sys.modules[name]).items():
            namespace[key] = dispatcher(value) if isinstance(value, Compiled) else value
        _JIT_GLOBALS[name] = namespace
        whole = True
    finally:
        _MAKING -= 1
        if _MAKING == 0:  # the outermost making: every module made in it is whole (or it failed: none is)
            if whole:
                for compiled, made in _PENDING.items():
                    compiled._dispatcher = made
            _PENDING.clear()


def argument_key(value):
    """What numba's type of ``value`` depends on, from the value alone (without numba): for an array, its dtype,
    rank, layout ('C', 'F' or 'A', as numba's), whether it is read-only and aligned; a tuple's members' keys;
    a scalar's type. Values numba would type otherwise (a named tuple, a masked array) key as unknown, which no
    ahead-of-time function is made for. :func:`vanpos.aot.numba_type` turns a key into numba's type."""
    kind = type(value)
    if kind is np.ndarray:
        flags = value.flags
        return ("a", value.dtype.str, value.ndim, "C" if flags.c_contiguous else "F" if flags.f_contiguous else "A",
                not flags.writeable, flags.aligned)
    if kind is tuple:
        return ("t",) + tuple(map(argument_key, value))
    if kind is float:
        return "f8"
    if kind is bool:
        return "b1"
    if kind is int:
        return "i8" if -2**63 <= value < 2**63 else ("?",)
    if value is None:
        return "none"
    if isinstance(value, np.generic) and value.dtype.kind in "biuf":
        return "s" + value.dtype.str
    return ("?",)


def aot_folder():
    """The folder of the ahead-of-time module: ``VANPOS_AOT_DIR`` where set, else numba's cache folder
    (:func:`configure`)."""
    return os.environ.get("VANPOS_AOT_DIR") or os.environ.get("NUMBA_CACHE_DIR")


def aot_table():
    """The ahead-of-time module's functions by qualified name and argument key (:mod:`vanpos.aot`), loaded once;
    empty where :data:`AOT` is off or there is no module (or none for this machine, numpy and Python)."""
    global _AOT_TABLE, _AOT_MODULE
    if _AOT_TABLE is None:
        with _LOCK:
            if _AOT_TABLE is None:
                table, module = {}, None
                if AOT:
                    module, table = load_aot(aot_folder())
                _AOT_MODULE, _AOT_TABLE = module, table
    return _AOT_TABLE


FORMAT = 1
"""The ahead-of-time manifest's layout (:mod:`vanpos.aot`); a manifest of another is not loaded."""


def machine_tag():
    """12 hex digits naming what the ahead-of-time module's machine code is built for: the CPU's architecture
    and model and features (``/proc/cpuinfo``'s, where there is one), the Python (its ABI), numpy (the C API
    the module is built against) and numba (whose compiler made it: after an upgrade, the new one's code)."""
    features = ""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features", "model name")):
                    features += line
                if line.strip() == "":
                    break  # the first processor's block
    except OSError:
        pass
    text = "\n".join((platform.machine(), features, sys.implementation.cache_tag, sys.version, np.__version__,
                      _numba_version()))
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _numba_version():
    """numba's version file's text, read without importing numba ("" where it cannot be found)."""
    try:
        import importlib.util

        spec = importlib.util.find_spec("numba")
        return Path(spec.origin).with_name("_version.py").read_text(errors="replace")
    except (ImportError, AttributeError, TypeError, OSError, ValueError):
        return ""


def aot_paths(folder, tag=None):
    """The ahead-of-time files of this machine (:func:`machine_tag`) in the cache folder ``folder``: the
    manifest, the wants, the last failure, the build's lock and its log."""
    folder = Path(folder)
    base = f"aot-{tag or machine_tag()}"
    return {"manifest": folder / f"{base}.json", "wanted": folder / f"{base}-wanted.json",
            "failed": folder / f"{base}-failed.json", "lock": folder / f"{base}.lock", "log": folder / f"{base}.log"}


def key_tuples(value):
    """An argument key read back from JSON (its lists made tuples again)."""
    return tuple(key_tuples(v) for v in value) if isinstance(value, list) else value


def read_json(path):
    """The JSON in ``path``, or None where it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def aot_entries(manifest):
    """The manifest's (qualified name, argument key, symbol) entries."""
    return [(name, key_tuples(key), symbol) for name, pairs in manifest.get("functions", {}).items()
            for key, symbol in pairs]


def load_aot(folder):
    """The module built for this machine in ``folder`` and its functions by qualified name and argument key:
    ``(module, {name: {key: function}})``, or ``(None, {})`` where there is none, or its manifest or file is not
    as expected (then numba serves every call, and the run asks for a build)."""
    if not folder:
        return None, {}
    paths = aot_paths(folder)
    manifest = read_json(paths["manifest"])
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None, {}
    try:
        import importlib.machinery
        import importlib.util

        name = manifest["module"]
        loader = importlib.machinery.ExtensionFileLoader(name, str(Path(folder) / manifest["file"]))
        spec = importlib.util.spec_from_file_location(name, loader.path, loader=loader)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        table = {}
        for qualified, key, symbol in aot_entries(manifest):
            table.setdefault(qualified, {})[key] = getattr(module, symbol)
    except Exception:  # noqa: BLE001 -- an optimisation: numba serves every call where the module is unusable
        return None, {}
    load_blas()  # its np.linalg calls look for scipy's LAPACK as numba's do
    return module, table


def ahead_of_time(qualified):
    """Whether the ahead-of-time module holds the compiled function named ``qualified`` (for some argument
    types): where it does, a run's compiled code starts in milliseconds, not numba's ~0.5 s."""
    return qualified in aot_table()


def served():
    """The compiled functions this process called from Python, by who served them (:data:`SERVED`): the run
    log's ``compiled``."""
    out = {"ahead_of_time": [], "numba": []}
    for name, by in sorted(SERVED.items()):
        out[by].append(name)
    return out


def cache_key(root=None, sources=COMPILED_SOURCES):
    """12 hex digits of the hash of ``sources`` under ``root`` (default: this package's folder)."""
    root = Path(root) if root is not None else Path(__file__).parent
    digest = hashlib.sha1()
    for name in sources:
        digest.update(name.encode())
        try:
            digest.update((root / name).read_bytes())
        except OSError:
            digest.update(b"(absent)")
    return digest.hexdigest()[:12]


def _writable(folder: Path):
    """Whether ``folder`` exists (made if need be) and can be written to."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def configure():
    """Point numba's cache at the keyed folder (once, before any compiled function is defined); returns
    it, or None where no folder can be written (numba then looks for one itself)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    name = f"numba-{cache_key()}"
    user = os.getuid() if hasattr(os, "getuid") else "user"
    candidates = (Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vanpos" / name,
                  Path(tempfile.gettempdir()) / f"vanpos-{user}" / name)
    folder = next((str(c) for c in candidates if _writable(c)), None)
    if folder is None:
        return None
    prune(Path(folder))
    os.environ["NUMBA_CACHE_DIR"] = folder
    if "numba" in sys.modules:  # imported before us: its configuration is read already
        from numba.core import config

        config.CACHE_DIR = folder
    return folder


def prune(folder: Path, keep_days=KEEP_DAYS, now=None):
    """Mark ``folder`` as used now and remove its sibling ``numba-*`` folders not used (their modification
    time) for ``keep_days`` days. Never raises: a folder that cannot be touched or removed stays."""
    import shutil
    import time

    now = time.time() if now is None else now
    try:
        os.utime(folder, (now, now))
        siblings = [p for p in folder.parent.iterdir() if p.name.startswith("numba-") and p != folder]
    except OSError:
        return
    for old in siblings:
        try:
            if old.is_dir() and not old.is_symlink() and now - old.stat().st_mtime > keep_days * 86400.0:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            continue


def filled(folder=None):
    """Whether the cache folder (default: the one :func:`configure` chose) holds the compiled forward loop: where
    it does not (the first run after an install, an upgrade or an edit of a compiled source), the run compiles
    the loops for this machine first, about a minute. A guess from the file names, for the progress output.
    Where the ahead-of-time module holds the forward loop (default folder only), no compiling is needed: True."""
    if folder is None and ahead_of_time("vanpos.filter.kernel.run_forward"):
        return True
    folder = folder or os.environ.get("NUMBA_CACHE_DIR")
    if not folder:
        return False
    # numba's subfolder for this install's filter/ (its _CacheLocator.get_suitable_cache_subpath): another
    # install of the same sources shares the folder, not the subfolder
    source = os.path.dirname(os.path.abspath(Path(__file__).parent / "filter" / "kernel.py"))
    sub = f"{os.path.basename(source)}_{hashlib.sha1(source.encode()).hexdigest()}"
    try:
        return any((Path(folder) / sub).glob("kernel.run_forward-*.nbi"))
    except OSError:
        return False


FIRST_RUN_MESSAGE = ("first run of this install: compiling the filter's loops for this machine (about a minute, "
                     "once; later runs load them in a fraction of a second)")
"""What the commands that filter print where :func:`filled` is false."""
