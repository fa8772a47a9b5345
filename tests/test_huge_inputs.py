"""Huge models and huge runs: refused in one line, fast, before the work that cannot fit.

A URDF of 3000 joints is refused from its parsed model (`dobc.limits.MAX_MODEL_BYTES`,
about 32·nv³ bytes a Pinocchio Data) before any Data is made. A run past `dobc.limits` is
refused from the arguments and nv — and, where the true plant's viscous damping sets the
substeps, from its stable step — before the true plant, the gains and the controllers are
built. A payload beyond the arm's range names its argument. With ``DOBC_ALLOW_LARGE=1`` a
run the machine cannot hold is one line ("out of memory"), not a traceback: the
allocation is made to fail here, nothing of that size is asked for.

`CLI_ROWS` are command lines: each must exit 2 with one line on stderr starting with
``dobc <command>: error:`` that matches its message, no traceback, in under 5 s, and
leave no output behind. `API_ROWS` are library calls: each must raise the `DOBCError`
named, with the message, in under 5 s. Each row may forbid functions (called: the test
fails) to show the refusal comes before them. The URDFs are written into each test's
``tmp_path`` (`urdf_factory`).
"""

from __future__ import annotations

import dataclasses
import importlib
import re
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import dobc
import urdf_factory as uf
from dobc import _urdf_load, cli, limits, scenarios, sizing
from dobc import two_link as tl
from dobc.errors import InvalidParameterError, TooLargeError

compare_module = importlib.import_module("dobc.compare")
simulate_module = importlib.import_module("dobc.simulate")  # (dobc.simulate: the function)

#: Every refusal answers within this [s].
FAST = 5.0

#: What numpy says when an allocation of a 1e6 s run at 0.1 ms fails.
NUMPY_149_GIB = (
    "Unable to allocate 149. GiB for an array with shape (10000000001, 2) and data type float64"
)


# ------------------------------------------------------------------ the URDFs
def _chain(n: int) -> str:
    """``n`` revolute joints in a chain, 1 kg links (about 350 bytes a joint)."""
    return uf.robot(f"chain{n}", *uf.chain("l", "base", [1.0] * n))


def _stiff_wrist() -> str:
    """A 4-DOF arm whose wrist, 1e-7 kg·m² about its axis, has a URDF damping of
    1000 N·m·s/rad: with ``urdf_dynamics`` its stable RK4 step is about 1e-10 s."""
    parts = uf.chain("l", "base", [5.0, 3.0, 1.0])
    parts += [
        uf.link("wrist", 0.01, com="0 0 0.01", inertia=1e-7),
        uf.joint("wrist_j", "l3", "wrist", axis="0 0 1", extra='<dynamics damping="1000"/>'),
    ]
    return uf.robot("stiff_wrist", *parts)


def _star(n: int) -> str:
    """``n`` revolute joints all on the base (a tree one link deep)."""
    parts = []
    for k in range(1, n + 1):
        parts += [uf.link(f"s{k}", 1.0), uf.joint(f"s_j{k}", "base", f"s{k}", axis="0 0 1")]
    return uf.robot(f"star{n}", *parts)


URDFS: dict[str, Callable[[], str]] = {
    "chain3000": lambda: _chain(3000),
    "star3000": lambda: _star(3000),
    "chain20": lambda: _chain(20),
    "stiff": _stiff_wrist,
}


def _write(tmp: Path, name: str) -> Path:
    path = tmp / f"{name}.urdf"
    if not path.exists():
        path.write_text(URDFS[name]())
    return path


# ------------------------------------------------------------------ forbidden calls
#: What a row may forbid: (owner, attribute) of a function that must not be called.
FORBID: dict[str, tuple[object, str]] = {
    "createData": (pin.Model, "createData"),
    "perturbed": (dobc.RobotModel, "perturbed"),
    "plant": (dobc.Plant, "__init__"),
    "arm_size": (sizing, "arm_size"),
    "make_controller": (compare_module, "make_controller"),
}


def _forbid(monkeypatch: pytest.MonkeyPatch, names: tuple[str, ...]) -> None:
    for name in names:
        owner, attr = FORBID[name]

        def called(*_a: object, _name: str = name, **_k: object) -> None:
            raise AssertionError(f"{_name} was called before the refusal")

        monkeypatch.setattr(owner, attr, called)


def _out_of_memory(message: str = "") -> Callable[..., None]:
    def fail(*_a: object, **_k: object) -> None:
        raise MemoryError(message) if message else MemoryError()

    return fail


class _NumpyWithoutTheMemory:
    """numpy, as `dobc.simulate` sees it on a machine that cannot hold a record of more
    than a billion rows: ``empty`` raises what numpy raises then (nothing is allocated)."""

    def __getattr__(self, name: str) -> object:
        return getattr(np, name)

    @staticmethod
    def empty(shape: tuple[int, ...], *args: object, **kwargs: object) -> np.ndarray:
        if shape[0] > 10**9:
            raise MemoryError(NUMPY_149_GIB)
        return np.empty(shape, *args, **kwargs)


#: Allocations a row makes fail (the shape of what numpy or Boost raise).
FAIL = {
    "createData": lambda mp: mp.setattr(pin.Model, "createData", _out_of_memory()),
    "arm_size": lambda mp: mp.setattr(
        sizing,
        "arm_size",
        _out_of_memory(
            "Unable to allocate 7.45 GiB for an array with shape (1000, 1000, 1000) and data"
            " type float64"
        ),
    ),
    "record": lambda mp: mp.setattr(simulate_module, "np", _NumpyWithoutTheMemory()),
}


# ------------------------------------------------------------------ CLI rows
@dataclass(frozen=True)
class Cli:
    """A command line; ``{chain3000}``, ``{star3000}``, ``{chain20}``, ``{stiff}`` (URDFs
    written into the test's folder) and ``{tmp}`` (that folder) are filled in."""

    id: str
    args: tuple[str, ...]
    message: str
    forbid: tuple[str, ...] = ()
    fail: str = ""  # a key of FAIL: an allocation made to raise MemoryError
    allow_large: bool = False  # DOBC_ALLOW_LARGE=1
    config: str | None = None  # written to {tmp}/study.toml


MODEL_SIZE = (
    r"robot 'chain3000' has 3000 degrees of freedom: each Pinocchio Data of its model would"
    r" take about 805 GiB \(32·nv³ bytes\), more than the limit of 1 GiB"
    r" \(dobc\.limits\.MAX_MODEL_BYTES, at most 322 degrees of freedom\); set"
    r" DOBC_ALLOW_LARGE=1 to load it anyway$"
)
STIFF = (
    r"each run of the scenario \(RK4 steps of 1\.\d+e-10 s, the longest stable under the"
    r" true plant's viscous damping, Plant\.max_stable_step; .*--no-friction.*\) would take"
    r" \d\.\d+e\+09 plant steps \(duration / dt = 1 / 0\.001 × \d+ substeps\), more than the"
    r" limit of 1e\+08 \(dobc\.limits\.MAX_PLANT_STEPS\)"
)
RECORD_NV = (
    r"each run of the scenario would record 2e\+06 rows of 20 joints, about 2\.98 GiB, more"
    r" than the limit of 2 GiB \(dobc\.limits\.MAX_RECORDED_BYTES\)"
)
OUT = ("--out", "{tmp}/out")
BIG = ("--robot", "{chain3000}")
SWEEP = ("sweep", "--samples", "1", "--seed", "0", *OUT)
BEFORE_THE_PLANT = ("perturbed", "plant", "make_controller")

CLI_ROWS = [
    # a model too large to hold: refused from the parsed model, no Pinocchio Data made
    Cli("compare_3000_joints", ("compare", *BIG, *OUT), MODEL_SIZE, forbid=("createData",)),
    Cli("animate_3000_joints", ("animate", *BIG, "--out", "{tmp}/a.html"), MODEL_SIZE,
        forbid=("createData",)),
    Cli("sweep_3000_joints", (*SWEEP, *BIG), MODEL_SIZE, forbid=("createData",)),
    Cli("bench_3000_joints", ("bench", "--robots", "{chain3000}", "--quick"), MODEL_SIZE,
        forbid=("createData",)),
    Cli("compare_3000_joints_one_locked",
        ("compare", *BIG, *OUT, "--locked-joints", "l_j3000"), MODEL_SIZE,
        forbid=("createData",)),
    # runs whose size follows from the arguments and nv: refused before the arm is sized
    Cli("compare_record_past_2_gib", ("compare", "--robot", "{chain20}", *OUT, "--duration",
        "2e3"), RECORD_NV, forbid=("arm_size", *BEFORE_THE_PLANT)),
    Cli("animate_record_past_2_gib", ("animate", "--robot", "{chain20}", "--out",
        "{tmp}/a.html", "--duration", "2e3"), RECORD_NV, forbid=("arm_size", *BEFORE_THE_PLANT)),
    Cli("sweep_record_past_2_gib", (*SWEEP, "--robot", "{chain20}", "--config",
        "{tmp}/study.toml"), RECORD_NV, forbid=("arm_size", *BEFORE_THE_PLANT),
        config="duration = 2e3\n"),
    # substeps set by a stiff true plant: refused from its stable step, before it is built
    Cli("compare_stiff_plant", ("compare", "--robot", "{stiff}", "--urdf-dynamics",
        "--duration", "1", *OUT), STIFF, forbid=BEFORE_THE_PLANT),
    Cli("animate_stiff_plant", ("animate", "--robot", "{stiff}", "--urdf-dynamics",
        "--duration", "1", "--out", "{tmp}/a.html"), STIFF, forbid=BEFORE_THE_PLANT),
    # a payload out of the arm's range: named, with its range, before the true plant
    Cli("compare_payload_1e300_two_link", ("compare", "--robot", "two_link", *OUT,
        "--payload", "1e300"),
        r"payload_kg \(CLI: --payload\) must be between 0 and 1e\+03 kg \(1000 × the 1 kg"
        r" the joints of 'two_link_nominal' move\), got 1e\+300 kg",
        forbid=("perturbed", "plant")),
    Cli("compare_payload_1e300_urdf", ("compare", "--robot", "{chain20}", *OUT, "--payload",
        "1e300"), r"payload_kg \(CLI: --payload\) must be between 0 and 2e\+04 kg .*got"
        r" 1e\+300 kg", forbid=("arm_size", "perturbed", "plant")),
    Cli("compare_payload_1e5_urdf", ("compare", "--robot", "{chain20}", *OUT, "--payload",
        "1e5"), r"must be between 0 and 2e\+04 kg .*got 1e\+05 kg", forbid=("arm_size",)),
    # opted in past the limits, more than the machine holds: one line, exit 2
    Cli("compare_3000_joints_allowed_out_of_memory", ("compare", "--robot", "{star3000}", *OUT),
        r"^dobc compare: error: out of memory: an allocation failed \(asked for by"
        r" dobc\.[\w.]+\); the run is too large for this machine$",
        fail="createData", allow_large=True),
    Cli("compare_allocation_out_of_memory", ("compare", "--robot", "{chain20}", *OUT),
        r"^dobc compare: error: out of memory: Unable to allocate 7\.45 GiB for an array with"
        r" shape \(1000, 1000, 1000\) and data type float64 \(asked for by"
        r" dobc\.scenarios\.make_scenario\); the run is too large for this machine$",
        fail="arm_size"),
]  # fmt: skip


def _fill(arg: str, tmp: Path) -> str:
    for name in URDFS:
        if "{" + name + "}" in arg:
            arg = arg.replace("{" + name + "}", str(_write(tmp, name)))
    return arg.replace("{tmp}", str(tmp))


def _run_cli(argv: list[str], capfd: pytest.CaptureFixture[str]) -> tuple[int, list[str], float]:
    capfd.readouterr()
    start = time.perf_counter()
    code = cli.main(argv)
    elapsed = time.perf_counter() - start
    _, err = capfd.readouterr()
    return code, [line for line in err.splitlines() if line.strip()], elapsed


@pytest.mark.parametrize("row", CLI_ROWS, ids=[r.id for r in CLI_ROWS])
def test_cli_refuses_huge_input_in_one_line(row: Cli, tmp_path, capfd, monkeypatch):
    monkeypatch.delenv(limits.ALLOW_LARGE_ENV, raising=False)
    if row.allow_large:
        monkeypatch.setenv(limits.ALLOW_LARGE_ENV, "1")
    if row.config is not None:
        (tmp_path / "study.toml").write_text(row.config)
    argv = [_fill(a, tmp_path) for a in row.args]
    _forbid(monkeypatch, row.forbid)
    if row.fail:
        FAIL[row.fail](monkeypatch)
    code, lines, elapsed = _run_cli(argv, capfd)
    assert code == 2, (code, lines)
    assert not any("Traceback" in line for line in lines), lines
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"dobc {argv[0]}: error: "), lines[0]
    assert re.search(row.message, lines[0]), (row.message, lines[0])
    assert elapsed < FAST, f"{elapsed:.1f} s"
    assert not (tmp_path / "out").exists() and not (tmp_path / "a.html").exists()


def test_cli_out_of_memory_allocating_the_record_is_one_error_line(tmp_path, capfd, monkeypatch):
    """Opted in past the limits, a 1e6 s run at 0.1 ms asks numpy for 149 GiB: the last
    line says so and what asked for it (the progress line before it is the run's)."""
    monkeypatch.setenv(limits.ALLOW_LARGE_ENV, "1")
    FAIL["record"](monkeypatch)
    argv = ["compare", "--robot", "two_link", "--out", str(tmp_path / "out"), "--duration",
            "1e6", "--dt", "1e-4"]  # fmt: skip
    code, lines, elapsed = _run_cli(argv, capfd)
    assert code == 2, lines
    assert not any("Traceback" in line for line in lines), lines
    errors = [line for line in lines if line.startswith("dobc compare: error: ")]
    assert errors == lines[-1:], lines
    assert errors[0] == (
        "dobc compare: error: out of memory: the run's record of 1e+10 rows of 2 joints"
        f" could not be allocated ({NUMPY_149_GIB}); the run is too large for this machine:"
        " shorten it or lengthen dt"
    )
    assert elapsed < FAST and not (tmp_path / "out").exists()


# ------------------------------------------------------------------ API rows
@dataclass(frozen=True)
class Api:
    id: str
    call: Callable[[Path], object]  # (tmp_path) -> anything
    error: type
    message: str
    forbid: tuple[str, ...] = ()
    fail: str = ""
    allow_large: bool = False


def _scenario(tmp: Path, name: str, **kw: object) -> scenarios.Scenario:
    return scenarios.make_scenario(_write(tmp, name), **kw)


def _stiff_comparison(tmp: Path, **kw: object) -> object:
    """A stiff scenario that passes at 10 ms, compared over 1 s."""
    sc = _scenario(tmp, "stiff", urdf_dynamics=True, duration=0.01)
    return compare_module.compare(dataclasses.replace(sc, duration=1.0), **kw)


def _long_continuous(_tmp: Path) -> object:
    sc = scenarios.make_scenario("two_link")
    return compare_module.compare(dataclasses.replace(sc, duration=1e7), mode="continuous")


def _huge_run(_tmp: Path) -> object:
    arm = dobc.RobotModel.from_urdf(tl.urdf_path("nominal"))
    ctrl = dobc.DampedDOBController(arm, 100.0, 20.0, observer_bandwidth=10.0)
    return dobc.simulate(arm, ctrl, tl.paper_reference(), 1e6, mode="sampled", dt=1e-4)


MODEL_SIZE_API = r"3000 degrees of freedom: .*about 805 GiB .*dobc\.limits\.MAX_MODEL_BYTES"

API_ROWS = [
    Api("from_urdf_3000_joints", lambda t: dobc.RobotModel.from_urdf(_write(t, "chain3000")),
        TooLargeError, MODEL_SIZE_API, forbid=("createData",)),
    Api("from_urdf_3000_joints_massless_refused", lambda t: dobc.RobotModel.from_urdf(
        _write(t, "chain3000"), massless="refuse"),
        TooLargeError, MODEL_SIZE_API, forbid=("createData",)),
    Api("from_urdf_string_3000_joints", lambda t: dobc.RobotModel.from_urdf_string(
        _chain(3000), massless="lock"), TooLargeError, MODEL_SIZE_API, forbid=("createData",)),
    Api("robot_model_of_3000_joints", lambda t: dobc.RobotModel(
        pin.buildModelFromXML(_chain(3000))), TooLargeError, MODEL_SIZE_API,
        forbid=("createData",)),
    Api("load_robot_3000_joints", lambda t: scenarios.load_robot(_write(t, "chain3000")),
        TooLargeError, MODEL_SIZE_API, forbid=("createData",)),
    Api("make_scenario_record_past_2_gib", lambda t: _scenario(t, "chain20", duration=2e3),
        TooLargeError, r"would record 2e\+06 rows of 20 joints", forbid=("arm_size", "plant")),
    Api("make_scenario_stiff_plant", lambda t: _scenario(t, "stiff", urdf_dynamics=True,
        duration=1.0), TooLargeError, r"RK4 steps of 1\.\d+e-10 s.*\d\.\d+e\+09 plant steps",
        forbid=("perturbed", "plant")),
    Api("compare_stiff_scenario", _stiff_comparison, TooLargeError,
        r"^each run \(RK4 steps of 1\.\d+e-10 s.* would take \d\.\d+e\+09 plant steps",
        forbid=("make_controller",)),
    Api("compare_continuous_1e7_s", _long_continuous, TooLargeError,
        r"each run would take 1e\+10 plant steps \(duration / record_dt = 1e\+07 / 0\.001\)",
        forbid=("make_controller",)),
    Api("make_scenario_payload_1e300", lambda t: scenarios.make_scenario(
        "two_link", payload_kg=1e300), InvalidParameterError,
        r"payload_kg \(CLI: --payload\) must be between 0 and 1e\+03 kg", forbid=("perturbed",)),
    Api("perturbed_payload_1e300", lambda t: dobc.RobotModel.from_urdf(
        tl.urdf_path("nominal")).perturbed(payload_kg=1e300), InvalidParameterError,
        r"^payload_kg must be between 0 and 1e\+03 kg \(1000 × the 1 kg the joints of"
        r" 'two_link_nominal' move\), got 1e\+300 kg: heavier, the arm's mass matrix is too"
        r" ill-conditioned to simulate$"),
    Api("simulate_record_out_of_memory", _huge_run, TooLargeError,
        r"^out of memory: the run's record of 1e\+10 rows of 2 joints could not be allocated"
        r" \(Unable to allocate 149\. GiB for an array with shape \(10000000001, 2\)",
        fail="record", allow_large=True),
]  # fmt: skip


@pytest.mark.parametrize("row", API_ROWS, ids=[r.id for r in API_ROWS])
def test_api_refuses_huge_input_with_a_dobc_error(row: Api, tmp_path, monkeypatch):
    monkeypatch.delenv(limits.ALLOW_LARGE_ENV, raising=False)
    if row.allow_large:
        monkeypatch.setenv(limits.ALLOW_LARGE_ENV, "1")
    _forbid(monkeypatch, row.forbid)
    if row.fail:
        FAIL[row.fail](monkeypatch)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dobc.DOBCStabilityWarning)
        with pytest.raises(row.error, match=row.message) as info:
            row.call(tmp_path)
    assert isinstance(info.value, dobc.DOBCError)
    assert time.perf_counter() - start < FAST


# ------------------------------------------------------------------ the limits themselves
@pytest.mark.parametrize(("n", "refused"), [(300, False), (322, False), (323, True)])
def test_the_model_limit_admits_a_300_joint_chain(n, refused, monkeypatch):
    """The check reads nv from the parsed model (no Data): 322 degrees of freedom is the
    most `MAX_MODEL_BYTES` admits, 300 well within it."""
    monkeypatch.delenv(limits.ALLOW_LARGE_ENV, raising=False)
    _forbid(monkeypatch, ("createData",))
    model = pin.buildModelFromXML(_chain(n))
    assert model.nv == n
    assert (_urdf_load._data_bytes(n) > limits.MAX_MODEL_BYTES) is refused
    if refused:
        with pytest.raises(TooLargeError, match=f"has {n} degrees of freedom"):
            _urdf_load._check_model_size(model, "chain")
    else:
        _urdf_load._check_model_size(model, "chain")


def test_the_model_limit_can_be_lifted(monkeypatch):
    monkeypatch.setenv(limits.ALLOW_LARGE_ENV, "1")
    _forbid(monkeypatch, ("createData",))
    _urdf_load._check_model_size(pin.buildModelFromXML(_chain(400)), "chain400")


_MEASURE_DATA = """
import os, sys
import pinocchio as pin
sys.path.insert(0, sys.argv[2])
import urdf_factory as uf
n = int(sys.argv[1])
model = pin.buildModelFromXML(uf.robot("c", *uf.chain("l", "base", [1.0] * n)))
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
before = rss()
data = model.createData()
print(rss() - before)
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="reads /proc/self/statm")
def test_the_data_estimate_is_what_a_data_takes():
    """`_data_bytes` is what one ``createData`` adds to a fresh process (nv = 120: about
    53 MB), within 25 %: Pinocchio's four nv×nv×nv tensors are the bulk of it."""
    n = 120
    out = subprocess.run(
        [sys.executable, "-c", _MEASURE_DATA, str(n), str(Path(__file__).parent)],
        capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    measured = int(out.stdout.split()[-1])
    assert 0.75 < measured / _urdf_load._data_bytes(n) < 1.25, measured


@pytest.mark.parametrize(
    ("name", "kw"),
    [
        ("stiff", {"urdf_dynamics": True, "duration": 0.01}),
        ("chain20", {}),
        ("chain20", {"payload_kg": 3.0, "mass_scale": 0.8}),
    ],
)
def test_the_early_stable_step_is_the_true_plants(name, kw, tmp_path):
    """The stable step the scenario checks before building its true plant is the one
    `Plant.max_stable_step` then gives (the runs are counted at the substeps they take)."""
    sc = _scenario(tmp_path, name, **kw)
    d = sc.description
    early = scenarios._true_stable_step(
        sc.nominal, sc.plant.user_friction, bool(kw.get("urdf_dynamics", False)),
        mass_scale=kw.get("mass_scale", scenarios.MASS_SCALE), payload_kg=d["payload_kg"],
        payload_frame=d["payload_frame"],
    )  # fmt: skip
    assert early == pytest.approx(sc.plant.max_stable_step(), rel=1e-12)
    assert early < 2.5e-4  # stiffer than the default steps: it sets the substeps
