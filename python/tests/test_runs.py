"""Simulation, checks, certificates, sweeps and excitation design from Python: the same
numbers and fields as the command line's files."""

import json
import os
import subprocess
import threading
import time
import _thread

import numpy as np
import pytest

import auv

SHORT_IDEAL = {"base": "paper-ideal", "duration": 5.0}


def test_simulate_returns_arrays_and_the_summary():
    run = auv.simulate(SHORT_IDEAL)
    assert run.t.shape == (501,) and run.t[-1] == 5.0
    assert run.eta.shape == run.nu.shape == run.tau.shape == run.eta_d.shape == (501, 6)
    assert run.theta_hat is None
    assert run.summary["scenario"]["name"] == "paper-ideal"
    assert run.summary["output_rows"] == 501
    assert np.array_equal(run.column("psi"), run.eta[:, 5])
    df = run.to_pandas()
    assert list(df.columns) == run.columns and len(df) == 501
    again = auv.simulate(auv.Scenario(SHORT_IDEAL))
    assert np.array_equal(again.data, run.data)  # deterministic


def test_adaptive_run_has_estimates_and_progress_is_reported():
    seen = []
    run = auv.simulate({"base": "paper-adaptive", "duration": 3.0}, progress=lambda t, d: seen.append((t, d)))
    assert run.theta_hat.shape == (301, 22) and run.parameter_names[0] == "m11"
    assert seen and seen[-1] == (3.0, 3.0)
    # the last row's estimates are the summary's final estimates, exactly
    finals = [p["final_estimate"] for p in run.summary["adaptive"]["parameters"]]
    assert run.theta_hat[-1].tolist() == finals


def test_ctrl_c_stops_a_simulation_with_keyboard_interrupt():
    # a signal arriving while the run is in Rust: the next progress check raises it
    timer = threading.Timer(0.3, _thread.interrupt_main)
    timer.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        auv.simulate({"base": "paper-adaptive", "duration": 100000.0, "output_interval": 1.0})
    timer.cancel()
    assert time.monotonic() - start < 30.0


def test_bad_scenarios_raise_value_error_naming_the_field():
    with pytest.raises(ValueError, match="field `duration`"):
        auv.simulate({"base": "paper-ideal", "duration": -1.0})
    with pytest.raises(ValueError, match="not a built-in scenario"):
        auv.simulate("no-such-scenario.toml")
    with pytest.raises(ValueError, match="TOML has no null"):
        auv.simulate({"base": "paper-ideal", "duration": None})


def test_a_diverging_run_raises_simulation_error_with_the_time():
    s = {"base": "paper-ideal", "duration": 50.0, "integrator": {"method": "rk4", "step": 2.0}}
    with pytest.raises(auv.SimulationError, match=r"t = "):
        auv.simulate(s)


def test_check_returns_the_report_fields():
    report = auv.check("remus")
    assert report.passed and "all checks passed" in repr(report)
    assert report.model == "remus"
    assert report.keys() == ["file", "model", "properties", "unidentifiable", "regressor_rank", "samples", "seed"]
    assert report.properties and all(p.passed for p in report.properties)
    assert [p.id for p in report.properties] == [
        "inertia_spd",
        "coriolis_skew",
        "damping_psd",
        "rotation_orthogonal",
        "euler_rate_inverse",
        "linear_in_theta",
        "regressor_identity",
        "skew_coupling_cancels",
    ]
    cli = os.environ.get("AUV_BIN")
    if cli:  # the same JSON as the command line's, field for field
        out = subprocess.run([cli, "check", "--model", "remus", "--json"], capture_output=True, check=True)
        assert json.loads(out.stdout) == report.to_dict()


def test_certify_returns_certificate_fields_and_a_one_line_verdict():
    cert = auv.certify(SHORT_IDEAL)
    assert cert.proved
    assert repr(cert).startswith("paper-ideal lambda1: certified")
    assert cert.scenario == "paper-ideal"
    assert cert.rate == "lambda1"
    assert cert.certified_rate == pytest.approx(0.1, rel=1e-6)
    assert isinstance(cert.observed, auv.Record)
    assert cert.observed.endpoint_rate > 0.05
    assert "certified_rate" in cert.keys() and cert.to_dict()["scenario"] == "paper-ideal"
    with pytest.raises(AttributeError, match="no field 'nope'"):
        _ = cert.nope


def test_certify_with_a_mismatch_box_adds_the_robust_tube():
    cert = auv.certify(SHORT_IDEAL, mismatch=(1.0, []))
    tube = cert.robust_tube
    assert tube.status == "proved" and cert.proved
    names = [p.name for p in tube.box.parameters]
    assert len(names) == 22 and names[0] == "m11"
    m11 = tube.box.parameters[0]
    assert m11.lo == pytest.approx(0.99 * m11.design) and m11.hi == pytest.approx(1.01 * m11.design)
    assert 0.0 < tube.position_error_bound < 10.0


SWEEP_PLAN = """
name = "py"
base = "paper-ideal"
samples = 4
seed = 5
[scenario]
duration = 2.0
[[vary.plant]]
parameters = ["m11", "d11"]
distribution = "uniform"
relative = 0.2
"""


def test_sweep_gives_the_parquet_table_whatever_the_thread_count(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(SWEEP_PLAN)
    df = auv.sweep(plan, threads=1)
    assert len(df) == 4 and list(df["sample"]) == [0, 1, 2, 3]
    assert set(df["status"]) <= {"ok", "left_region", "diverged"}
    two = auv.sweep(plan, threads=2)
    assert df.equals(two)
    pa = pytest.importorskip("pyarrow")
    table = auv.sweep(plan, threads=2, arrow=True)
    assert isinstance(table, pa.Table) and table.column_names == list(df.columns)
    assert table.num_rows == 4


def test_excite_refuses_an_ideal_scenario():
    with pytest.raises(ValueError, match="adaptive law"):
        auv.excite(SHORT_IDEAL)
    with pytest.raises(ValueError, match="one per axis"):
        auv.excite("paper-adaptive", amplitudes=[1.0])


def _cli(*args: str) -> subprocess.CompletedProcess:
    cli = os.environ.get("AUV_BIN")
    if not cli:
        pytest.skip("AUV_BIN is not set (cargo test sets it to the binary it built: tests/cli/main.rs)")
    return subprocess.run([cli, *args], capture_output=True, check=True)


WALL_TIME = ("wall", "solve_seconds")  # the reports' wall-time fields: wall_*, solve_seconds


def _without_wall_time(path) -> dict:
    data = json.loads(path.read_text())

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if not k.startswith(WALL_TIME)}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip(data)


def test_files_equal_the_command_lines_byte_for_byte(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text('base = "paper-adaptive"\nduration = 3.0\n')
    _cli("simulate", str(scenario), "--out", str(tmp_path / "cli-sim"))
    auv.simulate(scenario).write(tmp_path / "py-sim")
    for f in ("timeseries.csv", "convergence.csv"):
        assert (tmp_path / "py-sim" / f).read_bytes() == (tmp_path / "cli-sim" / f).read_bytes(), f
    assert _without_wall_time(tmp_path / "py-sim" / "summary.json") == _without_wall_time(
        tmp_path / "cli-sim" / "summary.json"
    )

    ideal = tmp_path / "ideal.toml"
    ideal.write_text('base = "paper-ideal"\nduration = 5.0\n')
    _cli("certify", "--scenario", str(ideal), "--out", str(tmp_path / "cli-cert"))
    auv.certify(ideal).write(tmp_path / "py-cert")
    cli_dir = tmp_path / "cli-cert" / "paper-ideal"
    assert _without_wall_time(tmp_path / "py-cert" / "certificate.json") == _without_wall_time(
        cli_dir / "certificate.json"
    )

    plan = tmp_path / "plan.toml"
    plan.write_text(SWEEP_PLAN)
    _cli("sweep", "--quiet", "--out", str(tmp_path / "cli-sweep"), str(plan))
    auv.sweep(plan, threads=2, parquet=tmp_path / "py.parquet")
    assert (tmp_path / "py.parquet").read_bytes() == (tmp_path / "cli-sweep" / "sweep.parquet").read_bytes()


def test_sweep_reports_progress_and_stops_on_ctrl_c(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(SWEEP_PLAN)
    seen = []
    auv.sweep(plan, threads=1, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (4, 4)
    long = tmp_path / "long.toml"
    long.write_text(SWEEP_PLAN.replace("samples = 4", "samples = 2000"))
    timer = threading.Timer(0.5, _thread.interrupt_main)
    timer.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        auv.sweep(long, threads=2)
    timer.cancel()
    assert time.monotonic() - start < 20.0
