"""An output folder that is a set: written whole into a staging folder beside it, then moved into place.

A run writes every product into ``.<name>.staging-<pid>-<random>`` beside the target folder, the manifest
last (the files with their sizes and SHA-256), and only then swaps the staging folder with the target
(one atomic ``renameat2(RENAME_EXCHANGE)`` on Linux; two renames elsewhere) and removes the previous set.
So the previous complete set stays in place until the new one is complete, and is removed with the
swap; a run that fails, is interrupted (Ctrl-C, SIGTERM) or killed leaves the previous set as it was.
A staging folder left by a killed run (its process gone) is removed by the next run into the same
target.

The target belongs to vanpos: a folder holding files the previous manifest does not list (the user's
own) is refused before anything runs, rather than replaced.
"""

import contextlib
import ctypes
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from vanpos.errors import VanposInputError

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _exchange(a: Path, b: Path):
    """Swap two existing paths atomically where the system can (Linux renameat2); False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: a file system without exchange
        return False
    raise OSError(err, os.strerror(err), str(b))


def sha256_file(path):
    """The SHA-256 of the file at ``path`` (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)  # releases the GIL: hashing in a thread runs beside the filter
    return digest.hexdigest()


def file_entry(folder: Path, name: str):
    """The manifest entry of ``folder / name``: its name, size and SHA-256."""
    path = folder / name
    return {"file": name, "bytes": path.stat().st_size, "sha256": sha256_file(path)}


def input_checksums(paths):
    """A function giving {path: SHA-256} of the existing files ``paths``, hashed in a thread meanwhile: what
    a batch compares to tell whether a run's outputs are up to date."""
    from concurrent.futures import ThreadPoolExecutor

    files = sorted({str(p) for p in paths if p is not None and Path(p).is_file()})
    pool = ThreadPoolExecutor(1, thread_name_prefix="vanpos-sha256")
    future = pool.submit(lambda: {f: sha256_file(f) for f in files})
    pool.shutdown(wait=False)
    return future.result


def manifest_names(outputs):
    """The file names of a manifest's ``outputs`` (entries or, in logs before manifests, plain names)."""
    return [o["file"] if isinstance(o, dict) else str(o) for o in outputs or []]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputSet:
    """The output folder ``target`` of one run; ``manifest`` is the name of the file (in it) that lists it.

    ``keep``: name patterns (``calibration_*.json``) of files another command writes into the same folder:
    they are not the run's, are not refused and are carried into the new set.

    Use as a context manager: on entry the target is checked and the staging folder made (so an unusable
    folder is an error before any work); :meth:`path` names a file in the staging folder; :meth:`commit`
    moves the complete set into place; leaving the block without a commit (an error, an interrupt)
    removes the staging folder and stops the writers registered with :meth:`adopt`.
    """

    def __init__(self, target, manifest="log.json", field="output.dir", keep=()):
        self.target = Path(target)
        self.manifest = manifest
        self.field = field
        self.keep = tuple(keep)
        self.staging = None
        self._children = []

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, kind, value, traceback):
        if self.staging is not None:
            self.abort()
        return False

    def open(self):
        """Check the target and make the staging folder beside it."""
        target = self.target
        if target.exists() and not target.is_dir():
            raise VanposInputError("the output folder is a file, not a folder", target, field=self.field)
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.is_dir():
            foreign = self._foreign_files()
            if foreign:
                shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
                raise VanposInputError(
                    f"the output folder holds files vanpos did not write ({shown}); a run replaces its folder "
                    "as a whole: choose a new or empty folder", target, field=self.field)
        self._remove_stale()
        self.staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.staging-{os.getpid()}-", dir=target.parent))
        os.chmod(self.staging, 0o777 & ~_umask())
        return self

    def _foreign_files(self):
        """Files in the target that its manifest does not list (nor are its own leftovers)."""
        listed = {self.manifest}
        manifest = self.target / self.manifest
        if manifest.is_file():
            try:
                listed |= set(manifest_names(json.loads(manifest.read_text()).get("outputs")))
            except (OSError, ValueError, AttributeError):
                pass
        foreign = []
        for path in sorted(self.target.rglob("*")):
            rel = path.relative_to(self.target).as_posix()
            if path.is_dir() or rel in listed or any(rel.startswith(n.rstrip("/") + "/") for n in listed if n.endswith("/")):
                continue
            if path.name.startswith(".") and path.name.endswith(".part"):  # an interrupted writer's temporary
                continue
            if any(path.match(pattern) for pattern in self.keep) and path.parent == self.target:
                continue
            foreign.append(rel)
        return foreign

    def _remove_stale(self):
        prefix = f".{self.target.name}.staging-"
        for path in self.target.parent.glob(prefix + "*"):
            try:
                pid = int(path.name[len(prefix):].split("-", 1)[0])
            except ValueError:
                continue
            if pid != os.getpid() and not _alive(pid):
                shutil.rmtree(path, ignore_errors=True)

    def path(self, name) -> Path:
        """Where the file ``name`` of the set is written (in the staging folder)."""
        return self.staging / name

    def adopt(self, process):
        """A writer process (:class:`vanpos.process.ForkedProcess`, or anything with ``is_alive``, ``kill`` and
        ``join`` as a ``multiprocessing.Process`` has them) to stop if the run is abandoned."""
        self._children.append(process)

    def entries(self, names):
        """Manifest entries (name, bytes, sha256) of the staged files ``names`` (a name ending in ``/``: every
        file under that folder)."""
        from concurrent.futures import ThreadPoolExecutor

        files = []
        for name in names:
            if name.endswith("/"):
                files += [p.relative_to(self.staging).as_posix() for p in sorted((self.staging / name).rglob("*"))
                          if p.is_file()]
            else:
                files.append(name)
        with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:  # hashlib releases the GIL
            return list(pool.map(lambda f: file_entry(self.staging, f), files))

    def commit(self):
        """Move the complete staged set into place; the previous set is removed."""
        staging, self.staging = self.staging, None
        target = self.target
        for pattern in self.keep if target.is_dir() else ():
            for path in target.glob(pattern):
                if path.is_file() and not (staging / path.name).exists():
                    shutil.copy2(path, staging / path.name)
        if target.is_dir():
            if _exchange(staging, target):
                shutil.rmtree(staging, ignore_errors=True)  # the previous set, now at the staging name
                return target
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.staging-{os.getpid()}-old-", dir=target.parent))
            os.replace(target, old / "set")
            os.replace(staging, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, target)
        return target

    def abort(self):
        """Stop the adopted writers and remove the staging folder."""
        for proc in self._children:
            with contextlib.suppress(Exception):
                if proc.is_alive():
                    proc.kill()
                proc.join(5)
        staging, self.staging = self.staging, None
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
