"""The paper's disturbance observer (paper (8)–(10); docs/equations.md §3, §7), as two
built-in members — as printed, and decoupled for a damped law — and `PaperObserver`,
the observer a controller is given.

    ż = L (M_n q̈_d + C_n q̇_d + C_nᵀ y + K_p E + K_d Ė),   d̂ = z − L M_n q̇

with y = q̇_d as printed (its Ṁ_n q̇_d = C_n q̇_d + C_nᵀ q̇_d), y = q̇ decoupled. M_n q̈_d
and C_n q̇_d are the products of the laws it is designed for (paper (7) and PD+: their
w, x = q̈_d, q̇_d), read as the law's ``Mw``, ``Cx``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import _validation as check
from ..members.law import ObserverLaw, register
from ._base import _gains_text
from ._member import MemberObserver
from .ndob import MomentumEstimate

if TYPE_CHECKING:
    from ..members._vectors import Env
    from ..robot import RobotModel


@register
class PaperAsPrinted(MomentumEstimate):
    """Paper (8): ż = L (M_n q̈_d + C_n q̇_d + C_nᵀ q̇_d + K_p E + K_d Ė), d̂ = z − L M_n q̇;
    ``L`` = β [1/s], ``kp``, ``kd`` the law's. Beside its law d̂̇ = L (d − d̂) + L C_nᵀ Ė."""

    name = "paper"
    gains = ("L", "kp", "kd")

    def rate(Mw, Cx, CTvd, E, Ed, L, kp, kd):
        return L * (Mw + Cx + CTvd + kp * E + kd * Ed)


@register
class PaperDecoupled(MomentumEstimate):
    """Paper (8) made consistent with the damped law (docs/equations.md §7):
    ż = L (M_n q̈_d + C_n q̇_d + C_nᵀ q̇ + K_p E + K_d Ė); beside its law d̂̇ = L (d − d̂)."""

    name = "paper_decoupled"
    gains = ("L", "kp", "kd")

    def rate(Mw, Cx, CTv, E, Ed, L, kp, kd):
        return L * (Mw + Cx + CTv + kp * E + kd * Ed)


class PaperObserver(MemberObserver):
    """The paper's observer (8)–(10), generalised to n DOF, optionally made consistent
    with a damped law.

        ż = L [M_n a_d + Ṁ_n v_d + K_p E + K_d Ė − c C_nᵀ Ė]

    With ``kd = 0`` and ``decouple = False`` this is exactly paper (8):
    L M_n = φ⁻¹, L Ṁ_n = α and L K_p = μ⁻¹ψ. It is designed for the law
    τ = M_n a_d + C_n v_d + G_n + K_p E + K_d Ė + d̂ and, under it, gives

        d̂̇ = L (d − d̂) + (1 − c) L C_nᵀ Ė                  (docs/equations.md §3, §7)

    so with ``decouple = True`` (c = 1) d̂ is a first-order lag of d with bandwidth L.
    It uses the law's structure, not the applied torque: beside another law, use
    `TorqueNDOB`. Its equations are the members `PaperAsPrinted` and `PaperDecoupled`.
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
        super(MemberObserver, self).__init__(robot, gain)
        self.kp = check.gain(kp, robot.nv, "kp")
        self.kd = check.gain(kd, robot.nv, "kd", strictly_positive=False)
        self.decouple = bool(decouple)

    def member_law(self) -> tuple[type[ObserverLaw], dict[str, np.ndarray]]:
        member = PaperDecoupled if self.decouple else PaperAsPrinted
        return member, {"L": self.gain, "kp": self.kp, "kd": self.kd}

    def __repr__(self) -> str:
        return (
            f"PaperObserver(nv={self.nv}, gain={_gains_text(self.gain)},"
            f" kp={_gains_text(self.kp)}, kd={_gains_text(self.kd)}, decouple={self.decouple})"
        )

    def _products(self, env: Env) -> None:
        # without its law: the products its laws give, M_n q̈_d and C_n q̇_d
        env["Mw"], env["Cx"] = env["Mad"], env["Cvd"]
