"""The closed loop: a `Plant`, a `Controller` and a reference, driven over time.

Two modes:

- ``"continuous"``: plant, observer state and all integrated together by scipy's
  ``solve_ivp`` (tolerances settable) — for a faithful reproduction of the paper;
- ``"sampled"``: a fixed control period ``dt`` with zero-order hold of τ, the observer
  advanced by explicit Euler as in `Controller.step`, the plant by fixed-step RK4 with
  ``substeps`` per period — what a real controller sees.

A run that diverges (non-finite state, or a velocity past ``velocity_bound``) stops
and returns the `Result` recorded so far, ``diverged=True`` and the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
import pinocchio as pin

from . import _validation as check
from .controllers import Controller
from .errors import InvalidParameterError
from .plant import Plant
from .results import Result
from .robot import RobotModel
from .trajectories import Reference, Trajectory

__all__ = ["default_velocity_bound", "simulate"]

ReferenceLike = Trajectory | Callable[[float], Reference]


def default_velocity_bound(robot: RobotModel) -> np.ndarray:
    """Per joint: 10× the URDF velocity limit, or 1000 [rad/s] where none is set."""
    lim = robot.velocity_limit
    return np.where((lim > 0) & np.isfinite(lim), 10.0 * lim, 1e3)


def simulate(
    plant: Plant | RobotModel,
    controller: Controller,
    reference: ReferenceLike,
    duration: float,
    *,
    mode: Literal["continuous", "sampled"] = "continuous",
    dt: float = 1e-3,
    substeps: int | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    dhat0: np.ndarray | None = None,
    record_dt: float | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    method: str = "RK45",
    max_step: float | None = None,
    velocity_bound: float | np.ndarray | None = None,
) -> Result:
    """Simulate the closed loop for ``duration`` [s] and return what was recorded.

    Parameters
    ----------
    plant
        The true plant (a bare `RobotModel` is a plant without friction or disturbance).
    controller
        Any `Controller`; its robot is the nominal model.
    reference
        A `dobc.trajectories.Trajectory` or any callable t ↦ (q_d, v_d, a_d).
    duration
        Simulated time [s].
    mode
        ``"continuous"`` or ``"sampled"`` (see the module's docstring).
    dt
        Control period in sampled mode [s].
    substeps
        RK4 steps of the plant per control period (sampled; default: steps ≤ 0.25 ms).
    q0, v0, dhat0
        Initial state; default on the reference, q(0) = q_d(0), v(0) = v_d(0), d̂(0) = 0.
    record_dt
        Recording period [s] (continuous mode; default 1 ms). Sampled mode records every
        control period.
    rtol, atol, method, max_step
        Passed to ``scipy.integrate.solve_ivp`` (continuous mode).
    velocity_bound
        |v| above which the run counts as diverged [rad/s] (default
        `default_velocity_bound`).
    """
    if isinstance(plant, RobotModel):
        plant = Plant(plant)
    if not isinstance(plant, Plant):
        raise InvalidParameterError(
            f"plant must be a Plant or RobotModel, got {type(plant).__name__}"
        )
    if not isinstance(controller, Controller):
        raise InvalidParameterError(
            f"controller must be a dobc Controller, got {type(controller).__name__}"
        )
    if (controller.nq, controller.nv) != (plant.nq, plant.nv):
        raise InvalidParameterError(
            f"controller's robot has (nq, nv) = ({controller.nq}, {controller.nv}) but the"
            f" plant's has ({plant.nq}, {plant.nv})"
        )
    if not callable(reference):
        raise InvalidParameterError(
            f"reference must be a Trajectory or a callable of t, got {type(reference).__name__}"
        )
    duration = check.positive_scalar(duration, "duration")
    r0 = _reference(reference, 0.0, plant)
    q0 = r0.q.copy() if q0 is None else check.vector(q0, plant.nq, "q0")
    v0 = r0.v.copy() if v0 is None else check.vector(v0, plant.nv, "v0")
    bound = (
        default_velocity_bound(plant.robot)
        if velocity_bound is None
        else check.gain(velocity_bound, plant.nv, "velocity_bound")
    )
    x0 = controller.initial_state(q0, v0, dhat0)
    info = {
        "robot": plant.robot.name,
        "nominal": controller.robot.name,
        "controller": type(controller).__name__,
        "mode": mode,
        "duration": duration,
    }
    if mode == "continuous":
        rec = check.positive_scalar(record_dt if record_dt is not None else 1e-3, "record_dt")
        info.update(rtol=rtol, atol=atol, method=method, record_dt=rec)
        return _continuous(
            plant, controller, reference, duration, q0, v0, x0, rec, rtol, atol, method,
            max_step, bound, info,
        )  # fmt: skip
    if mode == "sampled":
        dt = check.positive_scalar(dt, "dt")
        if dt > duration:
            raise InvalidParameterError(f"dt ({dt} s) must not exceed duration ({duration} s)")
        if substeps is None:
            substeps = max(1, int(np.ceil(dt / 2.5e-4 - 1e-9)))
        elif not isinstance(substeps, int | np.integer) or substeps < 1:
            raise InvalidParameterError(f"substeps must be an integer >= 1, got {substeps!r}")
        info.update(dt=dt, substeps=int(substeps))
        return _sampled(
            plant, controller, reference, duration, q0, v0, x0, dt, int(substeps), bound, info
        )
    raise InvalidParameterError(f"mode must be 'continuous' or 'sampled', got {mode!r}")


def _reference(reference: ReferenceLike, t: float, plant: Plant) -> Reference:
    r = reference(t)
    try:
        q_d, v_d, a_d = r
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError("reference(t) must return (q_d, v_d, a_d)") from exc
    return Reference(
        check.vector(q_d, plant.nq, "reference q_d"),
        check.vector(v_d, plant.nv, "reference v_d"),
        check.vector(a_d, plant.nv, "reference a_d"),
    )


class _Recorder:
    """Rows of a Result, preallocated; d is computed from the nominal model (EQUATIONS §1)."""

    def __init__(self, n: int, plant: Plant, controller: Controller) -> None:
        nq, nv = plant.nq, plant.nv
        self.t = np.empty(n)
        self.q = np.empty((n, nq))
        self.v = np.empty((n, nv))
        self.q_d = np.empty((n, nq))
        self.v_d = np.empty((n, nv))
        self.E = np.empty((n, nv))
        self.tau = np.empty((n, nv))
        self.d = np.empty((n, nv))
        self.dhat = np.empty((n, nv))
        self.n = 0
        self._nominal = controller.robot.model
        self._ndata = self._nominal.createData()

    def add(self, t, q, v, ref, tau, a, dhat) -> None:
        k = self.n
        self.t[k] = t
        self.q[k] = q
        self.v[k] = v
        self.q_d[k] = ref.q
        self.v_d[k] = ref.v
        self.E[k] = pin.difference(self._nominal, q, ref.q)
        self.tau[k] = tau
        # d = τ − M_n a − C_n v − G_n: what the nominal model misses (paper (3), (4))
        self.d[k] = tau - pin.rnea(self._nominal, self._ndata, q, v, a)
        self.dhat[k] = dhat
        self.n = k + 1

    def result(self, diverged: bool, reason: str, info: dict) -> Result:
        n = self.n
        return Result(
            t=self.t[:n].copy(), q=self.q[:n].copy(), v=self.v[:n].copy(),
            q_d=self.q_d[:n].copy(), v_d=self.v_d[:n].copy(), E=self.E[:n].copy(),
            tau=self.tau[:n].copy(), d=self.d[:n].copy(), dhat=self.dhat[:n].copy(),
            diverged=diverged, reason=reason, info=info,
        )  # fmt: skip


def _diverged(
    q: np.ndarray, v: np.ndarray, x: np.ndarray, bound: np.ndarray, names: list[str]
) -> str:
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and np.all(np.isfinite(x))):
        return "non-finite state"
    over = np.abs(v) > bound
    if np.any(over):
        j = int(np.argmax(over))
        return (
            f"velocity of joint {names[j]!r} reached {v[j]:.3g} rad/s, past the bound"
            f" {bound[j]:.3g}"
        )
    return ""


def _sampled(plant, controller, reference, duration, q0, v0, x0, dt, substeps, bound, info):
    n_steps = round(duration / dt)
    rec = _Recorder(n_steps + 1, plant, controller)
    model = plant.model
    same_space = plant.nq == plant.nv
    noise = plant.sensor_noise
    rng = np.random.default_rng(plant.seed)
    h = dt / substeps
    q, v, x = q0.copy(), v0.copy(), x0.copy()
    accel = plant.acceleration
    names = plant.robot.joint_names

    def advance(q, dq):
        return q + dq if same_space else pin.integrate(model, q, dq)

    for k in range(n_steps + 1):
        t = k * dt
        ref = reference(t)
        if noise is not None:
            qm = advance(q, rng.normal(0.0, noise[0], plant.nv))
            vm = v + rng.normal(0.0, noise[1], plant.nv)
        else:
            qm, vm = q, v
        tau = plant.saturate(controller._torque(qm, vm, ref.q, ref.v, ref.a, x))
        a = accel(t, q, v, tau)
        reason = _diverged(q, v, x, bound, names) or (
            "" if np.all(np.isfinite(tau)) and np.all(np.isfinite(a)) else "non-finite torque"
        )
        if reason:
            return rec.result(True, f"t = {t:.6g} s: {reason}", info)
        rec.add(t, q, v, ref, tau, a, controller._estimate(qm, vm, x))
        if k == n_steps:
            break
        if x.size:
            x = x + dt * controller._state_derivative(qm, vm, ref.q, ref.v, ref.a, x, tau)
        # the plant over one control period, τ held (zero-order hold), RK4
        for s in range(substeps):
            ts = t + s * h
            a1 = a if s == 0 else accel(ts, q, v, tau)
            v2 = v + 0.5 * h * a1
            a2 = accel(ts + 0.5 * h, advance(q, 0.5 * h * v), v2, tau)
            v3 = v + 0.5 * h * a2
            a3 = accel(ts + 0.5 * h, advance(q, 0.5 * h * v2), v3, tau)
            v4 = v + h * a3
            a4 = accel(ts + h, advance(q, h * v3), v4, tau)
            q = advance(q, (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4))
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return rec.result(False, "", info)


def _continuous(
    plant, controller, reference, duration, q0, v0, x0, record_dt, rtol, atol, method,
    max_step, bound, info,
):  # fmt: skip
    from scipy.integrate import solve_ivp

    nv, nx = plant.nv, x0.size
    model = plant.model
    same_space = plant.nq == plant.nv

    def config(delta):
        return q0 + delta if same_space else pin.integrate(model, q0, delta)

    def evaluate(t, y):
        q, v, x = config(y[:nv]), y[nv : 2 * nv], y[2 * nv :]
        ref = reference(t)
        tau = plant.saturate(controller._torque(q, v, ref.q, ref.v, ref.a, x))
        a = plant.acceleration(t, q, v, tau)
        return q, v, x, ref, tau, a

    def rhs(t, y):
        q, v, x, ref, tau, a = evaluate(t, y)
        xd = controller._state_derivative(q, v, ref.q, ref.v, ref.a, x, tau) if nx else x
        return np.concatenate((v, a, xd))

    def blown_up(t, y):  # crosses zero when the run diverges
        v = y[nv : 2 * nv]
        if not np.all(np.isfinite(y)):
            return -1.0
        return float(np.min(bound - np.abs(v)))

    blown_up.terminal = True  # type: ignore[attr-defined]

    n_rec = int(np.floor(duration / record_dt + 1e-9)) + 1
    t_eval = np.minimum(np.arange(n_rec) * record_dt, duration)
    y0 = np.concatenate((np.zeros(nv), v0, x0))
    kwargs = {} if max_step is None else {"max_step": max_step}
    with np.errstate(all="ignore"):
        sol = solve_ivp(
            rhs, (0.0, duration), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
            events=blown_up, **kwargs,
        )  # fmt: skip
    rec = _Recorder(sol.t.size, plant, controller)
    reason = ""
    for i, t in enumerate(sol.t):
        y = sol.y[:, i]
        if not np.all(np.isfinite(y)):
            reason = f"t = {t:.6g} s: non-finite state"
            break
        q, v, x, ref, tau, a = evaluate(t, y)
        rec.add(t, q, v, ref, tau, a, controller._estimate(q, v, x))
    diverged = bool(reason) or sol.status != 0
    if not reason and sol.status == 1:
        t_ev = sol.t_events[0][0] if sol.t_events and sol.t_events[0].size else sol.t[-1]
        y_ev = sol.y_events[0][0] if sol.y_events and len(sol.y_events[0]) else None
        why = (
            _diverged(
                config(y_ev[:nv]),
                y_ev[nv : 2 * nv],
                y_ev[2 * nv :],
                bound * 0.999999,
                plant.robot.joint_names,
            )
            if y_ev is not None
            else ""
        )
        reason = f"t = {t_ev:.6g} s: {why or 'velocity past its bound'}"
    elif not reason and sol.status == -1:
        reason = f"integrator failed at t = {sol.t[-1] if sol.t.size else 0.0:.6g} s: {sol.message}"
    return rec.result(diverged, reason, info)
