"""The torque-based nonlinear disturbance observer (docs/equations.md §8), a built-in
member, and `TorqueNDOB`, the observer a controller is given.

    ż = L (τ + C_nᵀ q̇ − G_n − d̂),   d̂ = z − L M_n q̇   ⇒   d̂̇ = L (d − d̂)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import _validation as check
from ..members.law import ObserverLaw, register
from ._base import _gains_text
from ._member import MemberObserver

if TYPE_CHECKING:
    from ..robot import RobotModel


class MomentumEstimate(ObserverLaw):
    """What the NDOB and the paper's observer share (not a member of its own): the
    estimate d̂ = z − p of paper (9), p = L M_n q̇, and the state z(0) = p + d̂₀ a reset
    gives for a wanted d̂₀. Its subclasses state their gains (``L`` among them) and ż."""

    def estimate(z, Mv, L):
        return z - L * Mv

    def initial(dhat0, Mv, L):  # z(0) = p + d̂₀, p = L M_n q̇
        return L * Mv + dhat0


@register
class NDOB(MomentumEstimate):
    """The torque NDOB (Chen et al. 2000): ``L`` [rad/s] per joint; d̂̇ = L (d − d̂)."""

    name = "ndob"
    gains = ("L",)
    states = 1

    def rate(z, tau, CTv, G, dhat, L):
        return L * (tau + CTv - G - dhat)

    @staticmethod
    def design(robot: RobotModel, bandwidth: np.ndarray, dt: float) -> dict[str, np.ndarray]:
        """L = the bandwidth."""
        return {"L": np.asarray(bandwidth, dtype=float)}


class TorqueNDOB(MemberObserver):
    """The torque-based nonlinear disturbance observer (Chen et al. 2000; docs/equations.md §8).

        ż = L (τ + C_nᵀ v − G_n + p − z),   d̂ = z − p,   p = L M_n(q) v
        ⇒  d̂̇ = L (d − d̂)

    ``bandwidth`` L [rad/s] is a scalar or one per joint. It needs only the applied
    torque τ (after saturation), so it works beside any control law. Its equations are
    the member `NDOB`'s.
    """

    def __init__(self, robot: RobotModel, bandwidth: float | np.ndarray) -> None:
        super(MemberObserver, self).__init__(robot, check.gain(bandwidth, robot.nv, "bandwidth"))

    def member_law(self) -> tuple[type[ObserverLaw], dict[str, np.ndarray]]:
        return NDOB, {"L": self.gain}

    @property
    def bandwidth(self) -> np.ndarray:
        """Per-joint bandwidth L [rad/s]."""
        return self.gain

    def __repr__(self) -> str:
        return f"TorqueNDOB(nv={self.nv}, bandwidth={_gains_text(self.gain)})"
