"""The generated parts of the docs: every project-file key (type, default, allowed values, meaning),
every output column, the IMU grade presets — made from the code that reads and writes them, so the
docs cannot drift from it.

The project-file schema is what the loaders ask of each key (:class:`vanpos.io.toml_table.recording_schema`
while :func:`vanpos.project.load_project` and :func:`vanpos.georef.project.load_georef` read the
example files :data:`COVERAGE`, which take every branch of the loaders); the meanings are
:data:`vanpos.project_keys.KEY_DOCS`. Each generated block sits in a doc between
``<!-- generated: NAME -->`` and ``<!-- end generated -->``.

``python -m vanpos.docgen`` rewrites the blocks; ``--check`` exits 1 (saying which) when one is stale.
"""

import re
import sys
import tempfile
from pathlib import Path

COVERAGE = (
    # an IMU table, a GNSS table, an RTKLIB antenna, an odometer table, datasheet noise, every optional table
    """
[project]
name = "coverage"
[imu]
file = "imu.csv"
format = "table"
columns = { time = "t", week = "w", gx = "gx", gy = "gy", gz = "gz", ax = "ax", ay = "ay", az = "az" }
header = true
delimiter = ","
gps_week = 2000
time_unit = "s"
time_tag = "imu.tag"
time_tag_scale = false
time_origin_s = 0.0
time_reference = "gps_week_seconds"
gyro_unit = "deg/s"
accel_unit = "g"
g_mps2 = 9.80665
sensor_to_body_rph_deg = [0.0, 0.0, 0.0]
time_offset_s = 0.0
estimate_time_offset = true
time_offset_sd_s = 0.1
estimate_time_drift = false
time_drift_sd_ppm = 1000.0
[imu.noise]
arw_deg_per_sqrt_h = 0.1
vrw_mps_per_sqrt_h = 0.1
gyro_bias_deg_per_h = 1.0
accel_bias_mg = 1.0
[[gnss]]
name = "a"
file = "a.csv"
format = "table"
gps_week = 2000
lever_arm_m = [0.0, 0.0, -1.0]
columns = { time = "t", lat = "lat", lon = "lon", height = "h" }
[[gnss]]
name = "b"
file = "b.pos"
lever_arm_m = [0.0, 0.0, -1.0]
[odometer]
file = "odo.csv"
format = "table"
gps_week = 2000
columns = { time = "t", distance = "d" }
[aiding]
[filter]
[output]
[evaluation]
[georef]
trajectory = "t.csv"
points = "uv.csv"
[[camera]]
exposures = "e.csv"
fx_px = 1.0
fy_px = 1.0
cx_px = 1.0
cy_px = 1.0
width_px = 2
height_px = 2
lever_arm_m = [0.0, 0.0, 0.0]
boresight_rph_deg = [0.0, 0.0, 0.0]
[[scanner]]
points = "s.csv"
lever_arm_m = [0.0, 0.0, 0.0]
boresight_rph_deg = [0.0, 0.0, 0.0]
[calibration]
targets = "t.csv"
measurements = "m.csv"
""",
    # the other IMU and odometer formats, a preset noise model
    """
[imu]
file = "imu.txt"
format = "kfgins"
gps_week = 2000
[imu.noise]
preset = "tactical"
[[gnss]]
file = "a.pos"
lever_arm_m = [0.0, 0.0, -1.0]
[odometer]
file = "odo.csv"
""",
)

SECTIONS = ("project", "imu", "imu.noise", "gnss", "odometer", "aiding", "filter", "output", "evaluation", "georef",
            "camera", "scanner", "calibration")
"""The project file's tables, in the order the docs list them."""


def project_schema():
    """{(table, key): facts} of every key the loaders accept (:class:`~vanpos.io.toml_table.recording_schema`)."""
    from vanpos.georef.project import load_georef
    from vanpos.io.toml_table import recording_schema
    from vanpos.project import load_project

    with recording_schema() as rec, tempfile.TemporaryDirectory() as folder:
        for i, text in enumerate(COVERAGE):
            path = Path(folder) / f"coverage{i}.toml"
            path.write_text(text)
            load_project(path)
            if "[georef]" in text:
                load_georef(path)
    return {k: v for k, v in rec.schema.items() if k[0] in SECTIONS and not (k[0] == "" and k[1] in SECTIONS)}


def _literal(value):
    if value is None:
        return "—"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(_literal(v).strip("`") for v in value) + "]`"
    if isinstance(value, float):
        return f"`{value:g}`"
    return f"`{value}`"


def _allowed(facts):
    if facts.get("choices"):
        return ", ".join(_literal(c) for c in facts["choices"])
    if facts.get("minimum") is not None:
        return f"{'>' if facts.get('exclusive') else '≥'} {facts['minimum']:g}"
    return ""


def project_keys_markdown(section, schema=None):
    """The markdown table of the keys of ``section`` (a table of the project file); ``schema``: that of
    :func:`project_schema` (made here when not given)."""
    from vanpos.project_keys import KEY_DOCS

    schema = project_schema() if schema is None else schema
    order = {name: i for i, name in enumerate(KEY_DOCS)}
    rows = ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    for (table, key), facts in sorted(schema.items(), key=lambda kv: order.get(f"{kv[0][0]}.{kv[0][1]}", len(order))):
        if table != section:
            continue
        doc = KEY_DOCS[f"{table}.{key}"]
        kind = doc.get("kind") or facts.get("kind") or ""
        default = doc["default"] if "default" in doc else ("required" if facts.get("required") else
                                                           _literal(facts.get("default")))
        rows.append(f"| `{key}` | {kind} | {default} | {_allowed(facts)} | {doc['text']} |")
    return "\n".join(rows)


def output_columns_markdown(name):
    """The markdown table of the columns of output ``name`` (:data:`vanpos.io.columns.OUTPUTS`)."""
    from vanpos.io.columns import OUTPUTS

    rows = ["| column | unit | meaning |", "|---|---|---|"]
    for column, unit, meaning in OUTPUTS[name]:
        rows.append(f"| `{column}` | {unit} | {meaning} |")
    return "\n".join(rows)


def imu_grades_markdown():
    """The table of IMU grade presets and their sources."""
    from vanpos import units
    from vanpos.grades import PRESETS

    def f(value, scale):
        return "—" if not value or value == float("inf") else f"{value / scale:.4g}"

    rows = ["| grade | gyro bias [deg/h] | gyro instability [deg/h], τ [s] | ARW [deg/√h] | gyro SF [ppm] | "
            "resolution [deg/s] | range [deg/s] | accel bias [mg] | accel instability [µg] | VRW [m/s/√h] | "
            "accel SF [ppm] | resolution [mg] | range [g] | misalignment [mrad] |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in PRESETS.values():
        gy, ac = g.gyro, g.accel
        rows.append(f"| `{g.name}` | {f(gy.bias, units.DEG_PER_H)} | {f(gy.bias_instability, units.DEG_PER_H)}, "
                    f"{gy.bias_correlation_time:g} | {f(gy.noise_density, units.DEG_PER_SQRT_H)} | "
                    f"{f(gy.scale_factor, units.PPM)} | {f(gy.resolution, units.DEG_PER_S)} | "
                    f"{f(gy.range, units.DEG_PER_S)} | {f(ac.bias, units.MG)} | {f(ac.bias_instability, units.UG)} | "
                    f"{f(ac.noise_density, units.MPS_PER_SQRT_H)} | {f(ac.scale_factor, units.PPM)} | "
                    f"{f(ac.resolution, units.MG)} | {f(ac.range, units.G0)} | {f(gy.misalignment, 1e-3)} |")
    rows += ["", "## Sources and assumptions", ""]
    rows += [f"- **`{g.name}`**: {g.source}" for g in PRESETS.values()]
    return "\n".join(rows)


def blocks():
    """{block name: its generated markdown}."""
    from vanpos.io.columns import OUTPUTS

    schema = project_schema()  # the loaders run once for every table's block
    out = {f"keys:{s}": project_keys_markdown(s, schema) for s in SECTIONS}
    out.update({f"columns:{name}": output_columns_markdown(name) for name in OUTPUTS})
    out["imu-grades"] = imu_grades_markdown()
    return out


BLOCK = re.compile(r"(<!-- generated: (?P<name>[^ ]+) -->\n)(?P<body>.*?)(\n<!-- end generated -->)", re.S)


def update(docs_dir, check=False):
    """Rewrite (or with ``check`` only compare) every generated block of the markdown files in ``docs_dir``;
    returns the stale ones as 'file: block' and the blocks no doc holds."""
    made = blocks()
    stale, seen = [], set()
    for path in sorted(Path(docs_dir).glob("*.md")):
        text = path.read_text(encoding="utf-8")

        def replace(m):
            seen.add(m["name"])
            body = made.get(m["name"])
            if body is None:
                stale.append(f"{path.name}: unknown block {m['name']}")
                return m.group(0)
            if body != m["body"]:
                stale.append(f"{path.name}: {m['name']}")
            return m.group(1) + body + m.group(4)

        new = BLOCK.sub(replace, text)
        if not check and new != text:
            path.write_text(new, encoding="utf-8")
    missing = sorted(set(made) - seen)
    return stale, missing


def main(argv=None):
    """``python -m vanpos.docgen [DOCS] [--check]``: rewrite (or check) the generated blocks; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    check = "--check" in argv
    docs = Path(next((a for a in argv if not a.startswith("--")), Path(__file__).parents[2] / "docs"))
    stale, missing = update(docs, check)
    for s in stale:
        print(("stale: " if check else "updated: ") + s)
    for m in missing:
        print(f"no doc holds the generated block {m}")
    return 1 if (check and stale) or missing else 0


if __name__ == "__main__":
    sys.exit(main())
