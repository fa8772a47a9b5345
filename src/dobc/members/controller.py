"""The controller of a member law and observer: a `dobc.Controller` like the built-ins.

Its real-loop `step` is the pair's step (`dobc.members.compile`); its continuous-time
pieces (`Controller.torque`, `state_derivative`, for `dobc.simulate`'s continuous mode)
call the same functions on whole vectors (without ``dt``: a function that reads it runs
sampled only). The observer is wrapped as a
`dobc.observers.Observer` (`MemberObserver`), so whatever reads a controller's observer
— its gain, its state size, its estimate — reads a member's the same way.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..controllers import Controller
from ..errors import InvalidParameterError
from ..observers import Observer, _gains_text
from .law import PRODUCTS, Law, ObserverLaw

if TYPE_CHECKING:
    from .._dynamics import NominalDynamics
    from ..robot import RobotModel


class _Env(dict):
    """The vocabulary on whole vectors at one state: the products with M_n and C_n
    computed when a function first reads them."""

    def __init__(self, dyn: NominalDynamics, values: dict[str, Any]) -> None:
        super().__init__(values)
        self.dyn = dyn

    def __missing__(self, name: str) -> np.ndarray:
        if name not in PRODUCTS or name in ("Mw", "Cx"):
            raise KeyError(name)
        mat, vec = PRODUCTS[name]
        M, C = self.dyn.M, self.dyn.C
        value = (C.T if mat == "CT" else M if mat == "M" else C) @ self[vec]
        self[name] = value
        return value


def _env(dyn: NominalDynamics, q, v, q_d, v_d, a_d) -> _Env:
    """The vocabulary at one state for the continuous-time pieces (no ``dt``: they are
    the equations without a period)."""
    E = dyn.difference(q, q_d)
    env = {"v": v, "v_d": v_d, "a_d": a_d, "E": E, "Ed": v_d - v}
    if dyn.nq == dyn.nv:
        env["q"], env["q_d"] = q, q_d
    env["G"], env["m"] = dyn.G.copy(), np.diagonal(dyn.M).copy()
    return _Env(dyn, env)


def _call(member: type, fname: str, env: Mapping[str, Any], fn=None, args=None) -> Any:
    """``member.fname`` on ``env``'s values, a missing one named (``fn``, ``args``: a
    function outside `spec`, e.g. ``initial``)."""
    if fn is None:
        fn, args = member.spec()[fname]  # type: ignore[attr-defined]
    try:
        values = [env[a] for a in args]
    except KeyError as exc:
        name = exc.args[0]
        why = (
            "which the continuous-time pieces do not have (they are the equations without a"
            " period): simulate it sampled"
            if name == "dt"
            else "the law's product, known beside a member law only"
            if name in ("Mw", "Cx")
            else "which this arm does not give per joint (nq ≠ nv)"
            if name in ("q", "q_d")
            else "which is not in its vocabulary"
        )
        raise InvalidParameterError(f"{member.__name__}.{fname} reads {name!r}, {why}") from None
    return fn(*values)


class MemberObserver(Observer):
    """An `ObserverLaw` instance on one robot, as a `dobc.observers.Observer`:
    ``gain`` is its bandwidth gain (ones if it names none), the state is its k states
    per joint, state-major."""

    def __init__(self, robot: RobotModel, law: ObserverLaw) -> None:
        cls = type(law)
        self.law = law
        self.member = cls
        self.values = cls.resolve_gains(robot, law.values)
        bw = cls.bandwidth if cls.bandwidth in self.values else None
        super().__init__(robot, self.values[bw] if bw is not None else np.ones(robot.nv))
        self.k = cls.states

    @property
    def state_size(self) -> int:
        return self.k * self.nv

    def member_law(self) -> tuple[type[ObserverLaw], dict[str, np.ndarray]]:
        return self.member, self.values

    def __repr__(self) -> str:
        gains = ", ".join(f"{g}={_gains_text(v)}" for g, v in self.values.items())
        return f"{self.member.__name__}(nv={self.nv}, {gains})"

    def _states(self, z: np.ndarray) -> dict[str, np.ndarray]:
        names = self.member.state_names()
        return {name: z[s * self.nv : (s + 1) * self.nv] for s, name in enumerate(names)}

    def estimate_env(self, env: _Env, z: np.ndarray) -> np.ndarray:
        full = _Env(env.dyn, {**env, **self.values, **self._states(z)})
        return np.broadcast_to(_call(self.member, "estimate", full), (self.nv,)).astype(float)

    def rate_env(self, env: _Env, z: np.ndarray, tau: np.ndarray) -> np.ndarray:
        full = _Env(env.dyn, {**env, **self.values, **self._states(z), "tau": tau})
        full["dhat"] = self.estimate_env(env, z)
        rates = _call(self.member, "rate", full)
        rates = (rates,) if self.k == 1 else tuple(rates)
        return np.concatenate([np.broadcast_to(r, (self.nv,)) for r in rates]).astype(float)

    # the Observer interface, on a state's nominal dynamics
    def estimate(self, dyn: NominalDynamics, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        zero = np.zeros(self.nv)
        q = dyn._q  # the state `dyn` was last updated at
        return self.estimate_env(_env(dyn, q, v, q, zero, zero), z)

    def derivative(self, dyn, v, v_d, a_d, E, Edot, z, tau):  # type: ignore[override]
        q = dyn._q
        return self.rate_env(_env(dyn, q, v, _integrate(dyn, q, E), v_d, a_d), z, tau)

    def initial_state(self, dyn: NominalDynamics, v: np.ndarray, dhat0: np.ndarray) -> np.ndarray:
        """The states whose estimate is ``dhat0``: the member's ``initial`` if it has one,
        else the first state solved from its (affine) estimate, the others 0."""
        q = dyn._q
        zero = np.zeros(self.nv)
        env = _env(dyn, q, v, q, zero, zero)
        init = getattr(self.member, "initial", None)
        if init is not None:
            args = tuple(inspect.signature(init).parameters)
            full = _Env(dyn, {**env, **self.values, "dhat0": dhat0})
            states = _call(self.member, "initial", full, init, args)
            states = (states,) if self.k == 1 else tuple(states)
            return np.concatenate([np.broadcast_to(s, (self.nv,)) for s in states]).astype(float)
        z = np.zeros(self.state_size)
        e0 = self.estimate_env(env, z)
        z[: self.nv] = 1.0
        slope = self.estimate_env(env, z) - e0
        if not np.all(np.isfinite(slope)) or np.any(slope == 0.0):
            raise InvalidParameterError(
                f"{self.member.__name__}: cannot start its state at a wanted d̂ (its estimate"
                " does not depend on its first state); give it an initial(dhat0, ...)"
            )
        z[:] = 0.0
        z[: self.nv] = (dhat0 - e0) / slope
        return z


def _integrate(dyn: NominalDynamics, q: np.ndarray, E: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    return pin.integrate(dyn.model, q, E)


class MemberController(Controller):
    """The controller of a member `Law` with gains ``gains`` and an optional
    `ObserverLaw` instance (`Law.controller` builds it)."""

    def __init__(
        self,
        robot: RobotModel,
        law: type[Law],
        gains: Mapping[str, object],
        observer: ObserverLaw | None = None,
        *,
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        from ..controllers import _check_robot

        _check_robot(robot, f"{law.__name__}.controller")
        if not (isinstance(law, type) and issubclass(law, Law)):
            raise InvalidParameterError(f"law must be a dobc.Law subclass, got {law!r:.60}")
        if observer is not None and not isinstance(observer, ObserverLaw):
            raise InvalidParameterError(
                f"{law.__name__}.controller: observer must be a dobc.ObserverLaw instance or"
                f" None, got {observer!r:.60}"
            )
        law.spec()
        self.law_class = law
        self.name = law.name
        self.gains = law.resolve_gains(robot, gains)
        self.observer_law = observer
        obs = MemberObserver(robot, observer) if observer is not None else None
        self.observer_gains = obs.values if obs is not None else {}
        super().__init__(robot, obs, torque_limit=torque_limit)

    def __repr__(self) -> str:
        parts = [f"robot={self.robot.name!r}", f"nv={self.nv}"]
        parts += [f"{g}={_gains_text(v)}" for g, v in self.gains.items()]
        parts.append(
            f"observer={self.observer!r}" if self.observer is not None else "observer=None"
        )
        return f"{self.law_class.__name__}.controller({', '.join(parts)})"

    @property
    def observer_kind(self) -> str:
        return "none" if self.observer_law is None else type(self.observer_law).name

    def member_law(self) -> tuple[type[Law], dict[str, np.ndarray]]:
        return self.law_class, self.gains

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        q = dyn._q
        return self._law_torque(dyn, q, v, _integrate(dyn, q, E), v_d, a_d, np.zeros(self.nv))

    def _law_env(self, dyn, q, v, q_d, v_d, a_d) -> _Env:
        """The vocabulary with the law's gains and its products M_n w, C_n x."""
        env = _env(dyn, q, v, q_d, v_d, a_d)
        env.update(self.gains)
        w, x = _call(self.law_class, "vectors", env)
        env["Mw"] = dyn.M @ np.broadcast_to(w, (self.nv,))
        env["Cx"] = dyn.C @ np.broadcast_to(x, (self.nv,))
        return env

    def _law_torque(self, dyn, q, v, q_d, v_d, a_d, dhat) -> np.ndarray:
        env = self._law_env(dyn, q, v, q_d, v_d, a_d)
        env["dhat"] = dhat
        return np.broadcast_to(_call(self.law_class, "torque", env), (self.nv,)).astype(float)

    def _torque_raw(self, q, v, q_d, v_d, a_d, x) -> np.ndarray:
        dyn = self._dyn.update(q, v)
        dhat = self._estimate(q, v, x)
        return self._law_torque(dyn, q, v, q_d, v_d, a_d, dhat)

    def _state_derivative(self, q, v, q_d, v_d, a_d, x, tau) -> np.ndarray:
        if self.observer is None:
            return np.zeros(0)
        dyn = self._dyn.update(q, v)
        assert isinstance(self.observer, MemberObserver)
        return self.observer.rate_env(self._law_env(dyn, q, v, q_d, v_d, a_d), x, tau)

    def without_observer(self) -> MemberController:
        """The same law, gains and torque limit with d̂ = 0 (a new controller)."""
        return MemberController(
            self.robot, self.law_class, self.gains, None, torque_limit=self.torque_limit
        )
