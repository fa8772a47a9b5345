"""Computed torque (inverse dynamics) with PD on the error (docs/equations.md §9), a
built-in member.

    u = q̈_d + K_d Ė + K_p E,   τ = M_n u + C_n q̇ + G_n + d̂
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..members.law import Law, register

if TYPE_CHECKING:
    from ..robot import RobotModel


@register
class ComputedTorque(Law):
    """u = q̈_d + K_d Ė + K_p E, τ = M_n u + C_n q̇ + G_n + d̂: ``kp`` = ω² [1/s²], ``kd``
    = 2ζω [1/s] per joint (inertia-normalised)."""

    name = "computed_torque"
    gains = ("kp", "kd")

    def vectors(v, E, Ed, a_d, kp, kd):  # what M_n and C_n multiply: u, q̇
        return a_d + kd * Ed + kp * E, v

    def torque(Mw, Cx, G, dhat):
        return Mw + Cx + G + dhat

    @staticmethod
    def design(robot: RobotModel, omega: float, zeta: float, dt: float) -> dict[str, np.ndarray]:
        """K_p = ω², K_d = 2ζω on every joint: the decoupled loop's exact modes."""
        from ..gains import computed_torque_gains

        kp, kd = computed_torque_gains(omega, zeta)
        return {"kp": np.full(robot.nv, kp), "kd": np.full(robot.nv, kd)}
