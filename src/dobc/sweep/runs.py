"""The runs of a study: the plant, gains and controller of a run id, simulated to a row.

`run_row` simulates one run alone: from the study and a run id it builds the sampled
plant (the nominal model perturbed, the scenario's friction scaled), scales
`default_gains` — designed for the run's sensing — by the run's grid point, simulates
through that sensing and returns a flat row of `RUN_COLUMNS`; a run that raises is a row
with its error. `run_rows` does the same for runs of one sample at once, stepped in
lockstep by `dobc.simulate_many` (the same rows but for ``wall_time_s``): what every
backend calls for a task, in a local worker process or on a Dask worker (`tasks` cuts a
study's run ids into them). `_check_robot` catches, before any run, what would fail them
all.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import _jit, sizing
from ..batch import simulate_many
from ..compare import _KP_KD_LAWS, make_controller
from ..errors import InvalidParameterError
from ..friction import Friction, KarnoppRevised
from ..gains import PAPER_MIN_KP, DOBCStabilityWarning, default_gains, paper_gains_from_bandwidth
from ..plant import Plant
from ..scenarios import load_robot
from ..sensing import Sensing
from ..simulate import simulate
from .store import RUN_COLUMNS
from .study import Study, _Setup, _setup


def _gains(
    setup: _Setup, controller: str, omega_scale: float, bw_scale: float | None, sensing: str
) -> dict:
    """`default_gains` for the preset ``sensing`` at ω × omega_scale and observer
    bandwidth × bw_scale."""
    sc = setup.scenario

    def base(name: str) -> dict[str, np.ndarray]:
        key = (name, sensing)
        if key not in setup.gains:
            setup.gains[key] = default_gains(
                sc.nominal, sc.dt, controller=name, sensing=Sensing.preset(sensing)
            )
        return setup.gains[key]

    s2, b = omega_scale**2, 1.0 if bw_scale is None else bw_scale
    if controller == "paper":
        # the paper's default gains are the joint-space K_p (floored) and bandwidth: scale
        # those, then (μ, ψ) = (K_p − 1, β μ K_p), paper (38), (40)
        js = base("damped_dob")
        kp = np.maximum(js["kp"] * s2, PAPER_MIN_KP)
        mu, psi = paper_gains_from_bandwidth(kp, js["observer_bandwidth"] * b)
        return {"mu": mu, "psi": psi}
    g = base(controller)
    if controller not in _KP_KD_LAWS:  # a member law:
        # its own design rule at the scaled ω
        from ..gains import DEFAULT_DAMPING_RATIO, _member_design, member_frequency
        from ..members.law import resolve_law

        sens = Sensing.preset(sensing)
        w = member_frequency(sc.dt, sens) * omega_scale
        law = resolve_law(controller)
        designed = _member_design(law, sc.nominal, w, DEFAULT_DAMPING_RATIO, sc.dt)
        return {**designed, "observer_bandwidth": g["observer_bandwidth"] * b}
    return {
        "kp": g["kp"] * s2,
        "kd": g["kd"] * omega_scale,
        "observer_bandwidth": g["observer_bandwidth"] * b,
    }


def _friction(base: Friction | None, coulomb_scale: float, viscous_scale: float) -> Friction:
    if not isinstance(base, KarnoppRevised):  # make_scenario always gives one
        raise InvalidParameterError(f"the scenario's friction is {base!r}, not KarnoppRevised")
    return KarnoppRevised(
        base.coulomb * coulomb_scale,
        base.viscous * viscous_scale,
        band=base.band,
        stick_torque=base.stick_torque,
    )


def _plant(study: Study, setup: _Setup, row: dict[str, Any]) -> Plant:
    """The sampled plant of ``row``'s sample: the nominal model perturbed, the scenario's
    friction scaled (on the study's engine)."""
    sc = setup.scenario
    true = sc.nominal.perturbed(
        mass_scale=row["mass_scale"],
        inertia_scale=row["inertia_scale"],
        payload_kg=row["payload_kg"],
        payload_frame=study.payload_frame or sizing.tip_frame(sc.nominal),
        name=f"{sc.name} sample {row['sample']}",
    )
    plant = Plant(
        true,
        friction=_friction(sc.plant.friction, row["coulomb_scale"], row["viscous_scale"]),
        external_torque=sc.plant.external_torque,
        joint_dynamics=sc.plant.joint_dynamics is not None,  # as the scenario
    )
    if study.plant != "pinocchio":
        from ..plants import on_engine

        plant = on_engine(plant, study.plant)  # type: ignore[assignment]
    return plant


def _controller(setup: _Setup, row: dict[str, Any]) -> Any:
    """The controller of ``row``: its law and observer at its scaled gains."""
    sc = setup.scenario
    gains = _gains(
        setup, row["controller"], row["omega_scale"], row["bandwidth_scale"], row["sensing"]
    )
    return make_controller(row["controller"], row["observer"], sc.nominal, sc.dt, **gains)


def _measured(row: dict[str, Any], r: Any) -> None:
    """The metrics of the `Result` ``r`` into ``row``."""
    s = r.summary()
    row.update(
        rms_error=s["rms_error"],
        torque_chatter=s["torque_chatter"],
        max_error=s["max_error"],
        rms_torque=s["rms_torque"],
        max_error_last_second=max(r.metrics()["max_error_last_second"]),
        diverged=bool(r.diverged),
        verdict=r.verdict,
    )


def _study_warnings() -> None:
    """Inside ``warnings.catch_warnings()``: the filters reset, so that a row does not
    depend on the caller's (pytest turns some warnings into errors), and
    `DOBCStabilityWarning` silenced (the grid crosses those limits on purpose)."""
    warnings.resetwarnings()
    warnings.simplefilter("ignore", DOBCStabilityWarning)


def _error(exc: Exception) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _new_row(study: Study, run_id: int) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(RUN_COLUMNS)
    row.update(study.run_parameters(run_id))
    row["error"] = ""
    return row


def run_row(study: Study, run_id: int) -> dict[str, Any]:
    """Simulate run ``run_id`` of ``study`` alone and return its row (keys `RUN_COLUMNS`).

    Never raises for a run that fails: the row then carries ``error`` = ``"Type:
    message"`` and empty metrics. The warnings filters are reset inside, so a row does
    not depend on the caller's (pytest turns some warnings into errors);
    `DOBCStabilityWarning` is silenced, since the grid crosses those limits on purpose.
    """
    row = _new_row(study, run_id)
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            _study_warnings()
            setup = _setup(study)
            sc = setup.scenario
            r = simulate(
                _plant(study, setup, row), _controller(setup, row), sc.reference, sc.duration,
                mode="sampled", dt=sc.dt, sensing=Sensing.preset(row["sensing"]),
            )  # fmt: skip
            _measured(row, r)
    except Exception as exc:  # a run that raises is a result too
        row["error"] = _error(exc)
    row["wall_time_s"] = time.perf_counter() - start
    return row


def run_rows(study: Study, run_ids: Sequence[int]) -> list[dict[str, Any]]:
    """The rows of ``run_ids`` — runs of one sample (one sampled plant) — simulated in
    lockstep by `dobc.simulate_many`: each row what `run_row` gives, but for
    ``wall_time_s``, the batch's wall time shared equally among its runs.

    A run whose controller cannot be built has its error row, the others go on; if the
    batch itself raises, each run goes through `run_row` (and its own error, if any).
    """
    ids = [int(i) for i in run_ids]
    rows = [_new_row(study, i) for i in ids]
    if len({r["sample"] for r in rows}) > 1:
        raise InvalidParameterError("run_rows takes the runs of one sample")
    if not rows:
        return []
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            _study_warnings()
            setup = _setup(study)
            sc = setup.scenario
            plant = _plant(study, setup, rows[0])
            built, ctrls = [], []
            for row in rows:
                try:
                    ctrls.append(_controller(setup, row))
                    built.append(row)
                except Exception as exc:  # (as run_row: this run's error, no metrics)
                    row["error"] = _error(exc)
            if ctrls:
                results = simulate_many(
                    plant, ctrls, sc.reference, sc.duration, dt=sc.dt,
                    sensing=[Sensing.preset(r["sensing"]) for r in built],
                )  # fmt: skip
                for row, r in zip(built, results, strict=True):
                    _measured(row, r)
    except Exception:  # one run made the batch raise: each alone, with its own error
        return [run_row(study, i) for i in ids]
    share = (time.perf_counter() - start) / len(rows)
    for row in rows:
        row["wall_time_s"] = share
    return rows


def _check_robot(study: Study) -> None:
    """What would fail every run, caught before any: the robot, the payload frame, each
    controller and observer name."""
    lj = None if study.locked_joints is None else list(study.locked_joints)
    robot = load_robot(study.robot, lj, fixed_base=study.fixed_base)
    if study.payload_frame is not None:
        robot.perturbed(payload_kg=0.0, payload_frame=study.payload_frame)
    # the names and gains need no compiled step: this process runs none, and numba's
    # import and kernels would cost it ~0.9 s (unless DOBC_BACKEND=numba, whose
    # requirement, a working numba, is then checked here too)
    numba = _jit.backend() == "numba"
    for c, o in study.controllers:
        with warnings.catch_warnings(), contextlib.nullcontext() if numba else _jit.disabled():
            warnings.simplefilter("ignore", DOBCStabilityWarning)
            make_controller(c, o, robot, study.dt)


def tasks(study: Study, run_ids: Sequence[int], lockstep: bool = True) -> list[list[int]]:
    """``run_ids`` as the tasks of a sweep: with ``lockstep``, the ids of each sample
    together (one `run_rows` batch a sample, in the order of the ids); else one a run."""
    if not lockstep:
        return [[int(i)] for i in run_ids]
    out: dict[int, list[int]] = {}
    for i in run_ids:
        out.setdefault(int(i) // study.runs_per_sample, []).append(int(i))
    return list(out.values())


def run_task(
    study: Study, run_ids: Sequence[int], lockstep: bool = True, members: tuple = ()
) -> list[dict[str, Any]]:
    """The rows of one task of `tasks`: `run_rows` (lockstep), or `run_row` for each.
    ``members``: the laws and observers registered in the process that submitted it
    (`dobc.members.law.user_registry`), registered here first."""
    if members:
        from ..members.law import ensure_registered

        ensure_registered(members)
    if lockstep:
        return run_rows(study, run_ids)
    return [run_row(study, i) for i in run_ids]
