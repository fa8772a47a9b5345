"""The Slotine–Li law (docs/equations.md §17), a built-in member.

    τ = M_n q̈_r + C_n q̇_r + G_n + K_d s + d̂,   q̈_r = q̈_d + Λ Ė,   q̇_r = q̇_d + Λ E,
    s = Ė + Λ E

J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", The
International Journal of Robotics Research 6(3), 1987 (the law without its adaptation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..members.law import Law, register

if TYPE_CHECKING:
    from ..robot import RobotModel


@register
class SlotineLi(Law):
    """τ = M_n q̈_r + C_n q̇_r + G_n + K_d s + d̂,  q̈_r = q̈_d + ΛĖ, q̇_r = q̇_d + ΛE, s = Ė + ΛE

    Gains: ``lam`` = Λ [1/s], ``kd`` = K_d [N·m·s/rad], per joint. On the nominal model
    the error obeys M_n ṡ + (C_n + K_d) s = −E_d with Ṁ_n − 2C_n skew, and E follows
    s through Ė + ΛE = s.
    """

    name = "slotine_li"
    gains = ("lam", "kd")

    def vectors(E, Ed, v_d, a_d, lam, kd):  # what M_n and C_n multiply
        return a_d + lam * Ed, v_d + lam * E

    def torque(Mw, Cx, G, E, Ed, dhat, lam, kd):
        return Mw + Cx + G + kd * (Ed + lam * E) + dhat

    @staticmethod
    def design(robot: RobotModel, omega: float, zeta: float, dt: float) -> dict[str, np.ndarray]:
        """Λ and K_d for a joint of inertia m (the effective inertia 1/(M_n⁻¹)_ii at the
        reference configuration): per joint m s² + (mΛ + K_d) s + K_d Λ = 0, so Λ and
        K_d/m are the roots of x² − 2ζω x + ω², ω(ζ ∓ √(ζ² − 1)) — the loop's poles,
        real for ζ ≥ 1 (a cascade of two first-order lags: ζ < 1 is taken as 1)."""
        from .._gain_models import _configurations, _joint_inertia

        z = max(float(zeta), 1.0)
        root = float(np.sqrt(z * z - 1.0))
        m = _joint_inertia(robot, _configurations(robot, None), effective=True)
        lam = np.full(robot.nv, omega * (z - root))
        return {"lam": lam, "kd": m * omega * (z + root)}
