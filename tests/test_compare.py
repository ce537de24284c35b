"""``exohinf compare``: the quick report end to end (files, and its numbers against an
independent recomputation from ``runs.csv`` and a re-simulation), the statistics on hand-made
data, the tunings, and the CasADi model of the NMPC against the Rust model."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import exohinf
import numpy as np
import pytest
from exohinf import compare
from exohinf.__main__ import main
from exohinf.batch import BatchResult

DEG = math.pi / 180


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    assert main(["compare", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


def table(report: str, heading: str) -> list[list[str]]:
    """The rows (cells, bold marks removed) of the first Markdown table after ``heading``,
    without the separator line."""
    lines = report.split(heading, 1)[1].splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    block = []
    for ln in lines[first:]:
        if not ln.startswith("|"):
            break
        block.append([c.strip().strip("*") for c in ln.strip().strip("|").split("|")])
    return [r for r in block if not set("".join(r)) <= set("-")]


def test_quick_report_files_and_numbers(quick: Path) -> None:
    for name in ("report.md", "runs.csv", "summary.csv", "summary_by_scenario.csv", "tunings.json", "config.json", "pareto.png", "montecarlo_boxplots.png"):
        assert (quick / name).stat().st_size > 0, name
    report = (quick / "report.md").read_text(encoding="utf-8")
    for section in ("## Headline", "## Per condition", "## Conclusions", "## Exact configuration", "### Tunings", "![Pareto](pareto.png)"):
        assert section in report
    runs = BatchResult.read_csv(quick / "runs.csv")
    settings = compare.Settings(quick=True).resolved()
    assert settings.scenarios is not None and settings.plants is not None
    n_mc = sum(c.monte_carlo for c in compare.CONDITIONS)
    expected = len(compare.RUST_CONTROLLERS) * len(settings.scenarios) * (len(compare.CONDITIONS) - n_mc + n_mc * settings.plants)
    assert len(runs) == expected
    # Independent recomputation of the headline: per plant, the mean over scenarios of
    # (RMS hip + RMS knee)/2 in degrees, then the mean over plants.
    rows = table(report, "## Headline")
    header, body = rows[0], rows[1:]
    labels = {v.label: k for k, v in compare.CONTROLLERS.items()}
    checked = 0
    for cells in body:
        name = labels[cells[0]]
        for cname, cell in zip(header[1:], cells[1:]):
            sel = (runs["controller"] == name) & (runs["condition"] == cname)
            rms = 0.5 * (runs["rms_error_hip"][sel] + runs["rms_error_knee"][sel]) / DEG
            plants = runs["plant_index"][sel]
            ok = runs["outcome"][sel] == "completed"
            value = np.mean([np.mean(rms[(plants == p) & ok]) for p in np.unique(plants)])
            shown = float(cell.split()[0])
            assert shown == pytest.approx(value, rel=6e-3, abs=6e-7), (name, cname, shown, value)
            if "[" in cell:
                lo, hi = (float(v) for v in re.findall(r"\[([^,]+), ([^\]]+)\]", cell)[0])
                assert lo <= shown <= hi
            checked += 1
    assert checked == len(compare.RUST_CONTROLLERS) * len(compare.CONDITIONS)
    # summary.csv holds the same numbers at full precision.
    summary = BatchResult.read_csv(quick / "summary.csv")
    row = next(r for r in summary.rows() if r["condition"] == "nominal" and r["controller"] == "hinf_ff")
    sel = (runs["controller"] == "hinf_ff") & (runs["condition"] == "nominal")
    assert row["rms_deg"] == pytest.approx(np.mean(0.5 * (runs["rms_error_hip"][sel] + runs["rms_error_knee"][sel]) / DEG), rel=1e-12)
    assert row["peak_hip"] == np.max(runs["peak_torque_hip"][sel])
    # A run of runs.csv is the run exohinf.simulate gives for the same configuration.
    i = int(np.flatnonzero((runs["controller"] == "hinf_ff") & (runs["condition"] == "combined"))[1])
    plants = compare.perturbed_plants(settings.plants, 0.2, 0.1, compare.condition_seed(settings.seed, "combined"))
    p = int(runs["plant_index"][i])
    spec = compare.run_spec("hinf_ff", compare.controller_params(compare.load_tunings(quick / "tunings.json"), "hinf_ff"), runs["scenario"][i], "combined", plants[p], p, int(runs["seed"][i]))
    job = compare.build_job(spec)
    r = exohinf.simulate(exohinf.Exoskeleton(job.plant), job.controller, job.reference, job.duration, estimator=job.estimator, x0=job.x0, x_hat0=job.x_hat0, noise_std=job.noise_std, disturbance=job.disturbance, seed=job.seed)
    m = r.metrics()
    assert runs["rms_error_hip"][i] == m["rms_error"][0] and runs["control_energy"][i] == m["control_energy"]
    # The configuration names the seeds and the versions.
    config = json.loads((quick / "config.json").read_text(encoding="utf-8"))
    assert config["settings"]["seed"] == 2026 and config["settings"]["quick"] is True
    assert "numpy" in config["versions"] and config["timing"]["hinf_ff"]["median_us"] > 0


def test_quick_report_has_the_nmpc_when_casadi_is_there(quick: Path) -> None:
    pytest.importorskip("casadi")
    report = (quick / "report.md").read_text(encoding="utf-8")
    assert "## NMPC (CasADi) on its subset" in report
    nm = BatchResult.read_csv(quick / "nmpc_runs.csv")
    sel = nm["controller"] == "nmpc"
    assert np.count_nonzero(sel) == 1 and nm["outcome"][sel][0] == "completed"
    assert nm["solves"][sel][0] == 110  # one stride (1.09 s) at 100 Hz
    assert 0 < nm["tick_median_us"][sel][0] < 1e5
    assert nm["rms_error_hip"][sel][0] < 0.5 * DEG


def test_statistics_on_hand_made_runs() -> None:
    """Two plants × two scenarios of one controller, and a second controller: the summary by
    hand."""
    e_ref = {k: compare.reference_energy(k) for k in ("setpoint1", "gait_free")}
    cols: dict[str, list] = {k: [] for k in ("controller", "condition", "scenario", "plant_index", "outcome", "rms_error_hip", "rms_error_knee", "max_error_hip", "max_error_knee", "control_energy", "peak_torque_hip", "peak_torque_knee")}
    table_ = [
        ("a", 0, "setpoint1", 1.0, 3.0, 2.0, 50.0),
        ("a", 0, "gait_free", 2.0, 2.0, 20.0, 30.0),
        ("a", 1, "setpoint1", 3.0, 1.0, 1.0, 99.0),
        ("a", 1, "gait_free", 4.0, 4.0, 1.0, 10.0),
        ("b", 0, "setpoint1", 0.5, 0.5, 1.0, 10.0),
        ("b", 0, "gait_free", math.nan, math.nan, 1.0, 10.0),
        ("b", 1, "setpoint1", 0.5, 0.5, 1.0, 10.0),
        ("b", 1, "gait_free", 0.5, 0.5, 1.0, 10.0),
    ]
    for name, plant, sc, hip, knee, mx, peak in table_:
        cols["controller"].append(name)
        cols["condition"].append("mismatch_20")
        cols["scenario"].append(sc)
        cols["plant_index"].append(plant)
        cols["outcome"].append("plant_failed" if math.isnan(hip) else "completed")
        cols["rms_error_hip"].append(hip * DEG)
        cols["rms_error_knee"].append(knee * DEG)
        cols["max_error_hip"].append(mx * DEG)
        cols["max_error_knee"].append(0.0)
        cols["control_energy"].append(e_ref[sc] * 2.0)
        cols["peak_torque_hip"].append(peak)
        cols["peak_torque_knee"].append(30.0)
    res = BatchResult({k: np.array(v, dtype=object if isinstance(v[0], str) else float) for k, v in cols.items()})
    rows = {r["controller"]: r for r in compare.summarize(res, seed=1)}
    a, b = rows["a"], rows["b"]
    # a: plant 0 → mean(2, 2) = 2; plant 1 → mean(2, 4) = 3; mean 2.5.
    assert a["rms_deg"] == pytest.approx(2.5, rel=1e-12) and a["rms_hip_deg"] == pytest.approx(2.5, rel=1e-12)
    assert a["energy_ratio"] == pytest.approx(2.0, rel=1e-12)
    assert a["failures"] == 1 and a["runs"] == 4 and a["max_deg"] == pytest.approx(20.0)  # 20° > 15°
    assert a["peak_hip"] == 99.0 and a["peak_mean"] == pytest.approx(0.5 * (50.0 + 99.0))
    assert 2.0 <= a["rms_lo"] <= 2.5 <= a["rms_hi"] <= 3.0
    # b: the diverged run is a failure and out of the means.
    assert b["failures"] == 1 and b["rms_deg"] == pytest.approx(0.5)
    lo, hi = compare.wilson(1, 4)
    assert (b["failure_rate_lo"], b["failure_rate_hi"]) == (lo, hi)
    assert lo == pytest.approx(0.04558, abs=1e-4) and hi == pytest.approx(0.69936, abs=1e-4)  # textbook values
    p = compare.paired_difference(res, "mismatch_20", "b", "a")
    assert p["plants"] == 2 and p["mean_diff"] == pytest.approx(0.5 * ((0.5 - 2.0) + (0.5 - 3.0)))
    assert p["a_lower"] == 1.0


def test_tunings_are_within_the_budget_and_build() -> None:
    t = compare.load_tunings()
    budget = t["protocol"]["budget_energy"]
    assert budget == pytest.approx(compare.BUDGET_FACTOR * t["protocol"]["design_energy"])
    leg = exohinf.Exoskeleton()
    for name in compare.RUST_CONTROLLERS:
        entry = t["controllers"][name]
        assert entry["feasible"], name
        assert entry["control_energy"] <= budget and entry["peak_torque"][0] < 100 and entry["peak_torque"][1] < 60
        assert entry["params"] == compare.params_from_x(name, entry["x_log10"])
        compare.make_controller(name, entry["params"], leg, compare.LIMITS)
    # The recorded objective is what the tuning case gives now (the code has not drifted).
    name = "computed_torque"
    row = compare._evaluate(name, [np.array(t["controllers"][name]["x_log10"])], None)[0]
    assert row is not None
    j, _, ok = compare._score(row, budget)
    assert ok and j == pytest.approx(t["controllers"][name]["objective_deg"], rel=1e-9)


def test_casadi_model_is_the_rust_model() -> None:
    pytest.importorskip("casadi")
    from exohinf.nmpc import _inverse_dynamics, casadi_dynamics

    params = compare.perturbed_plants(1, 0.3, 0.1, seed=3)[0]
    leg = exohinf.Exoskeleton(params)
    f = casadi_dynamics(params)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.uniform(-2, 2, 4), rng.uniform(-50, 50, 2)
        np.testing.assert_allclose(np.asarray(f(x, u)).ravel(), leg.dynamics(x, u), rtol=1e-12, atol=1e-12)
    q, dq, ddq = rng.uniform(-2, 2, (5, 2)), rng.uniform(-2, 2, (5, 2)), rng.uniform(-9, 9, (5, 2))
    tau = _inverse_dynamics(params, q, dq, ddq)
    for k in range(5):
        np.testing.assert_allclose(tau[k], leg.inverse_dynamics(q[k], dq[k], ddq[k]), rtol=1e-12, atol=1e-12)
