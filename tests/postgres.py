"""A real PostgreSQL + PostGIS server for the catalogue tests: ``VANPOS_TEST_POSTGRES`` (a connection
URL) when set, else a private server started here in a temporary folder (initdb + pg_ctl on a Unix
socket, no TCP), stopped at the end. :func:`start` returns (url, stop) or raises :class:`Unavailable`
saying why, which the tests turn into a skip. `.ci/run` installs Debian's postgresql and
postgresql-15-postgis-3 when missing.
"""

import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


class Unavailable(Exception):
    """No PostgreSQL with PostGIS can be had here (the message says why)."""


def _bindir():
    pg_config = shutil.which("pg_config")
    if pg_config:
        out = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True).stdout.strip()
        if out and Path(out, "initdb").is_file():
            return Path(out)
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    if initdb:
        return Path(initdb).parent
    raise Unavailable("no PostgreSQL server binaries (initdb) found: apt-get install postgresql")


def _has_postgis(bindir):
    version = bindir.parent.name  # /usr/lib/postgresql/15/bin -> 15
    candidates = glob.glob(f"/usr/share/postgresql/{version}/extension/postgis.control") + \
        glob.glob("/usr/share/postgresql/*/extension/postgis.control") + \
        glob.glob(str(bindir.parent / "share" / "extension" / "postgis.control"))
    return bool(candidates)


def start():
    """(url, stop): a server with PostGIS available to ``CREATE EXTENSION``; ``stop()`` shuts it down."""
    given = os.environ.get("VANPOS_TEST_POSTGRES")
    if given:
        return given, lambda: None
    bindir = _bindir()
    if not _has_postgis(bindir):
        raise Unavailable(f"PostgreSQL at {bindir} has no PostGIS extension: apt-get install postgresql-15-postgis-3")
    as_user = []
    if os.geteuid() == 0:  # initdb refuses root: run the server as the postgres system user
        if not shutil.which("runuser"):
            raise Unavailable("running as root without runuser: cannot start PostgreSQL as another user")
        as_user = ["runuser", "-u", "postgres", "--"]
    folder = Path(tempfile.mkdtemp(prefix="vanpos-pg-"))
    data = folder / "data"
    if as_user:
        shutil.chown(folder, "postgres")
    os.chmod(folder, 0o755)
    port = str(20000 + os.getpid() % 20000)

    def run(*args):
        done = subprocess.run([*as_user, *map(str, args)], capture_output=True, text=True)
        if done.returncode:
            raise Unavailable(f"{Path(str(args[0])).name} failed: {(done.stderr or done.stdout).strip()[-400:]}")
        return done

    run(bindir / "initdb", "-D", data, "-A", "trust", "-U", "postgres", "--no-sync")
    run(bindir / "pg_ctl", "-D", data, "-l", folder / "log", "-w", "-o",
        f"-k {folder} -p {port} -c listen_addresses='' -c fsync=off", "start")

    def stop():
        subprocess.run([*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
                       capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)

    return f"postgresql://postgres@/postgres?host={folder}&port={port}", stop
