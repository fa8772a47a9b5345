"""`dobc.simulate_many`: N runs of one plant in lockstep give the `Result`s of N
`dobc.simulate` calls — the promise is 1e-12; the lockstep computes the same operations
on the same numbers, so these tests ask for 0 difference — on every law and observer,
with friction (revised Karnopp, whose stick torque the lanes compute only where it
counts), an external torque and both torque limits, runs that diverge at their own
period, runs through a `dobc.Sensing` (encoders, filters, delays, torque resolution,
slew and noise) and runs the lockstep hands to `simulate` (a law of one's own); and
`dobc sweep` in lockstep gives the rows of the per-run path."""

from __future__ import annotations

import csv
import warnings

import numpy as np
import pytest

import dobc
from dobc import _jit, _lanes, sweep
from dobc.compare import make_controller
from dobc.controllers import (
    ComputedTorqueController,
    DampedDOBController,
    PaperDOBController,
    PDPlusController,
)
from dobc.errors import InvalidParameterError
from dobc.gains import DOBCStabilityWarning, joint_space_gains
from dobc.observers import PaperObserver
from dobc.scenarios import default_friction, exercising_reference, load_robot

FIELDS = ("t", "q", "v", "q_d", "v_d", "E", "tau", "d", "dhat")


def _need_lockstep():
    if _jit.stage() is None or not _lanes.batch_supported():
        pytest.skip("the lockstep needs numba and Pinocchio's abaInParallel")


def _controllers(robot, limit=None):
    """Every law × observer (per-joint and uniform gains, an inconsistent observer)."""
    q = robot.reference_configuration
    kp, kd = joint_space_gains(robot, np.linspace(15.0, 25.0, robot.nv), 0.8, q)
    bw = np.linspace(8.0, 30.0, robot.nv)
    kw = {"torque_limit": limit}
    return [
        PaperDOBController.from_bandwidth(robot, kp + 2.0, bw, **kw),
        PaperDOBController.from_bandwidth(robot, kp + 2.0, bw, observer=False, **kw),
        DampedDOBController(robot, kp, kd, bw, **kw),
        DampedDOBController(robot, kp, kd, 12.0, **kw),
        DampedDOBController(robot, kp, kd, bw, observer="ndob", **kw),
        DampedDOBController(robot, kp, kd, observer=None, **kw),
        DampedDOBController(robot, kp, kd, observer=PaperObserver(robot, bw, kp * 1.5, kd * 0.5)),
        ComputedTorqueController(
            robot, 225.0, 30.0, observer="ndob", observer_bandwidth=12.0, **kw
        ),
        ComputedTorqueController(robot, 225.0, [30.0] * robot.nv, **kw),
        PDPlusController(robot, kp, kd, observer="ndob", observer_bandwidth=bw, **kw),
        PDPlusController(robot, kp, kd, **kw),
    ]


def _same(a: dobc.Result, b: dobc.Result, what: str) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape, (what, f)
        assert np.array_equal(x, y), (what, f, float(np.nanmax(np.abs(x - y))))
    assert (a.saturated is None) == (b.saturated is None), what
    if a.saturated is not None:
        assert np.array_equal(a.saturated, b.saturated), what
    assert (a.diverged, a.reason, a.verdict) == (b.diverged, b.reason, b.verdict), what
    assert a.info == b.info, what


def _alone(plant, ctrls, ref, duration, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        return [dobc.simulate(plant, c, ref, duration, mode="sampled", **kw) for c in ctrls]


def _many(plant, ctrls, ref, duration, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        return dobc.simulate_many(plant, ctrls, ref, duration, **kw)


def _case(robot_name: str, limited: bool):
    """The robot, a perturbed plant with friction, an external torque step and (if
    ``limited``) a torque limit, and every law × observer (limited too)."""
    robot = load_robot(robot_name)
    plant = dobc.Plant(
        robot.perturbed(mass_scale=1.2),
        friction=default_friction(robot),
        external_torque=dobc.StepTorque(np.linspace(0.5, -0.3, robot.nv), 0.05),
        torque_limit=2.0 if limited else None,
    )
    return robot, plant, _controllers(robot, 3.0 if limited else None)


@pytest.mark.parametrize("robot_name", ["two_link", "panda"])
@pytest.mark.parametrize("limits", ["free", "limited"])
def test_every_law_and_observer_gives_the_results_of_simulate(robot_name, limits):
    """Friction, an external torque step, the controllers' and the plant's torque
    limits: each lane's Result is the lone run's, bit for bit."""
    _need_lockstep()
    robot, plant, ctrls = _case(robot_name, limited := limits == "limited")
    ref = exercising_reference(robot)
    duration = 0.3 if robot_name == "panda" else 1.0
    alone = _alone(plant, ctrls, ref, duration)
    many = _many(plant, ctrls, ref, duration)
    for i, (a, b) in enumerate(zip(alone, many, strict=True)):
        _same(a, b, f"{robot_name} controller {i}")
    if limited:
        assert any(r.saturated.any() for r in many)


def test_runs_that_diverge_leave_the_batch_at_their_own_period():
    """Gains far past the sampled loop's stability: those runs diverge (each when it
    would alone, with its reason and what it recorded); the others run to the end."""
    _need_lockstep()
    robot = load_robot("two_link")
    plant = dobc.Plant(robot.perturbed(mass_scale=1.3), friction=default_friction(robot))
    q = robot.reference_configuration
    ctrls = []
    for omega in (20.0, 900.0, 40.0, 2500.0, 30.0):
        kp, kd = joint_space_gains(robot, omega, 0.7, q)
        ctrls.append(PDPlusController(robot, kp, kd, observer="ndob", observer_bandwidth=50.0))
    ref = exercising_reference(robot)
    alone = _alone(plant, ctrls, ref, 1.0)
    many = _many(plant, ctrls, ref, 1.0)
    diverged = [r.diverged for r in many]
    assert diverged == [False, True, False, True, False]
    assert many[1].t.size != many[3].t.size  # each at its own period
    for i, (a, b) in enumerate(zip(alone, many, strict=True)):
        _same(a, b, f"run {i}")


def test_references_initial_states_and_the_same_controller_twice():
    """N references, per-run initial states (rows), one controller object for two
    lanes: each lane as its own simulate; the controller's state is left as it was."""
    _need_lockstep()
    robot = load_robot("two_link")
    plant = dobc.Plant(robot.perturbed(mass_scale=0.8), friction=default_friction(robot))
    c1 = dobc.default_controller(robot, 1e-3)
    c2 = make_controller("damped_dob", "paper", robot, 1e-3)
    refs = [
        exercising_reference(robot),
        dobc.trajectories.Sinusoid(robot.reference_configuration, [0.2, 0.1], [1.0, 0.7]),
        exercising_reference(robot),
    ]
    q0 = np.array([refs[0](0.0)[0] + 0.01, refs[1](0.0)[0], refs[2](0.0)[0] - 0.02])
    dhat0 = np.array([[0.1, -0.1], [0.0, 0.0], [0.3, 0.2]])
    before = c1.state
    many = _many(plant, [c1, c2, c1], refs, 0.5, q0=q0, dhat0=dhat0)
    assert np.array_equal(c1.state, before)
    for i, c in enumerate((c1, c2, c1)):
        (alone,) = _alone(plant, [c], refs[i], 0.5, q0=q0[i], dhat0=dhat0[i])
        _same(alone, many[i], f"run {i}")


SENSINGS = [
    dobc.Sensing.preset("torque_arm_7dof"),  # difference + first order, delay, slew
    dobc.Sensing(counts_per_rev=2**14, measurement_delay=2, velocity_filter="none",
                 velocity="difference", torque_resolution=0.01, torque_slew=400.0),
    dobc.Sensing(velocity="difference", velocity_filter="savgol", savgol_window=6,
                 position_noise=1e-4, command_delay=2, seed=3),
    dobc.Sensing(velocity_noise=0.05, velocity_filter="first_order", velocity_cutoff=80.0),
]  # fmt: skip


@pytest.mark.parametrize("robot_name", ["two_link", "panda"])
@pytest.mark.parametrize("limits", ["free", "limited"])
def test_runs_through_a_sensing_give_the_results_of_simulate(robot_name, limits):
    """Every law × observer through four sensings (encoders, difference, first-order and
    Savitzky–Golay filters, both delays, torque resolution and slew, position and
    velocity noise) and the ideal one, mixed in one call: each Result is the lone run's,
    bit for bit, its info (``slew_limited``) and its reason included."""
    _need_lockstep()
    robot, plant, ctrls = _case(robot_name, limits == "limited")
    sens = [None, *SENSINGS]
    runs = [(c, sens[i % len(sens)]) for i, c in enumerate(ctrls + ctrls[:4])]
    ref = exercising_reference(robot)
    duration = 0.3 if robot_name == "panda" else 0.8
    many = _many(plant, [c for c, _ in runs], ref, duration, sensing=[x for _, x in runs])
    for i, ((c, x), b) in enumerate(zip(runs, many, strict=True)):
        (a,) = _alone(plant, [c], ref, duration, sensing=x)
        _same(a, b, f"{robot_name} run {i}")
    assert sum("slew_limited" in r.info for r in many) >= 2


def test_a_run_the_slew_winds_up_diverges_in_the_batch_with_its_reason():
    """computed torque + NDOB through a 2000 N·m/s slew on the two-link scenario (it
    diverges alone, naming the joints the slew held): the same Result in a batch."""
    _need_lockstep()
    sc = dobc.scenarios.make_scenario("two_link", duration=1.0)
    s = dobc.Sensing(torque_slew=2000.0)
    ctrls = [
        make_controller(name, obs, sc.nominal, sc.dt, sensing=s)
        for name, obs in (("computed_torque", "ndob"), ("damped_dob", "paper"), ("pd_plus", "none"))
    ]
    many = _many(sc.plant, ctrls, sc.reference, sc.duration, sensing=s)
    assert many[0].diverged and "torque_slew held the applied torque" in many[0].reason
    for i, c in enumerate(ctrls):
        (a,) = _alone(sc.plant, [c], sc.reference, sc.duration, sensing=s)
        _same(a, many[i], f"run {i}")


def test_a_run_whose_state_turns_non_finite_through_a_sensing_ends_as_diverged():
    """Gains so far past stability that one period takes the state from finite to NaN,
    through a command delay: the run alone returns what it recorded ("non-finite state";
    it used to raise from the sensing's measurement), and so does its lane."""
    _need_lockstep()
    robot = load_robot("two_link")
    kp, kd = joint_space_gains(robot, 3e5, 0.7, robot.reference_configuration)
    ctrl = PDPlusController(robot, kp, kd, observer="ndob", observer_bandwidth=50.0)
    ref, s = exercising_reference(robot), dobc.Sensing(command_delay=1)
    (alone,) = _alone(dobc.Plant(robot), [ctrl], ref, 1.0, sensing=s)
    assert alone.diverged and alone.reason.endswith("non-finite state"), alone.reason
    assert np.all(np.isfinite(alone.q)) and alone.t.size > 1
    (many,) = _many(dobc.Plant(robot), [ctrl], ref, 1.0, sensing=s)
    _same(alone, many, "the lane")


def test_what_the_lockstep_does_not_take_runs_alone_in_the_same_call():
    """A law of one's own goes through simulate, beside lanes with and without a
    sensing: the same Results."""
    robot = load_robot("two_link")
    plant = dobc.Plant(robot, friction=default_friction(robot))

    class MyPD(PDPlusController):
        def law(self, dyn, v, v_d, a_d, E, Edot):
            return dyn.M @ a_d + dyn.C @ v_d + dyn.G + self.kp * E + self.kd * Edot

    kp, kd = joint_space_gains(robot, 30.0, 0.8, robot.reference_configuration)
    ctrls = [PDPlusController(robot, kp, kd), MyPD(robot, kp, kd), PDPlusController(robot, kp, kd)]
    sens = [None, None, dobc.Sensing(counts_per_rev=2**16, measurement_delay=1)]
    ref = exercising_reference(robot)
    many = _many(plant, ctrls, ref, 0.4, sensing=sens)
    for i, c in enumerate(ctrls):
        (alone,) = _alone(plant, [c], ref, 0.4, sensing=sens[i])
        _same(alone, many[i], f"run {i}")


def test_a_run_alone_integrates_the_plant_as_before():
    """The compiled RK4 stages (one lane) against the numpy RK4 of before, on Panda with
    friction: the same integrator in another summation order, the state to 1e-13."""
    _need_lockstep()
    robot = load_robot("panda")
    plant = dobc.Plant(robot.perturbed(mass_scale=1.2), friction=default_friction(robot))
    ref = exercising_reference(robot)
    ctrl = dobc.default_controller(robot, 1e-3)
    a = dobc.simulate(plant, ctrl, ref, 0.5, mode="sampled")
    mp = pytest.MonkeyPatch()
    mp.setattr(_lanes, "supported", lambda p: False)
    try:
        b = dobc.simulate(plant, ctrl, ref, 0.5, mode="sampled")
    finally:
        mp.undo()
    assert np.abs(a.q - b.q).max() < 1e-13
    assert np.abs(a.v - b.v).max() < 1e-11


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"controllers": []}, "empty"),
        ({"controllers": "pd"}, "sequence of dobc Controllers"),
        ({"controllers": [object()]}, r"controllers\[0\]"),
        ({"reference": [None, None]}, "reference"),
        ({"sensing": ["ideal", "ideal", "ideal"]}, "sensing must be one for every run or 2"),
        ({"q0": np.zeros((3, 2))}, "q0 must be one vector or 2 rows"),
    ],
)
def test_bad_input_is_named(kwargs, match):
    robot = load_robot("two_link")
    args = {
        "controllers": [dobc.default_controller(robot, 1e-3)] * 2,
        "reference": exercising_reference(robot),
    }
    args.update(kwargs)
    with pytest.raises(InvalidParameterError, match=match):
        dobc.simulate_many(robot, args.pop("controllers"), args.pop("reference"), 0.1, **args)


def _rows(path):
    rows = sorted(csv.DictReader(open(path, newline="")), key=lambda r: int(r["run_id"]))
    for r in rows:
        r.pop("wall_time_s")
    return rows


@pytest.mark.slow
def test_a_sweep_in_lockstep_gives_the_rows_of_the_per_run_path(tmp_path):
    """The same study both ways, then a lockstep resume of a half-recorded sample, then a
    study through two sensings: the rows are the same text but for wall_time_s."""
    study = sweep.Study(robot="two_link", samples=2, seed=3, duration=1.0)
    per_run = sweep.run(study, tmp_path / "a", workers=1, lockstep=False)
    lockstep = sweep.run(study, tmp_path / "b", workers=1)
    assert per_run.recorded == lockstep.recorded == study.n_runs
    a, b = _rows(tmp_path / "a" / "runs.csv"), _rows(tmp_path / "b" / "runs.csv")
    assert a == b
    # a sweep cut in the middle of a sample, resumed in lockstep
    lines = (tmp_path / "a" / "runs.csv").read_text().splitlines(keepends=True)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "runs.csv").write_text("".join(lines[: 1 + study.runs_per_sample + 7]))
    (tmp_path / "c" / "study.json").write_text((tmp_path / "a" / "study.json").read_text())
    resumed = sweep.run(study, tmp_path / "c", workers=1, resume=True)
    assert resumed.new == study.n_runs - study.runs_per_sample - 7
    assert _rows(tmp_path / "c" / "runs.csv") == a
    # runs through a sensing (a batch of their own beside the ideal ones in a sample)
    study = sweep.Study("two_link", 1, 4, duration=0.5, sensing=["ideal", "torque_arm_7dof"])
    per_run = sweep.run(study, tmp_path / "d", workers=1, lockstep=False)
    lockstep = sweep.run(study, tmp_path / "e", workers=1)
    a, b = _rows(tmp_path / "d" / "runs.csv"), _rows(tmp_path / "e" / "runs.csv")
    assert len(a) == study.n_runs and {r["sensing"] for r in a} == {"ideal", "torque_arm_7dof"}
    assert a == b


def test_a_batch_too_large_to_record_is_refused_before_it_runs(monkeypatch):
    """Each run within the recording limit, all of them together past it: refused with
    how many controllers a call would fit."""
    _need_lockstep()
    robot = load_robot("two_link")
    monkeypatch.setattr(dobc.limits, "MAX_RECORDED_BYTES", 2_000_000)
    ctrls = [dobc.default_controller(robot, 1e-3) for _ in range(20)]
    with pytest.raises(dobc.TooLargeError, match=r"batch of 20 runs.*at most \d+ here"):
        dobc.simulate_many(robot, ctrls, exercising_reference(robot), 1.0)
