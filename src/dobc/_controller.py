"""`Controller`: the interface every controller has — a tracking law plus, optionally,
a disturbance observer — and which member pair its step runs (`member_pair`).

- continuous-time pieces for a simulator: `Controller.initial_state`,
  `Controller.torque` (τ from t's state, reference and observer state x) and
  `Controller.state_derivative` (ẋ, given the torque actually applied);
- a real-loop API: `Controller.reset` then `Controller.step`, which returns τ and
  integrates the observer state over the control period (explicit Euler, the
  discrete observer a real controller runs).

The built-in controllers are in `dobc.controllers`; a member law's in
`dobc.members.controller`.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from . import _step
from . import _validation as check
from ._dynamics import NominalDynamics
from ._step import StepOutput
from .errors import InvalidParameterError
from .members import _vectors as vec
from .observers import MemberObserver, Observer, PaperObserver, TorqueNDOB
from .observers._base import _gains_text

if TYPE_CHECKING:
    from .robot import RobotModel
    from .trajectories import Reference


class Controller(ABC):
    """A tracking law plus, optionally, a disturbance observer whose d̂ is added to τ.

    Parameters
    ----------
    robot
        The nominal model: what the controller knows.
    observer
        The disturbance observer, or None (then d̂ = 0).
    torque_limit
        Optional symmetric saturation of the output [N·m] (scalar or per joint).

    `step` runs a preallocated path for the laws and observers of this module (see
    `step`); a subclass that overrides `law`, or a custom `Observer`, gets the generic
    one, built from `law` and the observer's methods. Gains are read when the controller
    is built and again at every `reset`.
    """

    #: Short name used in tables and on the command line.
    name: str = "controller"

    def __init__(
        self,
        robot: RobotModel,
        observer: Observer | None = None,
        *,
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        _check_robot(robot, type(self).__name__)
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        self.observer = observer
        self.torque_limit = (
            None if torque_limit is None else check.gain(torque_limit, self.nv, "torque_limit")
        )
        self._dyn = NominalDynamics(robot)
        self._zero = np.zeros(self.nv)
        self._set_kernel()

    def _set_kernel(self) -> None:
        self._kernel = _step.build(self)
        self._kernel_built_for = (self.observer, self.torque_limit)
        if type(self).step is Controller.step:
            # the built function itself answers ``self.step(...)``: no wrapper frame
            self.step = self._kernel.step  # type: ignore[method-assign]
        if type(self).applied is Controller.applied:
            self.applied = self._kernel.applied  # type: ignore[method-assign]

    # A step holds views into its own Pinocchio Data and closures over them: pickle the
    # controller without it and build a new one on the way back.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("step", None)
        state.pop("applied", None)
        state["_kernel"] = self._kernel.z.copy()
        return state

    def __setstate__(self, state: dict) -> None:
        x = state.pop("_kernel")
        self.__dict__.update(state)
        self._set_kernel()
        self._kernel.z[:] = x

    def __repr__(self) -> str:
        parts = [f"robot={self.robot.name!r}", f"nv={self.nv}", f"observer={self.observer_kind!r}"]
        for attr in ("mu", "psi", "kp", "kd"):
            if isinstance(getattr(self, attr, None), np.ndarray):
                parts.append(f"{attr}={_gains_text(getattr(self, attr))}")
        if self.observer is not None:
            parts.append(f"observer_bandwidth={_gains_text(self.observer.gain)}")
        if self.torque_limit is not None:
            parts.append(f"torque_limit={_gains_text(self.torque_limit)}")
        return f"{type(self).__name__}({', '.join(parts)})"

    # ------------------------------------------------------------- the law
    @abstractmethod
    def law(
        self,
        dyn: NominalDynamics,
        v: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        E: np.ndarray,
        Edot: np.ndarray,
    ) -> np.ndarray:
        """τ without the disturbance estimate [N·m]."""

    def member_law(self) -> tuple[type, dict[str, np.ndarray]] | None:
        """The `dobc.Law` this controller's `law` is, with its gains by name as the
        controller holds them now (read at every `reset`); None for a law of its own
        (a subclass with another `law`: the generic step runs it)."""
        return None

    @property
    def state_size(self) -> int:
        """Size of the controller's state x (the observer's z; 0 without observer)."""
        return 0 if self.observer is None else self.observer.state_size

    @property
    def observer_kind(self) -> str:
        """Which observer d̂ comes from: ``"none"``, ``"paper"`` (`PaperObserver`),
        ``"ndob"`` (`TorqueNDOB`), a member observer's name, or ``"custom"`` (any other
        `Observer` subclass)."""
        if self.observer is None:
            return "none"
        if isinstance(self.observer, PaperObserver):
            return "paper"
        if isinstance(self.observer, TorqueNDOB):
            return "ndob"
        if isinstance(self.observer, MemberObserver):
            return self.observer.member.name
        return "custom"

    @property
    def observer_bandwidth(self) -> np.ndarray | None:
        """The observer's per-joint gain L [rad/s] (None without an observer)."""
        return None if self.observer is None else self.observer.gain.copy()

    def without_observer(self) -> Controller:
        """The same law, gains and torque limit with d̂ = 0: the ablation a comparison
        needs. A new controller (its own Pinocchio ``Data`` and step state, its own copies
        of the gains); this one is unchanged."""
        new = copy.copy(self)
        new.__dict__.pop("step", None)  # the built step, bound by _set_kernel
        new.__dict__.pop("applied", None)
        for key, value in list(new.__dict__.items()):
            if isinstance(value, np.ndarray):
                new.__dict__[key] = value.copy()
        new.observer = None
        new._dyn = NominalDynamics(self.robot)
        new._set_kernel()
        return new

    # --------------------------------------------- continuous-time pieces
    def initial_state(
        self, q0: np.ndarray, v0: np.ndarray, dhat0: np.ndarray | None = None
    ) -> np.ndarray:
        """x(0) such that d̂(0) = ``dhat0`` (default 0) [N·m]."""
        q0 = check.vector(q0, self.nq, "q0")
        v0 = check.vector(v0, self.nv, "v0")
        if self.observer is None:
            if dhat0 is not None and np.any(check.vector(dhat0, self.nv, "dhat0")):
                raise InvalidParameterError(
                    f"dhat0 given to {type(self).__name__} without an observer"
                )
            return np.zeros(0)
        d0 = self._zero if dhat0 is None else check.vector(dhat0, self.nv, "dhat0")
        return self.observer.initial_state(self._dyn.update(q0, v0), v0, d0)

    def disturbance_estimate(self, q: np.ndarray, v: np.ndarray, x: np.ndarray) -> np.ndarray:
        """d̂(q, v, x) [N·m] (zero without an observer)."""
        q, v = check.vector(q, self.nq, "q"), check.vector(v, self.nv, "v")
        return self._estimate(q, v, check.vector(x, self.state_size, "x"))

    def torque(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        x: np.ndarray,
    ) -> np.ndarray:
        """τ = law + d̂ [N·m], saturated at ``torque_limit`` if one is set (paper (7)).

        Finite input whose τ overflows float64 (gains or values ~1e308) is refused."""
        tau = self._torque(*self._checked(q, v, q_d, v_d, a_d, x))
        return _step.finite_output(tau, "τ", type(self).__name__)

    def state_derivative(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        x: np.ndarray,
        tau: np.ndarray,
    ) -> np.ndarray:
        """ẋ, given the torque ``tau`` actually applied to the plant [N·m]."""
        args = self._checked(q, v, q_d, v_d, a_d, x)
        xdot = self._state_derivative(*args, check.vector(tau, self.nv, "tau"))
        return _step.finite_output(xdot, "ẋ", type(self).__name__)

    def _checked(self, q, v, q_d, v_d, a_d, x):
        inputs = _step.checked_input(self, q, v, q_d, v_d, a_d)
        return (*inputs, check.vector(x, self.state_size, "x"))

    # Unchecked versions for the simulator's continuous mode, which checks once at its
    # edge; they are also the reference the preallocated `step` is tested against.
    def _estimate(self, q: np.ndarray, v: np.ndarray, x: np.ndarray) -> np.ndarray:
        if self.observer is None:
            return self._zero.copy()
        return self.observer.estimate(self._dyn.update(q, v), v, x)

    def _torque_raw(self, q, v, q_d, v_d, a_d, x) -> np.ndarray:
        """law + d̂ before the output saturation (a new array)."""
        dyn = self._dyn.update(q, v)
        E = dyn.difference(q, q_d)
        tau = np.array(self.law(dyn, v, v_d, a_d, E, v_d - v), dtype=float)
        if self.observer is not None:
            tau += self.observer.estimate(dyn, v, x)
        return tau

    def _torque(self, q, v, q_d, v_d, a_d, x) -> np.ndarray:
        tau = self._torque_raw(q, v, q_d, v_d, a_d, x)
        if self.torque_limit is not None:
            np.clip(tau, -self.torque_limit, self.torque_limit, out=tau)
        return tau

    def _state_derivative(self, q, v, q_d, v_d, a_d, x, tau) -> np.ndarray:
        if self.observer is None:
            return np.zeros(0)
        dyn = self._dyn.update(q, v)
        E = dyn.difference(q, q_d)
        pair = self.member_law() if member_pair(self) is not None else None
        if pair is not None:  # a member observer reads the law's own products M_n w, C_n x
            env = vec.law_products(*pair, vec.env_at(dyn, v, v_d, a_d, E, v_d - v))
            return self.observer.rate_env(env, x, tau)  # type: ignore[union-attr]
        return self.observer.derivative(dyn, v, v_d, a_d, E, v_d - v, x, tau)

    # ------------------------------------------------------ real-loop API
    def reset(self, q0: np.ndarray, v0: np.ndarray, dhat0: np.ndarray | None = None) -> None:
        """Start the observer at (q0, v0) with d̂ = ``dhat0`` (default 0); re-read the gains."""
        x0 = self.initial_state(q0, v0, dhat0)
        built_for = self._kernel_built_for
        same = built_for[0] is self.observer and built_for[1] is self.torque_limit
        if same and _step.same_kind(self, self._kernel):
            self._kernel.rearm()  # the same `step`, its coefficients re-read at the next call
        else:  # another observer, limit or kind of law: a new step
            self._set_kernel()
        self._kernel.z[:] = x0

    @property
    def state(self) -> np.ndarray:
        """The observer state x held between `step` calls (a copy; assign to set it)."""
        return self._kernel.z.copy()

    @state.setter
    def state(self, x: np.ndarray) -> None:
        self._kernel.z[:] = check.vector(x, self.state_size, "state")

    @property
    def _x(self) -> np.ndarray:
        return self._kernel.z

    @property
    def output(self) -> StepOutput:
        """What the last `step` left: τ, d̂, E, the saturated joints, and the nominal
        terms a simulator records (`StepOutput`). The same object for the controller's
        life until a `reset` that changes its observer or limit: read it after each step."""
        return self._kernel.output

    @property
    def backend(self) -> str:
        """Which step runs: ``"numba"`` (compiled), ``"numpy"`` (both for the laws and
        observers of this module, from `dobc.equations`) or ``"python"`` (the generic
        step from `law` and the observer's methods: any subclass that overrides `law`)."""
        return self._kernel.backend

    def step(
        self,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        dt: float,
        strict: bool = True,
    ) -> np.ndarray | None:
        """One control period: τ from the measured (q, v) and the reference, then the
        observer state advanced over ``dt`` [s] by explicit Euler. Returns τ [N·m].

        The returned τ is a read-only view of a buffer the controller owns: the next
        `step` overwrites it (copy it to keep it). After the step, `output` holds τ, d̂
        and E (the contract a simulator reads; `applied` if the plant applied another τ).

        For the laws and observers of this module, a step allocates nothing: it
        evaluates M_n, C_n, G_n once on the controller's own Pinocchio ``Data``, then the
        equations of `dobc.equations` — compiled into one call with numba installed
        (the ``fast`` extra; ``DOBC_BACKEND=numpy`` turns it off), else as one matrix
        product those equations define. A subclass that overrides `law` gets the
        generic step, built from `law` and the observer's methods (plain numpy; `dobc
        bench` states its cost). Input is checked as at any API edge — a wrong size, a
        non-number or a non-finite value raises a `DOBCError` naming the argument — at
        the cost of a few shape tests and one finiteness test that every input reaches;
        τ (or the next observer state) overflowing float64 from finite input is refused
        too. With ``strict=False`` (a simulator ending a diverging run) a non-finite
        input or output returns None instead of raising. (For these controllers
        ``self.step`` is the built function itself, bound when the controller is built
        or reset.)
        """
        return self._kernel.step(q, v, q_d, v_d, a_d, dt, strict)

    def applied(self, tau: np.ndarray) -> None:
        """Tell the controller the plant applied ``tau`` instead of the τ its last `step`
        returned (a plant's torque limit): an observer that reads the applied torque
        (the NDOB) corrects its state, and `output`'s τ becomes ``tau``."""
        self._kernel.applied(check.vector(tau, self.nv, "tau"))

    def step_reference(self, q: np.ndarray, v: np.ndarray, ref: Reference, dt: float) -> np.ndarray:
        """`step` with the reference as a `Reference` (q_d, v_d, a_d)."""
        return self.step(q, v, ref.q, ref.v, ref.a, dt)

    def disturbance_estimate_now(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """d̂ from the state held between `step` calls, at the measured (q, v)."""
        q, v = check.vector(q, self.nq, "q"), check.vector(v, self.nv, "v")
        return self._estimate(q, v, self._kernel.z)


def _first_owner(cls: type, name: str) -> type | None:
    return next((c for c in cls.__mro__ if name in c.__dict__), None)


def _states_member(obj: object, base: type, methods: tuple[str, ...]) -> bool:
    """Whether ``obj``'s `member_law` is what runs it: stated below ``base``, and none of
    ``methods`` redefined by a subclass below the class that states it."""
    mro = type(obj).__mro__
    owner = _first_owner(type(obj), "member_law")
    if owner is None or owner is base:
        return False
    owners = [_first_owner(type(obj), m) for m in methods]  # (None: it has no such method)
    return all(o is not None and mro.index(owner) <= mro.index(o) for o in owners)


_STATES: dict[tuple[type, type], bool] = {}

#: What an observer's member functions are, on vectors and in the step.
_OBSERVER_METHODS = ("estimate", "derivative", "initial_state", "rate_env")


def member_pair(ctrl: Controller) -> tuple[type, type | None] | None:
    """The member law and observer (None: without one) that ``ctrl``'s step runs, or
    None if either is its own — a subclass that overrides `Controller.law` below the
    class stating its `Controller.member_law`, or an `Observer` of its own — which the
    generic step runs."""
    obs = ctrl.observer
    kinds = (type(ctrl), type(obs))
    states = _STATES.get(kinds)
    if states is None:  # (the classes decide it: once a pair of classes)
        states = _STATES[kinds] = _states_member(ctrl, Controller, ("law",)) and (
            obs is None or _states_member(obs, Observer, _OBSERVER_METHODS)
        )
    if not states:
        return None
    law = ctrl.member_law()
    if law is None:
        return None
    if obs is None:
        return law[0], None
    pair = obs.member_law()
    return None if pair is None else (law[0], pair[0])


def _member_torque(ctrl: Controller, dyn: NominalDynamics, v, v_d, a_d, E, Edot) -> np.ndarray:
    """τ without d̂ of the member law ``ctrl`` runs (`Controller.member_law`), on vectors."""
    pair = ctrl.member_law()
    assert pair is not None
    law, gains = pair
    return vec.law_torque(
        law, vec.law_products(law, gains, vec.env_at(dyn, v, v_d, a_d, E, Edot)), 0.0
    )


def _check_robot(robot: object, who: str) -> None:
    """A `RobotModel`, or an `InvalidParameterError` naming the controller."""
    from .robot import RobotModel

    if not isinstance(robot, RobotModel):
        raise InvalidParameterError(
            f"{who}: robot must be a dobc.RobotModel, got {type(robot).__name__} {robot!r:.60}"
        )
