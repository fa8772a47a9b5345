"""The paper's law (paper (7); docs/equations.md §2), a built-in member.

τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + d̂
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..members.law import Law, register

if TYPE_CHECKING:
    from ..robot import RobotModel


@register
class Paper(Law):
    """τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + d̂ (paper (7)): ``kp`` = K_p = μ + 1
    [N·m/rad] per joint. No damping term: `PDPlus` adds K_d Ė."""

    name = "paper"
    gains = ("kp",)

    def vectors(v_d, a_d):  # what M_n and C_n multiply: q̈_d, q̇_d
        return a_d, v_d

    def torque(Mw, Cx, G, E, dhat, kp):
        return Mw + Cx + G + kp * E + dhat

    @staticmethod
    def design(robot: RobotModel, omega: float, zeta: float, dt: float) -> dict[str, np.ndarray]:
        """K_p = ω² m per joint (m the effective inertia at the reference
        configuration), at least `dobc.gains.PAPER_MIN_KP` (K_p = μ + 1 with μ ≥ 1); the
        law has no damping to design."""
        from ..gains import PAPER_MIN_KP, joint_space_gains

        kp, _ = joint_space_gains(robot, omega, zeta, inertia="effective")
        return {"kp": np.maximum(kp, PAPER_MIN_KP)}
