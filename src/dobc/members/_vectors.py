"""A member's functions on whole vectors at one state: the continuous-time pieces of
every controller whose law or observer is a member (`dobc.Controller.law`, the
observers' ``derivative`` and ``estimate``), the built-ins included.

`Env` is the vocabulary at one state (`dobc.members.law.VOCABULARY`): the products with
M_n and C_n, and q_d, computed when a function first reads them.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..errors import InvalidParameterError
from .law import PRODUCTS

if TYPE_CHECKING:
    from .._dynamics import NominalDynamics


class Env(dict):
    """The vocabulary on whole vectors at one state of ``dyn`` (see the module)."""

    def __init__(self, dyn: NominalDynamics, values: dict[str, Any]) -> None:
        super().__init__(values)
        self.dyn = dyn

    def __missing__(self, name: str) -> np.ndarray:
        if name == "m":  # the joints' inertias M_n,ii
            value = np.diagonal(self.dyn.M)
        elif name == "q_d" and "q" in self:  # q ⊕ E (nq = nv: the same as q + E)
            value = pin.integrate(self.dyn.model, self["q"], self["E"])
        elif name in PRODUCTS and name not in ("Mw", "Cx"):
            mat, vec = PRODUCTS[name]
            M, C = self.dyn.M, self.dyn.C
            value = (C.T if mat == "CT" else M if mat == "M" else C) @ self[vec]
        else:
            raise KeyError(name)
        self[name] = value
        return value


def env_at(dyn: NominalDynamics, v, v_d, a_d, E, Ed) -> Env:
    """The vocabulary at the state ``dyn`` was last updated at (no ``dt``: the
    continuous-time pieces are the equations without a period)."""
    env: dict[str, Any] = {"v": v, "v_d": v_d, "a_d": a_d, "E": E, "Ed": Ed}
    if dyn.nq == dyn.nv:
        env["q"] = dyn._q
    env["G"] = dyn.G
    return Env(dyn, env)


def call(member: type, fname: str, env: Mapping[str, Any], fn=None, args=None) -> Any:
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


def per_joint(value: Any, n: int) -> np.ndarray:
    """``value`` as a new float vector of n (a scalar broadcast)."""
    a = np.asarray(value, dtype=float)
    if a.shape == (n,):
        return a.copy() if a is value else a  # (never an input's own array)
    return np.broadcast_to(a, (n,)).copy()


def law_products(law: type, gains: Mapping[str, np.ndarray], env: Env) -> Env:
    """``env`` with the law's gains and its products M_n w, C_n x (in place)."""
    env.update(gains)
    w, x = call(law, "vectors", env)
    n = env.dyn.nv
    env["Mw"] = env.dyn.M @ np.broadcast_to(w, (n,))
    env["Cx"] = env.dyn.C @ np.broadcast_to(x, (n,))
    return env


def law_torque(law: type, env: Env, dhat: np.ndarray | float) -> np.ndarray:
    """The law's τ (with ``dhat``) on ``env`` (`law_products`')."""
    env["dhat"] = dhat
    return per_joint(call(law, "torque", env), env.dyn.nv)


def states_of(member: type, z: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """An observer's state vector (state-major) as its named states."""
    if member.states == 1:
        return {"z": z}
    return {name: z[s * n : (s + 1) * n] for s, name in enumerate(member.state_names())}


def _with(member: type, gains: Mapping[str, np.ndarray], env: Env, z: np.ndarray) -> Env:
    """A copy of ``env`` with the observer's gains and its states at ``z``."""
    full = Env(env.dyn, env)
    full.update(gains)
    full.update(states_of(member, z, env.dyn.nv))
    return full


def estimate(member: type, gains: Mapping[str, np.ndarray], env: Env, z: np.ndarray) -> np.ndarray:
    """The observer's d̂ on ``env`` at the state ``z``."""
    return per_joint(call(member, "estimate", _with(member, gains, env, z)), env.dyn.nv)


def rate(
    member: type, gains: Mapping[str, np.ndarray], env: Env, z: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """The observer's ż (state-major) on ``env`` at the state ``z`` with τ = ``tau``."""
    n = env.dyn.nv
    full = _with(member, gains, env, z)
    full["dhat"] = per_joint(call(member, "estimate", full), n)  # (its products kept)
    full["tau"] = tau
    rates = call(member, "rate", full)
    if member.states == 1:
        return per_joint(rates, n)
    return np.concatenate([np.broadcast_to(r, (n,)) for r in rates]).astype(float)


def initial(
    member: type, gains: Mapping[str, np.ndarray], env: Env, dhat0: np.ndarray
) -> np.ndarray:
    """The states whose estimate is ``dhat0``: the member's ``initial`` if it has one,
    else the first state solved from its (affine) estimate, the others 0."""
    n = env.dyn.nv
    init = getattr(member, "initial", None)
    if init is not None:
        args = tuple(inspect.signature(init).parameters)
        full = Env(env.dyn, {**env, **gains, "dhat0": dhat0})
        states = call(member, "initial", full, init, args)
        states = (states,) if member.states == 1 else tuple(states)
        return np.concatenate([np.broadcast_to(s, (n,)) for s in states]).astype(float)
    z = np.zeros(member.states * n)
    e0 = estimate(member, gains, env, z)
    z[:n] = 1.0
    slope = estimate(member, gains, env, z) - e0
    if not np.all(np.isfinite(slope)) or np.any(slope == 0.0):
        raise InvalidParameterError(
            f"{member.__name__}: cannot start its state at a wanted d̂ (its estimate does"
            " not depend on its first state); give it an initial(dhat0, ...)"
        )
    z[:] = 0.0
    z[:n] = (dhat0 - e0) / slope
    return z
