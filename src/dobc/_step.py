"""A controller's real-loop step, built once per controller: the member step
(`dobc.members.compile`) for a controller whose law and observer are members — the
built-ins and a user's — and the generic step, from `Controller.law` and the
observer's methods, for any other.

Both return a `Step`: the function ``step(q, v, q_d, v_d, a_d, dt, strict=True)`` that
`dobc.Controller.step` is, ``applied`` (the plant applied another τ), ``rearm`` (re-read
the gains at the next step), the observer state ``z`` and the `StepOutput` the
simulator reads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import _validation as check
from . import equations as eq
from .errors import InvalidParameterError

if TYPE_CHECKING:
    from .controllers import Controller


class StepOutput:
    """What a controller leaves after each `Controller.step`, for whoever records the run.

    The arrays are overwritten in place by the next step (copy them to keep them):

    - ``tau``: the τ the step returned (after `Controller.applied`: the τ applied);
    - ``dhat``: d̂ at the state the step measured, before the observer's update;
    - ``E``: q_d ⊖ q;
    - ``G``, ``Ma``, ``Cv``: after ``complete(q, v, a)``, the nominal terms G_n(q),
      M_n(q) a and C_n(q, v) v, whose sum a simulator subtracts from τ to record the
      disturbance d the run met (docs/equations.md §1);
    - ``record``: [τ, d̂, E, G, Ma, Cv] as one contiguous vector (6 nv), one row of a run;
    - ``saturated``: the joints the controller's own ``torque_limit`` clipped (None
      without a limit).
    """

    __slots__ = ("Cv", "E", "G", "Ma", "complete", "dhat", "record", "saturated", "tau")

    #: The fields of ``record``, in order.
    RECORD = ("tau", "dhat", "E", "G", "Ma", "Cv")

    def __init__(self, record: np.ndarray, n: int, saturated: np.ndarray | None) -> None:
        self.record = record
        for i, name in enumerate(self.RECORD):
            setattr(self, name, record[i * n : (i + 1) * n])
        self.saturated = saturated
        #: ``complete(q, v, a)`` writes ``G``, ``Ma``, ``Cv`` = G_n(q), M_n(q) a, C_n(q, v) v
        #: for the (q, v) the last step measured and the acceleration ``a`` the plant then
        #: had (the step's own function, set by whoever builds the step).
        self.complete: Callable[[np.ndarray, np.ndarray, np.ndarray], None]


class Step:
    """A built step (see the module's docstring); ``backend`` is ``"numba"``,
    ``"numpy"`` or ``"python"`` (the generic step)."""

    __slots__ = ("applied", "backend", "lane", "output", "program", "rearm", "step", "z")

    step: Callable[..., np.ndarray | None]
    applied: Callable[[np.ndarray], None]
    rearm: Callable[[], None]
    z: np.ndarray
    output: StepOutput
    backend: str
    #: ``lane(dt)`` → (T, P, F): the compiled step's table, coefficients for ``dt`` and
    #: flags, for a lockstep batch (`dobc.simulate_many`) to run the same compiled step;
    #: None for the numpy and generic steps.
    lane: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]] | None
    #: ``program()`` → the lockstep kernels that run ``lane``'s table
    #: (`dobc.members.lanes.Program`, compiled at the first call; None if they cannot
    #: be: the runs then go one at a time); None where ``lane`` is.
    program: Callable[[], object] | None

    @property
    def fast(self) -> bool:
        """Whether this is a member step (not the generic one)."""
        return self.backend != "python"


def checked_input(ctrl: Controller, q, v, q_d, v_d, a_d) -> tuple[np.ndarray, ...]:
    return (
        check.vector(q, ctrl.nq, "q"),
        check.vector(v, ctrl.nv, "v"),
        check.vector(q_d, ctrl.nq, "q_d"),
        check.vector(v_d, ctrl.nv, "v_d"),
        check.vector(a_d, ctrl.nv, "a_d"),
    )


def finite_output(value: np.ndarray, what: str, who: str) -> np.ndarray:
    if not np.all(np.isfinite(value)):
        raise InvalidParameterError(
            f"{who}: {what} is not finite although every input is: the gains or inputs are so"
            f" large that it overflows float64 ({what} = {value})"
        )
    return value


def bounded_state(z: np.ndarray, who: str) -> None:
    """Refuse a next observer state past `dobc.equations.STATE_BOUND` (the step is
    refused before it is committed: the observer keeps its state)."""
    top = float(np.max(np.abs(z), initial=0.0))
    if top > eq.STATE_BOUND:
        raise InvalidParameterError(
            f"{who}: the next observer state would reach |z| = {top:.3g}, past"
            f" {eq.STATE_BOUND:.0e} (dobc.equations.STATE_BOUND): the step's inputs are far"
            " outside any arm's range; the step is refused and the observer keeps its state"
        )


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


# ------------------------------------------------------------------ the generic step
def generic_step(ctrl: Controller) -> Step:
    """The step from `Controller.law` and the observer's methods (any subclass, any
    `dobc.observers.Observer`), on the controller's `dobc._dynamics.NominalDynamics`."""
    n = ctrl.nv
    record = np.zeros(len(StepOutput.RECORD) * n)
    limit = ctrl.torque_limit
    saturated = np.zeros(n, dtype=bool) if limit is not None else None
    out = StepOutput(record, n, saturated)
    tau_ro = _read_only(out.tau)
    z = np.zeros(ctrl.state_size)
    last: list = [None]  # (q, v, q_d, v_d, a_d, x before the step, dt)
    model = ctrl.robot.model
    who = type(ctrl).__name__

    def step(q, v, q_d, v_d, a_d, dt, strict=True):
        if strict:
            q, v, q_d, v_d, a_d = checked_input(ctrl, q, v, q_d, v_d, a_d)
            dt = check.positive_scalar(dt, "dt")
        raw = ctrl._torque_raw(q, v, q_d, v_d, a_d, z)
        out.tau[:] = raw
        if limit is not None:
            np.clip(out.tau, -limit, limit, out=out.tau)
            np.not_equal(out.tau, raw, out=saturated)
        finite = bool(np.all(np.isfinite(out.tau)))
        if strict and not finite:
            finite_output(out.tau, "τ", who)
        out.dhat[:] = ctrl._estimate(q, v, z)
        out.E[:] = pin.difference(model, q, q_d)
        x = z.copy()
        last[0] = (q, v, q_d, v_d, a_d, x, dt)
        if z.size:
            z[:] = x + dt * ctrl._state_derivative(q, v, q_d, v_d, a_d, x, out.tau)
        return tau_ro if finite else None

    def applied(tau_applied: np.ndarray) -> None:
        if z.size and last[0] is not None:
            q, v, q_d, v_d, a_d, x, dt = last[0]
            z[:] = x + dt * ctrl._state_derivative(q, v, q_d, v_d, a_d, x, tau_applied)
        out.tau[:] = tau_applied

    def complete(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        dyn = ctrl._dyn.update(q, v)  # the step's M_n, C_n, G_n
        out.G[:] = dyn.G
        out.Ma[:] = dyn.M @ a
        out.Cv[:] = dyn.C @ v

    out.complete = complete
    s = Step()
    s.step, s.applied, s.rearm, s.output = step, applied, (lambda: None), out
    s.backend = "python"
    s.lane = s.program = None
    s.z = z
    return s


# ------------------------------------------------------------------ which step
def build(ctrl: Controller) -> Step:
    """The member step of the pair ``ctrl`` runs (`dobc._controller.member_pair`), or
    the generic step of a law or observer of its own."""
    from ._controller import member_pair

    if member_pair(ctrl) is None:
        return generic_step(ctrl)
    from .members.compile import member_step

    return member_step(ctrl)


def same_kind(ctrl: Controller, step: Step) -> bool:
    """Whether ``step`` is still the kind of step ``ctrl`` takes (a reset re-arms it)."""
    from ._controller import member_pair

    return (member_pair(ctrl) is not None) == step.fast
