"""Work bounded before it starts: a `dobc.simulate_many` batch is sized from its
arguments and prepared in time linear in its runs; the delayed loop's growth rate
(docs/equations.md §15) costs the same whatever the delay.

`API_ROWS` are calls that must raise the `DOBCError` named, with its message, in under
5 s; `DESIGN_ROWS` calls that must return (gains, warnings, a short run) in under 5 s.
Then: a batch within the limits reaches its first period quickly, in batches of
`dobc.batch.LANES_PER_BATCH` lanes that give the Results of one; and the characteristic
polynomial's largest root (`_largest_root`) agrees with the eigenvalues of the exact
per-mode matrix (`_mode_matrix`) wherever both run.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

import dobc
from dobc import _gain_models as gm
from dobc import _jit, _lanes, batch, limits
from dobc.errors import TooLargeError
from dobc.gains import DOBCStabilityWarning
from dobc.scenarios import exercising_reference, load_robot
from dobc.sensing import Sensing

#: Every row answers within this [s].
FAST = 5.0
#: The campaign's delays: 1000 periods each way (2 s at 1 kHz).
LONG = Sensing(measurement_delay=1000, command_delay=1000)


@pytest.fixture(scope="module")
def arm() -> dobc.RobotModel:
    return load_robot("two_link")


@pytest.fixture(scope="module")
def panda_arm() -> dobc.RobotModel:
    return load_robot("panda")


def _many(arm, runs: int, duration: float, dt: float, **kw):
    ctrl = dobc.default_controller(arm, dt)
    return dobc.simulate_many(arm, [ctrl] * runs, exercising_reference(arm), duration, dt=dt, **kw)


def _numpy_many(arm, runs: int, duration: float, dt: float, monkeypatch):
    """The batch of runs one by one (no compiled step: no lockstep)."""
    monkeypatch.setenv(_jit.ENV, "numpy")
    return _many(arm, runs, duration, dt)


@dataclass(frozen=True)
class Api:
    id: str
    call: Callable  # (arm, monkeypatch) -> None
    error: type
    message: str


API_ROWS = [
    Api("batch_1e6_runs_30s", lambda a, m: _many(a, 10**6, 30.0, 1e-3),
        TooLargeError, r"the batch of 1000000 runs would record 3e\+04 rows of 2 joints each,"
        r" about 4\.47e\+03 GiB.*MAX_RECORDED_BYTES.*at most 447 here"),
    Api("batch_2e5_runs_30s_dt_2ms", lambda a, m: _many(a, 200_000, 30.0, 2e-3),
        TooLargeError, r"the batch of 200000 runs would record 1\.5e\+04 rows.*at most 894 here"),
    Api("batch_1e6_runs_numpy_backend", lambda a, m: _numpy_many(a, 10**6, 30.0, 1e-3, m),
        TooLargeError, r"the batch of 1000000 runs would record 3e\+04 rows"),
    Api("batch_one_run_too_long", lambda a, m: _many(a, 10**6, 1e7, 1e-3),
        TooLargeError, r"the run would take 4e\+10 plant steps \(duration / dt = 1e\+07 /"
        r" 0\.001 × 4 substeps\)"),
    Api("batch_one_run_too_fine", lambda a, m: _many(a, 3, 0.1, 1e-9),
        TooLargeError, r"would record 1e\+08 rows of 2 joints, about 14\.9 GiB"),
    Api("batch_duration_nan", lambda a, m: _many(a, 10**6, float("nan"), 1e-3),
        dobc.InvalidParameterError, r"duration"),
]  # fmt: skip


@pytest.mark.parametrize("row", API_ROWS, ids=[r.id for r in API_ROWS])
def test_api_refuses_with_a_dobc_error_in_under_5_s(row: Api, arm, monkeypatch):
    monkeypatch.delenv(limits.ALLOW_LARGE_ENV, raising=False)
    start = time.perf_counter()
    with pytest.raises(row.error, match=row.message) as info:
        row.call(arm, monkeypatch)
    assert isinstance(info.value, dobc.DOBCError)
    assert time.perf_counter() - start < FAST


def test_a_batch_refusal_names_the_figures_of_a_run_alone(arm):
    """A batch of one run too fine is refused as `simulate` refuses the run."""
    with pytest.raises(TooLargeError) as alone:
        dobc.simulate(arm, dobc.default_controller(arm, 1e-9), exercising_reference(arm), 0.1,
                      mode="sampled", dt=1e-9)  # fmt: skip
    with pytest.raises(TooLargeError) as many:
        _many(arm, 1, 0.1, 1e-9)
    assert str(many.value) == str(alone.value)


# ------------------------------------------------------------------ design rows
def _warned(call: Callable) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DOBCStabilityWarning)
        call()
    return [str(w.message) for w in caught if issubclass(w.category, DOBCStabilityWarning)]


def _designed_is_quiet(robot: dobc.RobotModel, controller: str) -> None:
    """default_gains with the long delays, then the controller built on them: it draws
    no delay warning ((g), (h) of `stability_warnings`)."""
    gains = dobc.default_gains(robot, 1e-3, controller=controller, sensing=LONG)
    if controller == "damped_dob":
        ctrl = dobc.DampedDOBController(robot, **gains)
    else:
        cls = dobc.PDPlusController if controller == "pd_plus" else dobc.ComputedTorqueController
        ctrl = cls(robot, **gains, observer="ndob")
    said = dobc.gains.stability_warnings(ctrl, 1e-3, sensing=LONG)
    assert not [m for m in said if "delay" in m], said


def _undesigned_is_warned(robot: dobc.RobotModel) -> None:
    """The default controller (ω = 40 rad/s) on the long delays: unstable, with σ."""
    said = dobc.gains.stability_warnings(dobc.default_controller(robot, 1e-3), 1e-3, sensing=LONG)
    assert any("the sensing's delay makes the loop unstable" in m and "σ = " in m for m in said)


def _short_run(robot: dobc.RobotModel) -> None:
    """`simulate` through the long delays: the design's warnings, then a Result."""
    ctrl = dobc.default_controller(robot, 1e-3)
    said = _warned(lambda: dobc.simulate(robot, ctrl, exercising_reference(robot), 0.05,
                                         mode="sampled", sensing=LONG))  # fmt: skip
    assert any("the sensing's delay makes the loop unstable" in m for m in said)


DESIGN_ROWS = [
    ("default_gains_damped_dob_panda", lambda a, p: _designed_is_quiet(p, "damped_dob")),
    ("default_gains_pd_plus_panda", lambda a, p: _designed_is_quiet(p, "pd_plus")),
    ("default_gains_computed_torque", lambda a, p: _designed_is_quiet(a, "computed_torque")),
    ("stability_warnings_undesigned_panda", lambda a, p: _undesigned_is_warned(p)),
    ("simulate_1000_1000_two_link", lambda a, p: _short_run(a)),
    ("simulate_1000_1000_panda", lambda a, p: _short_run(p)),
]  # fmt: skip


@pytest.mark.parametrize("row", DESIGN_ROWS, ids=[r[0] for r in DESIGN_ROWS])
def test_long_delays_are_designed_for_in_under_5_s(row, arm, panda_arm):
    start = time.perf_counter()
    row[1](arm, panda_arm)
    assert time.perf_counter() - start < FAST


# ------------------------------------------------------------------ batches
class _Started(Exception):
    """Raised where the first period would be stepped."""


def _time_to_first_period(arm, ctrls, duration, dt, monkeypatch) -> float:
    """Seconds from the call to the first period stepped (the lockstep's loop, or the
    first run alone)."""

    def stop(*args, **kwargs):
        raise _Started

    monkeypatch.setattr(batch._Lockstep, "_loop", stop)
    monkeypatch.setattr(batch, "simulate", stop)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        with pytest.raises(_Started):
            dobc.simulate_many(arm, ctrls, exercising_reference(arm), duration, dt=dt)
    return time.perf_counter() - start


@pytest.mark.parametrize("backend", ["auto", "numpy"])
def test_a_batch_within_the_limits_starts_its_work_quickly(arm, monkeypatch, backend):
    """[ctrl] × 2·10⁵ at 2 ms, as long as the recording limit allows (51 rows): its first
    period within 5 s; and its preparation linear in the runs (2·10⁵ runs cost less than
    40× what 10⁴ runs cost, 20× the runs: the quadratic preparation cost 400×)."""
    monkeypatch.setenv(_jit.ENV, backend)
    if backend == "auto" and (_jit.stage() is None or not _lanes.batch_supported()):
        pytest.skip("the lockstep needs numba and Pinocchio's abaInParallel")
    ctrl = dobc.default_controller(arm, 2e-3)
    assert (ctrl._kernel.lane is None) == (backend == "numpy")
    dobc.simulate_many(arm, [ctrl] * 2, exercising_reference(arm), 4e-3, dt=2e-3)  # (compiled)
    small = _time_to_first_period(arm, [ctrl] * 10_000, 0.1, 2e-3, monkeypatch)
    large = _time_to_first_period(arm, [ctrl] * 200_000, 0.1, 2e-3, monkeypatch)
    assert large < FAST
    assert large < 40 * max(small, 0.05)


def _runs(robot):
    """Controllers of every kind, one of them twice, and initial states of their own."""
    kp, kd = dobc.gains.joint_space_gains(robot, 15.0, 0.8, robot.reference_configuration)
    twice = dobc.DampedDOBController(robot, kp, kd, 12.0)
    ctrls = [
        twice,
        dobc.PDPlusController(robot, kp, kd, observer="ndob", observer_bandwidth=10.0),
        twice,
        dobc.ComputedTorqueController(robot, 225.0, 30.0, observer="ndob", observer_bandwidth=12.0),
        dobc.DampedDOBController(robot, kp, kd, observer=None),
        twice,
        dobc.PaperDOBController.from_bandwidth(robot, kp + 2.0, 8.0),
    ]
    rng = np.random.default_rng(3)
    q0 = robot.reference_configuration + rng.normal(0.0, 0.05, (len(ctrls), robot.nq))
    q0[2] = q0[0]  # (the same run twice: one Simulator, its twin)
    return ctrls, q0


@pytest.mark.parametrize("sensing", [None, "torque_arm_7dof"])
def test_batches_of_lanes_give_the_results_of_one(arm, monkeypatch, sensing):
    """Seven runs in batches of three lanes: each Result is its run alone's, bit for bit
    (the lanes do not interact), and each controller's own state is left as it was."""
    if _jit.stage() is None or not _lanes.batch_supported():
        pytest.skip("the lockstep needs numba and Pinocchio's abaInParallel")
    ctrls, q0 = _runs(arm)
    ref = exercising_reference(arm)
    before = [c.state for c in ctrls]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        alone = [
            dobc.simulate(arm, c, ref, 0.3, mode="sampled", q0=q, sensing=sensing)
            for c, q in zip(ctrls, q0, strict=True)
        ]
        monkeypatch.setattr(batch, "LANES_PER_BATCH", 3)
        many = dobc.simulate_many(arm, ctrls, ref, 0.3, q0=q0, sensing=sensing)
    for i, (a, b) in enumerate(zip(alone, many, strict=True)):
        for f in ("t", "q", "v", "q_d", "v_d", "E", "tau", "d", "dhat"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (i, f)
        assert (a.diverged, a.reason, a.info) == (b.diverged, b.reason, b.info), i
    assert all(np.array_equal(c.state, x) for c, x in zip(ctrls, before, strict=True))


def test_a_batch_emits_each_warning_once(arm):
    """The same undamped controller in 2500 runs (three batches): its warning once."""
    if _jit.stage() is None or not _lanes.batch_supported():
        pytest.skip("the lockstep needs numba and Pinocchio's abaInParallel")
    ctrl = dobc.PaperDOBController.from_bandwidth(arm, 50.0, 8.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = dobc.simulate_many(arm, [ctrl] * 2500, exercising_reference(arm), 4e-3)
    said = [str(w.message) for w in caught if issubclass(w.category, DOBCStabilityWarning)]
    assert len(out) == 2500 and len(said) == len(set(said)) >= 1


# ------------------------------------------------------------------ the delayed loop
FIRST_ORDER = {"velocity_filter": "first_order", "velocity_cutoff": 50.0}
SAVGOL = {"velocity_filter": "savgol", "savgol_window": 7, "savgol_order": 2}
FILTERS = {
    "measured": {},
    "difference": {"velocity": "difference"},
    "first_order": {"velocity": "difference", **FIRST_ORDER},
    "measured_first_order": {**FIRST_ORDER, "velocity_cutoff": 30.0},
    "savgol": {"velocity": "difference", **SAVGOL},
}
#: (ω [rad/s], ζ, L [rad/s] or None, dt [s], gain): stable, barely, and growing loops.
LOOPS = [
    (20.0, 0.7, None, 1e-3, 1.0),
    (40.0, 1.0, 200.0, 1e-3, 2.0),
    (5.0, 0.3, 15.0, 2e-3, 1.0),
    (60.0, 1.2, 80.0, 5e-4, 0.5),
    (2.0, 1.0, 6.0, 1e-3, 2.0),
]


def _growth_by_eigenvalues(w, zeta, L, dt, sensing, gain) -> float:
    rho = np.max(np.abs(np.linalg.eigvals(gm._mode_matrix(w, zeta, L, dt, sensing, gain))))
    return math.log(rho) / dt


def _growth_by_polynomial(w, zeta, L, dt, sensing, gain) -> float:
    return math.log(gm._largest_root(*gm._loop_polynomials(w, zeta, L, dt, sensing, gain))) / dt


@pytest.mark.parametrize("filt", list(FILTERS))
@pytest.mark.parametrize("d", [5, 20, 60, 150])
def test_the_polynomial_has_the_growth_of_the_matrix(filt, d):
    """σ from the largest root of z^d D − N, and from the eigenvalues of `_mode_matrix`,
    for each split of d (all in the measurement, all in the command, between): within
    1e-6/s or 1e-6 of σ; and the same σ whatever the split."""
    for w, zeta, L, dt, gain in LOOPS:
        for dm in sorted({0, d // 3, d}):
            s = Sensing(measurement_delay=dm, command_delay=d - dm, **FILTERS[filt])
            exact = _growth_by_eigenvalues(w, zeta, L, dt, s, gain)
            fast = _growth_by_polynomial(w, zeta, L, dt, s, gain)
            what = (filt, d, dm, w, zeta, L, dt, gain, exact, fast)
            assert abs(fast - exact) <= max(1e-6, 1e-6 * abs(exact)), what
            if dm == 0:
                first = exact
            assert abs(exact - first) <= max(1e-6, 1e-6 * abs(first)), what


def test_the_polynomial_has_the_growth_of_the_matrix_at_long_delays():
    """Past `EXACT_MODEL_SIZE` states `_mode_growth` takes the polynomial: the growth of
    the matrix with its whole delay in the command line (the same non-zero eigenvalues,
    checked here against the full matrix at 150 periods) at 600 periods."""
    s = Sensing(measurement_delay=100, command_delay=50, velocity="difference")
    full = _growth_by_eigenvalues(5.0, 0.7, 10.0, 1e-3, s, 1.0)
    A = gm._mode_matrix(5.0, 0.7, 10.0, 1e-3, s, 1.0, delays=(0, 150))
    assert A.shape[0] < gm._mode_matrix(5.0, 0.7, 10.0, 1e-3, s).shape[0]
    compact = math.log(np.max(np.abs(np.linalg.eigvals(A)))) / 1e-3
    assert abs(compact - full) < 1e-8
    loops = [(3.0, 0.7, 10.0, 1.0, 300), (0.1, 1.0, 0.3, 2.0, 600), (8.0, 0.5, None, 1.0, 0),
             (0.05, 1.0, 0.15, 2.0, 450)]  # fmt: skip
    for w, zeta, L, gain, dm in loops:
        filt = {**FIRST_ORDER, "velocity_cutoff": 20.0}
        s = Sensing(measurement_delay=dm, command_delay=600 - dm, velocity="difference", **filt)
        assert gm._model_kind(L, 1e-3, s) == "polynomial"
        fast = gm._mode_growth(w, zeta, L, 1e-3, s, gain)
        A = gm._mode_matrix(w, zeta, L, 1e-3, s, gain, delays=(0, 600))
        exact = math.log(np.max(np.abs(np.linalg.eigvals(A)))) / 1e-3
        assert abs(fast - exact) <= max(1e-6, 1e-6 * abs(exact)), (w, zeta, L, gain, dm)
        assert gm._mode_stable(w, zeta, L, 1e-3, s, gain) == (exact < 0)


def test_short_delays_keep_the_exact_eigenvalues():
    """Up to `EXACT_MODEL_SIZE` states `_mode_growth` is the eigenvalues of the matrix,
    bit for bit (the figures the gain rules and warnings were set with)."""
    s = Sensing(measurement_delay=2, command_delay=3, velocity="difference")
    assert gm._model_kind(30.0, 1e-3, s) == "matrix"
    assert gm._mode_growth(20.0, 0.7, 30.0, 1e-3, s, 2.0) == _growth_by_eigenvalues(
        20.0, 0.7, 30.0, 1e-3, s, 2.0
    )


def test_the_growth_costs_the_same_whatever_the_delay():
    """σ at 100 + 100 periods and at 1000 + 1000: each in a fraction of a second (the
    eigenvalues took 5 s at 100 + 100, and grow with the cube of the delay)."""
    for delay in (100, 1000):
        s = Sensing(measurement_delay=delay, command_delay=delay)
        start = time.perf_counter()
        sigma = gm._mode_growth(40.0, 1.0, 200.0, 1e-3, s)
        assert time.perf_counter() - start < 0.5
        assert sigma > 0  # (ω = 40 rad/s across 2·delay ms: unstable)


@pytest.mark.parametrize("window", [400, 1001])
def test_a_long_velocity_filter_is_designed_for_quickly_and_its_check_says_what_it_skips(
    window, panda_arm
):
    """A Savitzky–Golay window of 1001 taps (`dobc.sensing.MAX_WINDOW`) made the exact
    delayed model ~1000 states: half a minute of eigenvalues a design. Past
    `MAX_EXACT_STATES` the design keeps its rules and the check says it did not look."""
    s = Sensing(velocity="difference", velocity_filter="savgol", savgol_window=window)
    assert gm.model_too_long(s, 1e-3) is not None
    start = time.perf_counter()
    g = dobc.default_gains(panda_arm, 1e-3, sensing=s)
    ctrl = dobc.DampedDOBController(panda_arm, **g)
    out = dobc.gains.stability_warnings(ctrl, 1e-3, sensing=s)
    assert time.perf_counter() - start < FAST
    assert any("its delay margins are not checked" in o for o in out), out
    short = Sensing(velocity="difference", velocity_filter="savgol", savgol_window=150)
    assert gm.model_too_long(short, 1e-3) is None  # (still the exact model)
