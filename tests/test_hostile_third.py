"""Hostile input, third pass: limits that cannot be meant, nesting, pools, symlinks, names.

Each refusal is one `DOBCError` (library) or exit 2 with one line on stderr (CLI), in
under `FAST` seconds, leaving what it was given as it was. Everything a test needs is
made in its own ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import re
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import dobc
import urdf_factory as factory
from dobc import _validation, cli, sweep
from dobc.errors import InvalidParameterError, ModelError, OutputError, UnknownNameError

#: Every refusal answers within this [s].
FAST = 5.0

#: A study of one short run (a sweep that completes in a few seconds).
SHORT_STUDY = (
    'duration = 0.05\ncontrollers = [["pd_plus", "none"]]\n'
    "omega_scales = [1]\nbandwidth_scales = [1]\n"
)


def _refused(argv: list[str], capfd) -> str:
    """Run ``dobc argv``: exit 2, one line on stderr, no traceback, within `FAST`;
    return that line."""
    capfd.readouterr()
    start = time.perf_counter()
    code = cli.main(argv)
    elapsed = time.perf_counter() - start
    _, err = capfd.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"dobc {argv[0]}: error: "), lines[0]
    assert elapsed < FAST, f"{elapsed:.1f} s"
    return lines[0]


def _arm(limit: str) -> str:
    return factory.robot("arm", *factory.chain("l", "base", [2.0, 1.0], limit=limit))


# ------------------------------------------------------------------ URDF limits
INVERTED = 'lower="3" upper="-3" effort="50" velocity="3"'


def test_an_inverted_position_range_is_refused():
    start = time.perf_counter()
    with pytest.raises(ModelError, match=r"joint 'l_j1' has an inverted position range"
                       r" \(lower = 3 above upper = -3\).*swap them"):  # fmt: skip
        dobc.RobotModel.from_urdf_string(_arm(INVERTED))
    assert time.perf_counter() - start < FAST


def test_an_inverted_position_range_is_refused_by_the_cli(tmp_path, capfd):
    path = tmp_path / "arm.urdf"
    path.write_text(_arm(INVERTED))
    line = _refused(["compare", "--robot", str(path), "--out", str(tmp_path / "o")], capfd)
    assert "inverted position range (lower = 3 above upper = -3)" in line
    assert not (tmp_path / "o").exists()


def test_equal_bounds_and_ordered_ones_still_load():
    for limit in ('lower="0" upper="0" effort="50" velocity="3"', 'lower="-1" upper="1"'
                  ' effort="0" velocity="0"'):  # fmt: skip
        assert dobc.RobotModel.from_urdf_string(_arm(limit)).nv == 2


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("lowerPositionLimit", np.nan, r"lower position limit that is not a number"),
        ("upperPositionLimit", np.nan, r"upper position limit that is not a number"),
        ("effortLimit", np.nan, r"effort limit that is not a number"),
        ("velocityLimit", np.nan, r"velocity limit that is not a number"),
        ("effortLimit", -5.0, r"negative effort limit \(\[-5\.0\]\)"),
        ("velocityLimit", -1.0, r"negative velocity limit"),
        ("lowerPositionLimit", 10.0, r"inverted position range \(lower = 10 above upper = 2\.9"),
    ],
)
def test_a_model_built_in_python_has_its_limits_checked(field, value, message):
    model = dobc.RobotModel.from_urdf_string(
        _arm('lower="-2.9" upper="2.9" effort="50" velocity="3"')
    ).model.copy()
    values = np.array(getattr(model, field))
    values[0] = value
    setattr(model, field, values)
    with pytest.raises(ModelError, match=r"joint 'l_j1' has an? " + message):
        dobc.RobotModel(model, name="arm")


# ------------------------------------------------------------------ nesting
def _sweep_argv(tmp_path: Path, *extra: str) -> list[str]:
    return ["sweep", "--robot", "two_link", "--samples", "1", "--seed", "0", *extra]


@pytest.mark.parametrize("depth", [500, 5000, 100_000])
def test_a_study_toml_nested_past_reading_is_one_line(depth, tmp_path, capfd):
    config = tmp_path / "study.toml"
    config.write_text("duration = 1.0\nx = " + "[" * depth + "]" * depth + "\n")
    argv = _sweep_argv(tmp_path, "--out", str(tmp_path / "o"), "--config", str(config))
    line = _refused(argv, capfd)
    assert "nests arrays or inline tables deeper than can be read" in line
    assert not (tmp_path / "o").exists()


def test_a_study_toml_nested_past_its_format_names_the_key(tmp_path, capfd):
    config = tmp_path / "study.toml"
    deep = "[" * 10 + "1" + "]" * 10
    config.write_text(f"[perturbation]\nmass_scale = {{uniform = [{deep}, 2]}}\n")
    argv = _sweep_argv(tmp_path, "--out", str(tmp_path / "o"), "--config", str(config))
    line = _refused(argv, capfd)
    assert re.search(r"perturbation\.mass_scale\.uniform(\[0\])+ is nested 9 levels deep", line)


def test_a_nested_mapping_is_refused_by_load_study():
    deep: object = 1.0
    for _ in range(50):
        deep = [deep]
    with pytest.raises(InvalidParameterError, match=r"the study config: duration(\[0\])+ is"):
        sweep.load_study("two_link", 1, 0, {"duration": deep})


def test_a_study_json_nested_past_reading_is_refused(tmp_path, capfd):
    old = tmp_path / "old"
    old.mkdir()
    (old / "study.json").write_text(
        '{"format": "dobc-sweep/3", "study": ' + "[" * 100_000 + "]" * 100_000 + "}"
    )
    line = _refused(_sweep_argv(tmp_path, "--out", str(old), "--resume"), capfd)
    assert "is not a dobc study record (nested too deep to read)" in line
    with pytest.raises(InvalidParameterError, match=r"nested too deep to read"):
        sweep.summarize(old)


# ------------------------------------------------------------------ pools
def test_workers_are_capped_at_the_cores_and_it_is_said():
    n = sweep.cores()
    assert 1 <= n <= (os.cpu_count() or 1)
    assert sweep.local_workers(None) == n
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sweep.local_workers(1) == 1  # within the cores: no word
    with pytest.warns(UserWarning, match=rf"--workers 100000 is more than the {n} core\(s\)"):
        assert sweep.local_workers(100_000) == n
    for bad in (0, -3, 2.5, "2", True):
        with pytest.raises(InvalidParameterError, match=r"workers"):
            sweep.local_workers(bad)


@pytest.mark.slow
def test_the_sweep_command_runs_no_more_workers_than_cores(tmp_path, capfd):
    config = tmp_path / "study.toml"
    config.write_text(SHORT_STUDY)
    argv = _sweep_argv(tmp_path, "--out", str(tmp_path / "o"), "--config", str(config))
    capfd.readouterr()
    assert cli.main([*argv, "--workers", "100000"]) == 0
    _, err = capfd.readouterr()
    n = sweep.cores()
    assert f"dobc sweep: warning: --workers 100000 is more than the {n} core(s)" in err
    assert f"to run on {n} local worker(s)" in err


# ------------------------------------------------------------------ symlinks
@pytest.mark.parametrize("name", ["runs.csv", "study.json", ".sweep.lock"])
def test_a_sweep_file_that_is_a_symlink_is_refused_untouched(name, tmp_path, capfd):
    out = tmp_path / "out"
    out.mkdir()
    outside = tmp_path / "outside.txt"
    outside.write_text("not the sweep's\n")
    (out / name).symlink_to(outside)
    for extra in ((), ("--resume",)):
        line = _refused(_sweep_argv(tmp_path, "--out", str(out), *extra), capfd)
        assert f"{out / name}: it is a symlink (to {outside})" in line
    assert outside.read_text() == "not the sweep's\n"
    assert (out / name).is_symlink()
    assert sorted(p.name for p in out.iterdir()) == [name]


def test_sweep_run_refuses_a_symlinked_runs_csv(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "elsewhere.csv").write_text("x\n")
    (out / "runs.csv").symlink_to(tmp_path / "elsewhere.csv")
    study = sweep.load_study("two_link", 1, 0, {"duration": 0.05})
    with pytest.raises(OutputError, match=r"runs\.csv: it is a symlink"):
        sweep.run(study, out, workers=1, resume=True)
    assert (tmp_path / "elsewhere.csv").read_text() == "x\n"


# ------------------------------------------------------------------ names as typed
def test_a_name_is_echoed_as_typed(tmp_path, capfd):
    out = str(tmp_path / "o")
    line = _refused(["compare", "--robot", "two_link", "--payload-frame", "a\\b", "--out", out],
                    capfd)  # fmt: skip
    assert "unknown frame 'a\\b';" in line  # one backslash, not repr's two
    line = _refused(["compare", "--robot", "tw\u00efn_link", "--out", out], capfd)
    assert "unknown example robot 'tw\u00efn_link';" in line


@pytest.mark.parametrize(
    ("name", "shown"),
    [
        ("tip", "'tip'"),
        ("a\\b", "'a\\b'"),
        ("caf\u00e9", "'caf\u00e9'"),
        ("t\udcefp", "'t\\xefp'"),  # a byte the locale could not decode, as typed
        ("a\tb\n", "'a\\tb\\n'"),
        ("it's", "'it's'"),
    ],
)
def test_quoted_names(name, shown):
    assert _validation.quoted(name) == shown
    with pytest.raises(UnknownNameError) as info:
        _validation.names([name], ["base", "tip"] if name != "tip" else ["base"], "frame")
    assert str(info.value) == f"unknown frame {shown}; known: " + (
        "base, tip" if name != "tip" else "base"
    )


def test_study_json_is_read_back_by_its_own_reader(tmp_path):
    """(The refusals above read study.json: a valid one still resumes.)"""
    config = tmp_path / "study.toml"
    config.write_text(SHORT_STUDY)
    study = sweep.load_study("two_link", 1, 0, config)
    out = tmp_path / "o"
    first = sweep.run(study, out, workers=1)
    assert first.recorded == first.total
    assert json.loads((out / "study.json").read_text())["runs"] == first.total
    again = sweep.run(study, out, workers=1, resume=True)
    assert again.new == 0 and again.recorded == first.total


# ------------------------------------------------------------------ deep trees
@pytest.mark.parametrize("depth", [1001, 20_000])
def test_a_chain_deeper_than_pinocchio_reads_is_refused_not_crashed(depth, tmp_path, capfd,
                                                                    monkeypatch):  # fmt: skip
    """Pinocchio's URDF reader recurses once a link: 20 000 links killed the process
    with a segmentation fault. Refused from the text, even with the limits lifted."""
    monkeypatch.setenv("DOBC_ALLOW_LARGE", "1")
    path = tmp_path / "deep.urdf"
    path.write_text(factory.robot("deep", *factory.chain("l", "base", [1.0] * depth)))
    line = _refused(["compare", "--robot", str(path), "--out", str(tmp_path / "o")], capfd)
    assert "its links form a chain 1001 or more deep, past the 1000 dobc reads" in line
    with pytest.raises(ModelError, match=r"MAX_URDF_DEPTH"):
        dobc.RobotModel.from_urdf_string(path.read_text())


def test_a_chain_as_deep_as_allowed_still_loads_its_text(monkeypatch):
    from dobc import _urdf_load

    monkeypatch.setenv("DOBC_ALLOW_LARGE", "1")  # (1000 joints: past the model-size limit)
    text = factory.robot("deep", *factory.chain("l", "base", [1.0] * 1000))
    _urdf_load._check_urdf_text(text, "URDF text")  # (not refused; not built: 1000 joints)
