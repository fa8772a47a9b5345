"""`dobc bench`: it runs, and writes the issue's JSON schema (no timing is asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from dobc import _bench_lockstep, _jit, bench

ROBOT_KEYS = {
    "robot",
    "nv",
    "floor_step_us",
    "controller_step_us",
    "sim_step_us",
    "sim_floor_us",
    "realtime_factor",
}
CONTROLLER_KEYS = ["paper", "damped_dob", "computed_torque", "pd_plus"]


def _positive(x: object) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


def check_schema(data: dict, robots: list[str]) -> None:
    assert list(data) == ["robots"]
    assert [r["robot"] for r in data["robots"]] == robots
    for r in data["robots"]:
        assert set(r) == ROBOT_KEYS
        assert isinstance(r["nv"], int) and r["nv"] > 0
        assert list(r["controller_step_us"]) == CONTROLLER_KEYS
        for key in ("floor_step_us", "sim_step_us", "sim_floor_us", "realtime_factor"):
            assert _positive(r[key]), (key, r[key])
        for name, t in r["controller_step_us"].items():
            assert _positive(t), (name, t)
            assert _positive(t / r["floor_step_us"])
        assert _positive(r["sim_step_us"] / r["sim_floor_us"])


def test_bench_on_two_link_gives_the_schema_and_a_table():
    (res,) = bench.bench(["two_link"], quick=True)
    check_schema(bench.to_json([res]), ["two_link"])
    assert res.aba_calls == 16  # RK4, 4 substeps at 1 kHz
    assert res.sim_floor_us == pytest.approx(res.floor_step_us + 16 * res.aba_us)
    assert all(res.extra["fast_path"].values())  # every timed step is the preallocated one
    table = bench.markdown([res])
    assert "| two_link | 2 |" in table
    for name, obs in bench.CONTROLLERS:
        assert f"{name}+{obs}" in table  # says which observer each controller uses
    for what in ("step", "floor"):  # single-call percentiles, in order
        lat = res.latency_us[what]
        assert list(lat) == ["p50", "p99", "p99.9", "max"]
        assert 0 < lat["p50"] <= lat["p99"] <= lat["p99.9"] <= lat["max"], (what, lat)
    assert "| two_link | 2 | step |" in table and "| two_link | 2 | floor |" in table
    if _bench_lockstep.available():  # many runs in lockstep: per run-period, beside (c), (d)
        lk = res.lockstep
        assert lk["runs"] == 4 and _positive(lk["lockstep_us"]) and _positive(lk["aba_parallel_us"])
        assert "Many runs in lockstep" in table and "| two_link | 2 | 4 |" in table
    if _jit.enabled():  # the compiled steps, and the numpy ones beside them
        assert res.backend == "numba" and "numba arithmetic" in table
        assert list(res.numpy_controller_step_us) == CONTROLLER_KEYS
        assert all(_positive(t) for t in res.numpy_controller_step_us.values())
        assert "| two_link | 2 |" in table.split("numpy calls instead")[1]
    else:
        assert res.backend == "numpy" and not res.numpy_controller_step_us


def test_bench_without_numba_times_the_numpy_step(monkeypatch):
    monkeypatch.setenv(_jit.ENV, "numpy")
    (res,) = bench.bench(["two_link"], quick=True)
    assert res.backend == "numpy" and not res.numpy_controller_step_us
    assert "numpy arithmetic" in bench.markdown([res])


def test_cli_writes_the_json(tmp_path):
    out = tmp_path / "sub" / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "dobc", "bench", "--robots", "two_link", "--quick", "--json", out],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "c/d" in proc.stdout and "| two_link |" in proc.stdout
    check_schema(json.loads(out.read_text()), ["two_link"])


def test_cli_refuses_an_unknown_robot_before_running(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "dobc", "bench", "--robots", "two_link,r2d2", "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert "unknown example robot 'r2d2'" in proc.stderr and "panda" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert "| two_link |" not in proc.stdout  # nothing was measured
