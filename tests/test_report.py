"""The HTML reports: what they hold, and that they open in a real headless browser with no console
error, no network request and every plot drawn (tests/browser.py; skipped, saying why, where no
Chromium is installed — `.ci/run` installs Debian's)."""

import json
import re

import numpy as np
import pytest

from vanpos.containers import GnssSolution
from vanpos.filter.measurements import POSITION, REJECTED, USED
from vanpos.process import process_file
from vanpos.report import page as page_module
from vanpos.report.page import Page, numbers
from vanpos.report.process_report import TRACK_STATES, track_states
from vanpos.sim import parse_scenario, simulate, write_dataset

from . import browser as chromium
from .conftest import SHORT_VAN_SCENARIO
from .test_process import ODOMETER, project_text


@pytest.fixture(scope="module")
def browser():
    path = chromium.find_browser()
    if path is None:
        pytest.skip(f"no Chromium-family browser on PATH (looked for {', '.join(chromium.BROWSERS)}; "
                    "`.ci/run` installs Debian's chromium, or set VANPOS_BROWSER)")
    return path


@pytest.fixture(scope="module")
def process_run(tmp_path_factory):
    """A simulated drive processed with one outage window: (output folder, log)."""
    scenario = parse_scenario(SHORT_VAN_SCENARIO + ODOMETER, path="short-van-odometer.toml")
    ds = simulate(scenario, np.random.default_rng(11), seed=11)
    folder = write_dataset(ds, tmp_path_factory.mktemp("sim"))
    config = folder / "sim.toml"
    config.write_text(project_text(folder, "nonholonomic = true"))
    tow0 = ds.truth.time[0] % 604800.0
    log = process_file(config, outages_text=f"{tow0 + 150:.3f}:{tow0 + 165:.3f}", progress=lambda m: None)
    return folder / "out", log


def assert_opens_cleanly(path, browser, figures):
    result = chromium.load(path, browser)
    assert result.errors == [], result.errors
    assert result.requests == [path.resolve().as_uri()], "the page fetched something: it must open offline"
    assert result.plots == {"state": "drawn", "figures": figures, "drawn": figures}
    return result


def test_the_process_report_opens_offline_with_every_plot_drawn(process_run, browser):
    out, log = process_run
    text = (out / "report.html").read_text()
    assert "<script src" not in text and "http://" not in text.split("<script>")[0]  # nothing linked
    verdict = "<b>Trustworthy</b>" if log.trustworthy else "<b>Not trustworthy</b>"
    assert text.index(verdict) < text.index("Every figure is in log.json") < text.index("figure-1")
    # one figure each: track, 2 sigmas, every estimated block, innovations, separation
    blocks = sum(not k.startswith("sd_") for k in log.sensor_errors_forward_end) + (log.time_offset is not None)
    assert_opens_cleanly(out / "report.html", browser, figures=1 + 2 + blocks + 1 + 1)
    assert not list(out.glob("*.png"))  # PNG copies only when [output] png asks


def test_the_process_report_track_says_what_aided_it(process_run):
    out, log = process_run
    text = (out / "report.html").read_text()
    # the simulated GNSS is DGPS: 'other GNSS', plus the outage window and no RTK classes
    assert "other GNSS (DGPS, SBAS, single, PPP)" in text and "GNSS withheld (outage window)" in text
    assert "RTK fixed (" not in text
    # the withheld share of the track is the 15 s window's share of the run
    share = {m[0]: float(m[1]) for m in re.findall(r'"name":"([^"]+?) \(([0-9.]+) %\)"', text)}
    span = json.loads((out / "log.json").read_text())["inputs"]["imu"]["duration_s"]
    assert share["GNSS withheld (outage window)"] == pytest.approx(100 * 15.0 / span, abs=0.5)
    assert sum(share.values()) == pytest.approx(100.0, abs=0.2)


def test_the_demo_and_georef_reports_open_offline_with_every_plot_drawn(demo_run, browser):
    out, _, _ = demo_run
    # track, 3 attitude-error figures, position error, 4 sensor-error figures
    assert_opens_cleanly(out / "report.html", browser, figures=9)
    # the grid map and one camera's sigmas
    assert_opens_cleanly(out / "georef" / "report.html", browser, figures=2)
    assert "href='georef/report.html'" in (out / "report.html").read_text()


def test_track_states_from_the_fixes_the_filter_took():
    class Forward:  # what track_states reads of a ForwardResult
        pass

    t = np.arange(10.0)  # fixes at 0..9 s: 0-3 fixed, 4-5 float, 6 rejected, 7-9 single
    used = GnssSolution(t, np.zeros((10, 3)), np.tile(np.eye(3) * 1e-4, (10, 1, 1)),
                        quality=np.array([1, 1, 1, 1, 2, 2, 2, 5, 5, 5]))
    f = Forward()
    f.measurements = type("M", (), {"kind": np.full(10, POSITION), "source": np.zeros(10, int), "time": t})()
    f.status = np.full(10, USED)
    f.status[6] = REJECTED
    times = np.array([0.5, 4.5, 6.5, 7.2, 8.5, 9.5, 20.0])
    state = track_states(times, used, f, windows=[(9.2, 9.8)])
    names = [TRACK_STATES[s][0] for s in state]
    # 6.5: the last fix taken is 5 (float) 1.5 s before, within 2.5 intervals; 20: 11 s after the last
    assert names == ["fixed", "float", "float", "other", "other", "withheld", "coasting"]


def test_a_page_without_plotly_says_so_and_keeps_its_tables(tmp_path, monkeypatch):
    monkeypatch.setattr(page_module, "plotly_js", lambda: None)
    p = Page("t")
    p.table(("a", "b"), [(1, "<x>")])
    p.figure([{"type": "scatter", "x": [1], "y": [2]}], {"title": "f"})
    p.write(tmp_path / "r.html")
    text = (tmp_path / "r.html").read_text()
    assert "No interactive plots: they need the plotly package" in text and "&lt;x&gt;" in text
    assert "Plotly.newPlot" not in text


def test_plotted_numbers_keep_their_precision_and_gaps():
    assert numbers([243298.4994, np.nan, np.inf]) == [243298.5, None, None]
    assert numbers([1e-4, 2.5e-3]) == [0.0001, 0.0025]
    assert numbers([np.nan]) == [None]
    p = Page("</script>")
    p.figure([{"type": "scatter", "x": [0], "y": [1], "name": "</script><b>"}], {})
    assert "</script><b>" not in p.html().split("<script>")[-1].replace("</script>\n</body>", "")


def test_plotted_numbers_are_rounded_to_the_kept_digit_without_trailing_zeros(monkeypatch):
    """The JSON text of a series: each number within half a unit of its last kept digit of the value
    (7 significant digits of the series' largest magnitude), no trailing zero decimal or bare point, null for
    NaN and inf; the same text from the compiled formatter (numba loaded) and from Python's (not); a page's
    script holds the series' text as it is."""
    import json
    import re
    import sys

    from vanpos.report.page import _json

    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.standard_normal(int(rng.integers(1, 40))) * 10.0 ** int(rng.integers(-9, 18))
        a[rng.random(a.size) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
        series = numbers(a)
        with monkeypatch.context() as m:  # a process without numba: Python's formatting
            m.delitem(sys.modules, "numba")
            assert numbers(a).json == series.json
        values = json.loads(series.json)
        finite = np.isfinite(a)
        assert [v is None for v in values] == list(~finite)
        if not finite.any():
            continue
        top = np.max(np.abs(a[finite]))
        decimals = 6 - int(np.floor(np.log10(top)))
        got = np.array([v for v in values if v is not None], float)
        assert np.all(np.abs(got - a[finite]) <= 0.5 * 10.0 ** -decimals * (1 + 1e-9) + 1e-12 * np.abs(a[finite]))
        assert not re.search(r"\.[0-9]*0(,|])|\.(,|])", series.json), series.json
        assert _json({"y": series}) == '{"y":' + series.json + "}"


def test_plot_data_in_json_has_no_nan_and_keeps_numpy_numbers():
    """The page's plot data: non-finite numbers anywhere (lists, nested, numpy scalars) become null, all-finite
    series go through unchanged, numpy integers and floats are plain numbers, text is kept."""
    import json

    from vanpos.report.page import _json

    value = {"x": [1.0, 2.5, np.float64(3.0)], "y": [1.0, np.nan, np.float64(np.inf)], "n": [np.int64(3), 4],
             "z": [[1.0, np.nan], [np.float32(2.0), -np.inf]], "t": ["NaN", ",NaN,"], "b": (np.bool_(True), 1)}
    assert json.loads(_json(value)) == {"x": [1.0, 2.5, 3.0], "y": [1.0, None, None], "n": [3, 4],
                                        "z": [[1.0, None], [2.0, None]], "t": ["NaN", ",NaN,"], "b": [True, 1]}


def test_log_sections_list_of_dicts_as_rows():
    """A moving start's heading hypotheses (a list of dicts in log.json) are table rows, one per field, not
    a Python repr."""
    from vanpos.report.process_report import _flat

    rows = _flat({"hypotheses": [{"label": "forward", "score": 110929.446, "chosen": False},
                                 {"label": "reversing", "score": 7985.9, "chosen": True}], "ambiguous": False})
    assert rows == [("hypotheses[0].label", "forward"), ("hypotheses[0].score", "110929"),
                    ("hypotheses[0].chosen", "False"), ("hypotheses[1].label", "reversing"),
                    ("hypotheses[1].score", "7985.9"), ("hypotheses[1].chosen", "True"), ("ambiguous", "False")]
    assert _flat({"gyro": [1.5, None, 2]}) == [("gyro", "1.5, , 2")]
