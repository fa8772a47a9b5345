"""An observer that is a member (`dobc.ObserverLaw`) on one robot, as an `Observer`:
what a controller, a simulator and a comparison read of any observer."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..members import _vectors as vec
from ..members.law import ObserverLaw
from ._base import Observer, _gains_text

if TYPE_CHECKING:
    from .._dynamics import NominalDynamics
    from ..robot import RobotModel


class MemberObserver(Observer):
    """An `ObserverLaw` instance on one robot: ``gain`` is its bandwidth gain (ones if it
    names none), the state its k states per joint, state-major. Its methods are the
    member's functions on whole vectors; subclasses (`dobc.PaperObserver`,
    `dobc.TorqueNDOB`) give their member and gains by `member_law` instead of an
    instance."""

    def __init__(self, robot: RobotModel, law: ObserverLaw) -> None:
        cls = type(law)
        self.law = law
        self.values = cls.resolve_gains(robot, law.values)
        bw = cls.bandwidth if cls.bandwidth in self.values else None
        super().__init__(robot, self.values[bw] if bw is not None else np.ones(robot.nv))

    def member_law(self) -> tuple[type[ObserverLaw], dict[str, np.ndarray]]:
        return type(self.law), self.values

    @property
    def member(self) -> type[ObserverLaw]:
        """The member class."""
        return self.member_law()[0]

    @property
    def state_size(self) -> int:
        return self.member.states * self.nv

    def __repr__(self) -> str:
        member, gains = self.member_law()
        text = ", ".join(f"{g}={_gains_text(v)}" for g, v in gains.items())
        return f"{member.__name__}(nv={self.nv}, {text})"

    # on an `Env` the caller built (a member controller gives the law's products)
    def rate_env(self, env: vec.Env, z: np.ndarray, tau: np.ndarray) -> np.ndarray:
        member, gains = self.member_law()
        return vec.rate(member, gains, env, z, tau)

    def _products(self, env: vec.Env) -> None:
        """The law's products M_n w, C_n x where the observer is used without its law
        (none: a member observer that reads them needs a member law beside it)."""

    # the Observer interface, on a state's nominal dynamics
    def estimate(self, dyn: NominalDynamics, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        # (d̂ reads the measured state alone: the reference is no argument of estimate)
        member, gains = self.member_law()
        env = vec.Env(dyn, gains)
        env["v"], env["G"] = v, dyn.G
        if dyn.nq == dyn.nv:
            env["q"] = dyn._q
        env.update(vec.states_of(member, z, self.nv))
        return vec.per_joint(vec.call(member, "estimate", env), self.nv)

    def derivative(self, dyn, v, v_d, a_d, E, Edot, z, tau):  # type: ignore[override]
        member, gains = self.member_law()
        env = vec.Env(dyn, gains)  # (one vocabulary for d̂ and ż: products computed once)
        env.update(v=v, v_d=v_d, a_d=a_d, E=E, Ed=Edot, G=dyn.G, tau=tau)
        if dyn.nq == dyn.nv:
            env["q"] = dyn._q
        self._products(env)
        env.update(vec.states_of(member, z, self.nv))
        env["dhat"] = vec.per_joint(vec.call(member, "estimate", env), self.nv)
        rates = vec.call(member, "rate", env)
        if member.states == 1:
            return vec.per_joint(rates, self.nv)
        return np.concatenate([np.broadcast_to(r, (self.nv,)) for r in rates]).astype(float)

    def initial_state(self, dyn: NominalDynamics, v: np.ndarray, dhat0: np.ndarray) -> np.ndarray:
        """The states whose estimate is ``dhat0``: the member's ``initial`` if it has one,
        else the first state solved from its (affine) estimate, the others 0."""
        member, gains = self.member_law()
        zero = np.zeros(self.nv)
        return vec.initial(member, gains, vec.env_at(dyn, v, zero, zero, zero, -v), dhat0)
