"""Disturbance observers: the paper's (docs/equations.md §3, §7) and the torque-based NDOB (§8).

Every observer has one interface. Its state z (size nv) gives the estimate
d̂ = z − p(q, v) with p = L M_n(q) v, L a per-joint gain; `derivative` gives ż from
the nominal dynamics at the current state, the reference, the tracking error and the
torque actually applied. A controller owns its observer and evaluates the nominal
dynamics once for both.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from . import _validation as check
from . import equations as eq
from .errors import DimensionError, InvalidParameterError, UnknownNameError

if TYPE_CHECKING:
    from ._dynamics import NominalDynamics
    from .robot import RobotModel

__all__ = ["Observer", "PaperObserver", "TorqueNDOB"]


def _gains_text(values: np.ndarray) -> str:
    """Per-joint gains for a repr: one figure if they are all equal, else the range."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size and np.allclose(v, v[0], rtol=1e-9, atol=0.0):
        return f"{v[0]:.4g}"
    return f"[{v.min():.4g} … {v.max():.4g}]" if v.size else "[]"


class Observer(ABC):
    """A disturbance observer with state z (size nv) and estimate d̂ = z − L M_n(q) v."""

    #: Per-joint observer gain L [1/s]: p = L M_n v (for the paper's observer L = β).
    gain: np.ndarray

    def __init__(self, robot: RobotModel, gain: float | np.ndarray) -> None:
        self.nv = robot.nv
        self.gain = check.gain(gain, robot.nv, "observer gain")
        self._p = np.zeros(self.nv)

    @property
    def state_size(self) -> int:
        """Size of the observer state z."""
        return self.nv

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nv={self.nv}, gain={_gains_text(self.gain)})"

    def member_law(self) -> tuple[type, dict[str, np.ndarray]] | None:
        """The `dobc.ObserverLaw` this observer is, with its gains by name as it holds
        them now; None for an observer of its own (the generic step runs it)."""
        return None

    def p(self, dyn: NominalDynamics, v: np.ndarray) -> np.ndarray:
        """p(q, v) = φ⁻¹ v = L M_n(q) v (paper (32), (49))."""
        return self.gain * (dyn.M @ v)

    def phi_inv(self, dyn: NominalDynamics) -> np.ndarray:
        """φ⁻¹(q) = L M_n(q) (paper (40); β M_n for scalar gains)."""
        return self.gain[:, None] * dyn.M

    def alpha(self, dyn: NominalDynamics) -> np.ndarray:
        """α = dφ⁻¹/dt = L Ṁ_n(q, v) (paper (48))."""
        return self.gain[:, None] * dyn.Mdot

    def initial_state(self, dyn: NominalDynamics, v: np.ndarray, dhat0: np.ndarray) -> np.ndarray:
        """z(0) = p(q(0), v(0)) + d̂₀, so that d̂(0) = d̂₀."""
        return self.p(dyn, v) + dhat0

    def estimate(self, dyn: NominalDynamics, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """d̂ = z − p(q, v) [N·m] (paper (9))."""
        return eq.disturbance_estimate(z, dyn.M @ v, self.gain)

    @abstractmethod
    def derivative(
        self,
        dyn: NominalDynamics,
        v: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        E: np.ndarray,
        Edot: np.ndarray,
        z: np.ndarray,
        tau: np.ndarray,
    ) -> np.ndarray:
        """ż at the current state; ``tau`` is the torque actually applied [N·m]."""


class PaperObserver(Observer):
    """The paper's observer (8)–(10), generalised to n DOF, optionally made consistent
    with a damped law.

        ż = L [M_n a_d + Ṁ_n v_d + K_p E + K_d Ė − c C_nᵀ Ė]

    With ``kd = 0`` and ``decouple = False`` this is exactly paper (8):
    L M_n = φ⁻¹, L Ṁ_n = α and L K_p = μ⁻¹ψ. It is designed for the law
    τ = M_n a_d + C_n v_d + G_n + K_p E + K_d Ė + d̂ and, under it, gives

        d̂̇ = L (d − d̂) + (1 − c) L C_nᵀ Ė                  (docs/equations.md §3, §7)

    so with ``decouple = True`` (c = 1) d̂ is a first-order lag of d with bandwidth L.
    It uses the law's structure, not the applied torque: beside another law, use
    `TorqueNDOB`.
    """

    def __init__(
        self,
        robot: RobotModel,
        gain: float | np.ndarray,
        kp: float | np.ndarray,
        kd: float | np.ndarray = 0.0,
        *,
        decouple: bool = False,
    ) -> None:
        super().__init__(robot, gain)
        self.kp = check.gain(kp, robot.nv, "kp")
        self.kd = check.gain(kd, robot.nv, "kd", strictly_positive=False)
        self.decouple = bool(decouple)

    def __repr__(self) -> str:
        return (
            f"PaperObserver(nv={self.nv}, gain={_gains_text(self.gain)},"
            f" kp={_gains_text(self.kp)}, kd={_gains_text(self.kd)}, decouple={self.decouple})"
        )

    def derivative(self, dyn, v, v_d, a_d, E, Edot, z, tau):  # type: ignore[override]
        # paper (8), with Ṁ_n q̇_d − c C_nᵀ Ė = C_n q̇_d + C_nᵀ x (docs/equations.md §7, §14)
        x = v if self.decouple else v_d
        return eq.paper_observer_rate(
            dyn.M @ a_d, dyn.C @ v_d, dyn.C.T @ x, E, Edot, self.kp, self.kd, self.gain
        )


class TorqueNDOB(Observer):
    """The torque-based nonlinear disturbance observer (Chen et al. 2000; docs/equations.md §8).

        ż = L (τ + C_nᵀ v − G_n + p − z),   d̂ = z − p,   p = L M_n(q) v
        ⇒  d̂̇ = L (d − d̂)

    ``bandwidth`` L [rad/s] is a scalar or one per joint. It needs only the applied
    torque τ (after saturation), so it works beside any control law.
    """

    def __init__(self, robot: RobotModel, bandwidth: float | np.ndarray) -> None:
        super().__init__(robot, check.gain(bandwidth, robot.nv, "bandwidth"))

    @property
    def bandwidth(self) -> np.ndarray:
        """Per-joint bandwidth L [rad/s]."""
        return self.gain

    def __repr__(self) -> str:
        return f"TorqueNDOB(nv={self.nv}, bandwidth={_gains_text(self.gain)})"

    def derivative(self, dyn, v, v_d, a_d, E, Edot, z, tau):  # type: ignore[override]
        dhat = self.estimate(dyn, v, z)  # z − p: ż = L (τ + C_nᵀ v − G_n + p − z)
        return eq.ndob_rate(tau, dyn.C.T @ v, dyn.G, dhat, self.gain)


# ------------------------------------------------------------------ by name
def _build_observer(
    robot: RobotModel,
    observer: object,
    observer_bandwidth: float | np.ndarray | None,
    *,
    controller: str,
    paper: PaperObserver | bool | None,
) -> Observer | None:
    """The observer a controller asked for by name (or given as an instance).

    ``paper`` is the factory result for ``"paper"``: a `PaperObserver` built for the
    controller's law, or False when the law has none consistent with it (then
    ``"paper"`` is refused). ``observer_bandwidth`` without an observer is ignored with
    a `UserWarning`: it is most likely a forgotten ``observer=`` (PD+ and computed torque
    default to none), and an error would break code that passes `default_gains` whole.
    """
    known = ("paper", "ndob", "none") if paper is not False else ("ndob", "none")
    if observer is None or (isinstance(observer, str) and observer == "none"):
        if observer_bandwidth is not None:
            warnings.warn(
                f"{controller}: observer_bandwidth is ignored with observer={observer!r}"
                " (d̂ = 0); pass observer='ndob' (or 'paper') to use it, or leave it out",
                UserWarning,
                stacklevel=3,  # the line that built the controller
            )
        return None
    if isinstance(observer, Observer):
        if observer_bandwidth is not None:
            raise InvalidParameterError(
                f"observer_bandwidth given to {controller} together with an Observer instance;"
                " give the bandwidth to the observer itself"
            )
        if observer.nv != robot.nv:
            raise DimensionError(
                f"observer is built for nv = {observer.nv}, the robot {robot.name!r} has"
                f" nv = {robot.nv}"
            )
        if isinstance(observer, PaperObserver) and paper is False:
            raise InvalidParameterError(_paper_refusal(controller))
        return observer
    if not isinstance(observer, str):
        raise InvalidParameterError(
            f"observer must be one of {', '.join(repr(k) for k in known)}, None or an"
            f" Observer, got {observer!r}"
        )
    if observer not in known:
        if observer == "paper":
            raise InvalidParameterError(_paper_refusal(controller))
        raise UnknownNameError(
            f"unknown observer {check.quoted(observer)} for {controller}; known: {', '.join(known)}"
        )
    if observer_bandwidth is None:
        raise InvalidParameterError(
            f"observer_bandwidth [rad/s] is required by {controller} with observer={observer!r}"
        )
    bandwidth = check.gain(observer_bandwidth, robot.nv, "observer_bandwidth")
    if observer == "ndob":
        return TorqueNDOB(robot, bandwidth)
    assert isinstance(paper, PaperObserver)  # "paper" is known only when one is given
    return paper


def _paper_refusal(controller: str) -> str:
    return (
        f"{controller} cannot use the paper's observer: its ż (paper (8)) assumes the law"
        " τ = M_n a_d + C_n v_d + G_n + K_p E (+ K_d Ė) + d̂, so beside another law d̂ does"
        " not converge to d; use observer='ndob' (TorqueNDOB, which needs only the applied"
        " torque), or DampedDOBController for the paper's observer with damping"
    )
