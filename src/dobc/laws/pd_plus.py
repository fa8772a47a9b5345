"""PD+ (Paden & Panja 1988), the paper's law with damping (docs/equations.md §7, §9), a
built-in member.

    τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + K_d Ė + d̂
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..members.law import Law, register

if TYPE_CHECKING:
    from ..robot import RobotModel


@register
class PDPlus(Law):
    """τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + K_d Ė + d̂: ``kp`` = K_p [N·m/rad], ``kd`` =
    K_d [N·m·s/rad] per joint (the law of `dobc.PDPlusController` and
    `dobc.DampedDOBController`)."""

    name = "pd_plus"
    gains = ("kp", "kd")

    def vectors(v_d, a_d):  # what M_n and C_n multiply: q̈_d, q̇_d
        return a_d, v_d

    def torque(Mw, Cx, G, E, Ed, dhat, kp, kd):
        return Mw + Cx + G + kp * E + kd * Ed + dhat

    @staticmethod
    def design(robot: RobotModel, omega: float, zeta: float, dt: float) -> dict[str, np.ndarray]:
        """K_p = ω² m, K_d = 2ζω m per joint, m the joint's effective inertia
        1/(M_n⁻¹)_ii at the reference configuration (`dobc.gains.joint_space_gains`)."""
        from ..gains import joint_space_gains

        kp, kd = joint_space_gains(robot, omega, zeta, inertia="effective")
        return {"kp": kp, "kd": kd}
