"""The shared real drive for the benches: its project file written with absolute paths."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "drive_0708.toml"


def drive_project(path, report=True):
    """Write ``examples/drive_0708.toml`` to ``path`` with the shared drive's files named absolutely (and, unless
    ``report``, ``output.report = false``); returns ``path``. Exits, saying why, where the drive is absent."""
    if not (ROOT.parent / "shared" / "data" / "drive_0708").is_dir():
        sys.exit("the shared drive is not at ../shared/data/drive_0708")
    text = EXAMPLE.read_text().replace('file = "../../shared', f'file = "{ROOT.parent}/shared')
    Path(path).write_text(text if report else text.replace("report = true", "report = false"))
    return path
