"""Where numba keeps the compiled loops, keyed by the sources they are built from.

numba's own cache is invalidated only by a change of the file that defines a function, not by a
change of a module whose functions it calls or whose constants it reads (a block offset in
``filter/layout.py``, an Earth constant in ``earth.py``). So the cache folder's name carries a
hash of every source the compiled code depends on: any edit there gives a fresh folder, and a stale
machine code is never loaded. The folder is under the user's cache folder (``$XDG_CACHE_HOME`` or
``~/.cache``), or a temporary one where that cannot be written (a read-only home or package).
A ``NUMBA_CACHE_DIR`` set by the user is left alone.

The compiled modules take ``njit`` from here (``from vanpos.numba_cache import njit``), not from numba:
the first to do so loads the two BLAS/LAPACK extension modules numba's start looks for
(:func:`load_blas`) without the 0.1 s of their package's ``__init__``, then numba.

Every upgrade (and every edit of a compiled source) makes a new folder of a few megabytes, so each run marks
its folder as used and removes the sibling ``numba-*`` folders unused for :data:`KEEP_DAYS` days (another
vanpos installed beside this one and run within that time keeps its own).
"""

import hashlib
import os
import sys
import tempfile
from pathlib import Path

COMPILED_SOURCES = ("earth.py", "ins/strapdown.py", "filter/kalman.py", "filter/layout.py", "filter/measurements.py",
                    "filter/kernel.py", "filter/smoother.py", "io/fixed_text.py")
"""The package's files (relative to the package folder) that compiled code is built from or reads."""
KEEP_DAYS = 30.0
"""A cache folder of another key not used for this many days is removed."""


def load_blas():
    """Load ``scipy.linalg.cython_blas`` and ``cython_lapack``, the C function pointers numba calls for
    ``@`` and ``np.linalg``, by their files, without running ``scipy.linalg``'s ``__init__``; returns whether
    they are loaded (False: numba imports them, and that ``__init__``, itself).

    numba's first compiled call imports ``scipy.linalg.cython_blas`` to check that a BLAS is there; Python
    imports a submodule's package first, and ``scipy.linalg``'s ``__init__`` (~0.1 s, a third of numba's start)
    imports the whole of scipy.linalg and its array-API layer, whose copy of numpy's namespace imports
    ``numpy.f2py`` and ``numpy.testing``. Nothing compiled here needs more than the two extension modules.
    Once in ``sys.modules`` they are found there (by numba, and by a later ``import scipy.linalg``, which
    then runs as usual). Never raises: where anything is not as expected (another scipy layout, the package
    imported already), numba's own import does the job."""
    names = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")
    if "scipy.linalg" in sys.modules or all(name in sys.modules for name in names):
        return all(name in sys.modules for name in names)
    try:
        import importlib.machinery
        import importlib.util

        scipy = importlib.util.find_spec("scipy")
        folder = os.path.join(os.path.dirname(scipy.origin), "linalg")
        finder = importlib.machinery.FileFinder(
            folder, (importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES))
        for name in names:
            spec = finder.find_spec(name)
            if spec is None:
                return False
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
    except Exception:  # noqa: BLE001 -- an optimisation: numba's own import is the fallback
        return False
    return True


def __getattr__(name):
    if name == "njit":  # the compiled modules' door to numba (see the module's docstring)
        load_blas()
        from numba import njit

        return njit
    raise AttributeError(f"module 'vanpos.numba_cache' has no attribute {name!r}")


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
    the loops for this machine first, about a minute. A guess from the file names, for the progress output."""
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
