"""Honest sigmas by default: RTK-like fixes whose stated sigmas are 40 % optimistic and whose errors are
correlated over 10-60 s (as multipath is). With the default model (``gnss_error = "auto"``, what
``vanpos process`` uses) >= 95 % of the N/E/D/roll/pitch/heading errors fall inside 3 sigma, forward and
smoothed, on every seed, at an accuracy within 10 % of the model declared by hand with the true numbers;
without a correlated-error model most fall outside."""

import numpy as np
import pytest

from vanpos.containers import GnssSolution
from vanpos.evaluation import consistency, errors_against_truth
from vanpos.filter.integration import AidingOptions, Antenna, IntegrationOptions, integrate
from vanpos.filter.options import FilterOptions
from vanpos.sim import parse_scenario, simulate
from vanpos.simulated import dataset_inputs

from .conftest import SHORT_VAN_SCENARIO

OPTIMISM = 0.6
"""Stated sigma over the true one (40 % optimistic)."""
TAUS = (10.0, 20.0, 30.0, 60.0)


def _scenario(tau):
    text = SHORT_VAN_SCENARIO.replace('grade = "vg600ca"', 'grade = "tactical"')
    text = text.replace("rate_hz = 1.0\nquality = 4", "rate_hz = 5.0\nquality = 1")
    text = text.replace("sd_white_ned_m = [0.25, 0.25, 0.5]", "sd_white_ned_m = [0.005, 0.005, 0.008]")
    text = text.replace("sd_correlated_ned_m = [0.1, 0.1, 0.2]", "sd_correlated_ned_m = [0.026, 0.026, 0.04]")
    return parse_scenario(text.replace("correlation_time_s = 60.0", f"correlation_time_s = {tau}"))


@pytest.fixture(scope="module")
def runs():
    out = []
    for seed, tau in enumerate(TAUS):
        scenario = _scenario(tau)
        ds = simulate(scenario, np.random.default_rng(100 + seed))
        inputs = dataset_inputs(ds, scenario)
        antennas = [Antenna(a.name, GnssSolution(a.gnss.time, a.gnss.lla, a.gnss.cov_ned * OPTIMISM ** 2, a.gnss.v_n,
                                                 a.gnss.cov_v_ned, a.gnss.quality, a.gnss.n_sat), a.lever_arm_m)
                    for a in inputs.antennas]
        results = {}
        for label, model in (("none", None), ("hand", inputs.gnss_error), ("auto", "auto")):
            options = IntegrationOptions(FilterOptions("full21", model), AidingOptions())
            results[label] = integrate(ds.imu, antennas, inputs.static_windows, inputs.noise, options)
        out.append((tau, ds, inputs, results))
    return out


def test_default_model_is_honest_with_optimistic_correlated_fixes(runs):
    errors = {"hand": [], "auto": []}
    worst = {}
    for tau, ds, inputs, results in runs:
        for label, result in results.items():
            for run, traj in (("forward", result.forward.trajectory), ("smoothed", result.smoothed)):
                moving = traj.time > inputs.static_windows[0][1]
                c = consistency(traj, ds.truth, moving)
                inside = min(v["inside_3sd"] for key in ("position", "attitude") for v in c[key].values())
                worst[(label, run)] = min(worst.get((label, run), 1.0), inside)
                if label in errors and run == "smoothed":
                    err = errors_against_truth(traj, ds.truth)
                    errors[label].append((err["position"][moving], err["attitude"][moving, 2]))
        factors = results["auto"].gnss_scale
        print(f"tau {tau:.0f} s: auto model {results['auto'].gnss_error}, variance factors {factors}")
    for key, value in sorted(worst.items()):
        print(f"{key[0]:>5} {key[1]:>9}: worst fraction inside 3 sigma over N/E/D/roll/pitch/heading and seeds "
              f"{value:.3f}")
    rms = {label: (np.sqrt(np.mean(np.concatenate([p for p, _ in e]) ** 2)),
                   np.degrees(np.sqrt(np.mean(np.concatenate([h for _, h in e]) ** 2)))) for label, e in errors.items()}
    print(f"smoothed RMS position / heading: hand-tuned {rms['hand'][0]:.4f} m / {rms['hand'][1]:.4f} deg, "
          f"default {rms['auto'][0]:.4f} m / {rms['auto'][1]:.4f} deg")
    assert worst[("auto", "forward")] >= 0.95 and worst[("auto", "smoothed")] >= 0.95
    assert worst[("none", "smoothed")] < 0.8  # what the default replaced
    assert rms["auto"][0] <= 1.10 * rms["hand"][0] and rms["auto"][1] <= 1.10 * rms["hand"][1]


@pytest.mark.parametrize("stated, adapted", [(0.2, True), (2.0, False)])
def test_white_sigmas_scaled_up_by_the_evidence_never_down(short_van_scenario, stated, adapted):
    """DGPS-like white fixes (0.25 m) stated 5 times too small: the innovations scale their white part up
    and the sigmas come out honest; stated twice too large (cautious): nothing is scaled."""
    text = SHORT_VAN_SCENARIO.replace("sd_correlated_ned_m = [0.1, 0.1, 0.2]", "sd_correlated_ned_m = [0.0, 0.0, 0.0]")
    scenario = parse_scenario(text)
    ds = simulate(scenario, np.random.default_rng(5))
    inputs = dataset_inputs(ds, scenario)
    antennas = [Antenna(a.name, GnssSolution(a.gnss.time, a.gnss.lla, a.gnss.cov_ned * stated ** 2, a.gnss.v_n,
                                             a.gnss.cov_v_ned, a.gnss.quality, a.gnss.n_sat), a.lever_arm_m)
                for a in inputs.antennas]
    out = {}
    for adapt in (False, True):
        options = IntegrationOptions(FilterOptions("full21", "auto"), AidingOptions(adapt_gnss=adapt))
        result = integrate(ds.imu, antennas, inputs.static_windows, inputs.noise, options)
        traj = result.smoothed
        c = consistency(traj, ds.truth, traj.time > inputs.static_windows[0][1])
        out[adapt] = (result, min(v["inside_3sd"] for v in c["position"].values()))
    result, inside = out[True]
    print(f"stated x{stated}: factors {result.gnss_scale}; worst position fraction inside 3 sigma "
          f"{out[False][1]:.3f} without the evidence, {inside:.3f} with it")
    if adapted:
        factor = result.gnss_scale["primary position"][4]
        assert factor > 2.0 and inside >= 0.95 and out[False][1] < 0.95
    else:
        assert result.gnss_scale == {}
        np.testing.assert_array_equal(result.smoothed.lla, out[False][0].smoothed.lla)
