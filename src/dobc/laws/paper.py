"""The paper's law (paper (7); docs/equations.md §2), a built-in member.

τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + d̂
"""

from __future__ import annotations

from ..members.law import Law, register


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
