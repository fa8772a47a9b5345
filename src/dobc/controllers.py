"""Tracking controllers: the paper's law (7) with its observer, generic over any arm,
the damped DOB, computed torque and PD+.

Each is a `Controller` (`dobc._controller`: the continuous-time pieces and the
real-loop `reset`/`step`) whose law is a built-in member (`dobc.laws`) and whose
observer is one of `dobc.observers`: it keeps the constructor and the attributes a user
builds it with (``mu``, ``psi``, ``kp``, ``kd``, ``beta``) and names the member it runs
(`Controller.member_law`), so its step is the member pair's step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import _validation as check
from ._controller import Controller, _check_robot, _member_torque
from ._step import StepOutput
from .errors import InvalidParameterError
from .laws import ComputedTorque, Paper, PDPlus
from .observers import Observer, PaperObserver, _build_observer

if TYPE_CHECKING:
    from .robot import RobotModel

__all__ = [
    "ComputedTorqueController",
    "Controller",
    "DampedDOBController",
    "PDPlusController",
    "PaperDOBController",
    "StepOutput",
]


class PaperDOBController(Controller):
    """The paper's disturbance-observer-based tracking controller, for any arm.

        τ = M_n(q) q̈_d + C_n(q, q̇) q̇_d + G_n(q) + K_p E + d̂            paper (7)
        ż = φ⁻¹ q̈_d + α q̇_d + μ⁻¹ψ E,   d̂ = z − φ⁻¹ q̇                    paper (8), (9)
        φ⁻¹ = μ⁻¹ψK_p⁻¹ M_n,   α = μ⁻¹ψK_p⁻¹ Ṁ_n,   K_p = μ + I          paper (38), (40)

    Parameters
    ----------
    robot
        The nominal model.
    mu, psi
        The paper's μ and ψ (scalar, as in the paper, or one per joint) [N·m/rad].
        K_p = μ + 1 and the observer bandwidth is β = ψ / (μ K_p) [1/s].
    observer
        False for the law alone, d̂ forced to zero (the ablation).
    torque_limit
        Optional output saturation [N·m].

    With per-joint gains φ⁻¹ = D M_n with D = μ⁻¹ψK_p⁻¹ diagonal, and the observer
    still gives d̂̇ = D(d − d̂) + D C_nᵀ Ė (docs/equations.md §3); the paper's proof assumes
    scalar gains. The law has no damping: see `DampedDOBController`.
    """

    name = "paper"

    def __init__(
        self,
        robot: RobotModel,
        mu: float | np.ndarray,
        psi: float | np.ndarray,
        *,
        observer: bool = True,
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        _check_robot(robot, type(self).__name__)
        self.mu = check.gain(mu, robot.nv, "mu")
        self.psi = check.gain(psi, robot.nv, "psi")
        with np.errstate(over="ignore", under="ignore"):
            self.kp = self.mu + 1.0  # paper (38)
            self.beta = self.psi / (self.mu * self.kp)  # μ⁻¹ψK_p⁻¹, paper (40)
        if not (np.all(np.isfinite(self.beta)) and np.all(self.beta > 0)):
            raise InvalidParameterError(
                f"mu = {self.mu} and psi = {self.psi} give an observer bandwidth"
                f" β = ψ / (μ (μ + 1)) = {self.beta} outside the floating-point range"
            )
        obs = PaperObserver(robot, self.beta, self.kp) if observer else None
        super().__init__(robot, obs, torque_limit=torque_limit)

    @classmethod
    def from_bandwidth(
        cls,
        robot: RobotModel,
        kp: float | np.ndarray,
        observer_bandwidth: float | np.ndarray,
        **kwargs: object,
    ) -> PaperDOBController:
        """Design by (K_p [N·m/rad], β [1/s]): μ = K_p − 1, ψ = β μ K_p (docs/equations.md §10)."""
        _check_robot(robot, cls.__name__)
        kp_arr = check.gain(kp, robot.nv, "kp")
        if np.any(kp_arr <= 1.0):
            raise InvalidParameterError(
                f"kp must be > 1 for the paper's law (K_p = μ + 1 with μ > 0), got {kp_arr}"
            )
        beta = check.gain(observer_bandwidth, robot.nv, "observer_bandwidth")
        mu = kp_arr - 1.0
        with np.errstate(over="ignore"):
            psi = beta * mu * kp_arr  # docs/equations.md §10
        if not np.all(np.isfinite(psi)):
            raise InvalidParameterError(
                f"kp = {kp_arr} and observer_bandwidth = {beta} give ψ = β μ K_p = {psi},"
                " outside the floating-point range"
            )
        return cls(robot, mu, psi, **kwargs)  # type: ignore[arg-type]

    @property
    def observer_bandwidth(self) -> np.ndarray:
        """β = ψ / (μ (μ + 1)) per joint [1/s]."""
        return self.beta.copy()

    def member_law(self) -> tuple[type, dict[str, np.ndarray]]:
        return Paper, {"kp": self.kp}  # paper (7)

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        return _member_torque(self, dyn, v, v_d, a_d, E, Edot)


# ------------------------------------------------------------------ beyond the paper
class DampedDOBController(Controller):
    """The paper's law with damping, and an observer consistent with it (docs/equations.md §7).

        τ = M_n(q) q̈_d + C_n(q, q̇) q̇_d + G_n(q) + K_p E + K_d Ė + d̂     paper (7) + K_d Ė

    Without d̂ the error dynamics are M_n Ë + (C_n + K_d) Ė + K_p E = −E_d: the K_d Ė
    term dissipates the energy that the paper's (11) conserves. The observer must know
    the damping, else below its bandwidth d̂ learns −K_d Ė and cancels it; the default
    ``observer="paper"`` is the paper's (8) with β K_d Ė − β C_nᵀ Ė added to ż, which
    restores d̂̇ = β (d − d̂) (no Ė coupling).

    Parameters
    ----------
    robot
        The nominal model.
    kp
        Stiffness K_p [N·m/rad], scalar or one per joint (> 0).
    kd
        Damping K_d [N·m·s/rad], scalar or one per joint (≥ 0).
    observer_bandwidth
        β = L [rad/s] of the observer, scalar or one per joint (> 0); required with an
        observer given by name; with ``observer=None`` it is ignored with a `UserWarning`
        (`without_observer` gives the ablation of a built controller).
    observer
        ``"paper"``: `PaperObserver` (gain β, the law's K_p and K_d, decoupled);
        ``"ndob"``: `TorqueNDOB` with bandwidth β; ``None`` or ``"none"``: d̂ = 0;
        or an `Observer` instance (then no ``observer_bandwidth``).
    torque_limit
        Optional symmetric output saturation [N·m]. With saturation only ``"ndob"``
        (which sees the applied torque) keeps d̂̇ = β (d − d̂).

    Unsaturated, ``"paper"`` and ``"ndob"`` are the same observer: substituting this law
    for τ in the NDOB's ż = L(τ + C_nᵀv − G_n − d̂) gives the decoupled paper ż term for
    term (also after Euler discretisation). They differ only when τ saturates. With
    ``observer="ndob"`` this is `PDPlusController` with a `TorqueNDOB`.
    """

    name = "damped_dob"

    def __init__(
        self,
        robot: RobotModel,
        kp: float | np.ndarray,
        kd: float | np.ndarray,
        observer_bandwidth: float | np.ndarray | None = None,
        *,
        observer: str | Observer | None = "paper",
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        _check_robot(robot, type(self).__name__)
        self.kp = check.gain(kp, robot.nv, "kp")
        self.kd = check.gain(kd, robot.nv, "kd", strictly_positive=False)
        paper_obs = None
        if isinstance(observer, str) and observer == "paper" and observer_bandwidth is not None:
            beta = check.gain(observer_bandwidth, robot.nv, "observer_bandwidth")
            # docs/equations.md §7
            paper_obs = PaperObserver(robot, beta, self.kp, self.kd, decouple=True)
        obs = _build_observer(
            robot, observer, observer_bandwidth, controller=type(self).__name__, paper=paper_obs
        )
        super().__init__(robot, obs, torque_limit=torque_limit)

    def member_law(self) -> tuple[type, dict[str, np.ndarray]]:
        return PDPlus, {"kp": self.kp, "kd": self.kd}  # paper (7) plus K_d Ė (§7)

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        return _member_torque(self, dyn, v, v_d, a_d, E, Edot)


class _PDWithObserver(Controller):
    """A law with gains (K_p, K_d) beside an observer that needs only the applied torque
    (the NDOB, or a custom one): what computed torque and PD+ share."""

    def __init__(
        self,
        robot: RobotModel,
        kp: float | np.ndarray,
        kd: float | np.ndarray,
        *,
        observer: str | Observer | None = None,
        observer_bandwidth: float | np.ndarray | None = None,
        torque_limit: float | np.ndarray | None = None,
    ) -> None:
        _check_robot(robot, type(self).__name__)
        self.kp = check.gain(kp, robot.nv, "kp")
        self.kd = check.gain(kd, robot.nv, "kd", strictly_positive=False)
        obs = _build_observer(
            robot, observer, observer_bandwidth, controller=type(self).__name__, paper=False
        )
        super().__init__(robot, obs, torque_limit=torque_limit)


class ComputedTorqueController(_PDWithObserver):
    """Computed torque (inverse dynamics) with PD on the error, plus optional d̂.

        τ = M_n(q) (q̈_d + K_d Ė + K_p E) + C_n(q, q̇) q̇ + G_n(q) + d̂

    On the nominal model the error dynamics are Ë + K_d Ė + K_p E = −M_n⁻¹ E_d:
    decoupled, each joint a second-order system of natural frequency √K_p and damping
    ratio K_d / (2√K_p), whatever the configuration.

    Parameters
    ----------
    robot
        The nominal model.
    kp
        Inertia-normalised stiffness K_p = ω² [1/s²], scalar or one per joint (> 0).
    kd
        Inertia-normalised damping K_d = 2ζω [1/s], scalar or one per joint (≥ 0).
    observer
        ``None`` or ``"none"`` (d̂ = 0), ``"ndob"`` (`TorqueNDOB`, bandwidth
        ``observer_bandwidth``) or an `Observer` instance. The paper's observer is
        refused: its ż (paper (8)) assumes the paper's law.
    observer_bandwidth
        L [rad/s], scalar or one per joint; required with ``observer="ndob"``.
    torque_limit
        Optional symmetric output saturation [N·m].
    """

    name = "computed_torque"

    def member_law(self) -> tuple[type, dict[str, np.ndarray]]:
        return ComputedTorque, {"kp": self.kp, "kd": self.kd}

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        return _member_torque(self, dyn, v, v_d, a_d, E, Edot)


class PDPlusController(_PDWithObserver):
    """PD+ (Paden & Panja 1988): feedforward along the reference plus PD, optional d̂.

        τ = M_n(q) q̈_d + C_n(q, q̇) q̇_d + G_n(q) + K_p E + K_d Ė + d̂

    The law of `DampedDOBController`; globally asymptotically stable on the nominal
    model for positive definite K_p, K_d (error dynamics M_n Ë + (C_n + K_d) Ė + K_p E
    = −E_d, with Ṁ_n − 2C_n skew).

    Parameters
    ----------
    robot
        The nominal model.
    kp
        Stiffness K_p [N·m/rad], scalar or one per joint (> 0).
    kd
        Damping K_d [N·m·s/rad], scalar or one per joint (≥ 0).
    observer
        ``None`` or ``"none"`` (d̂ = 0), ``"ndob"`` (`TorqueNDOB`, bandwidth
        ``observer_bandwidth``) or an `Observer` instance other than the paper's (for
        the paper's observer with this law use `DampedDOBController`).
    observer_bandwidth
        L [rad/s], scalar or one per joint; required with ``observer="ndob"``.
    torque_limit
        Optional symmetric output saturation [N·m].
    """

    name = "pd_plus"

    def member_law(self) -> tuple[type, dict[str, np.ndarray]]:
        return PDPlus, {"kp": self.kp, "kd": self.kd}

    def law(self, dyn, v, v_d, a_d, E, Edot):  # type: ignore[override]
        return _member_torque(self, dyn, v, v_d, a_d, E, Edot)
