"""The torque-based NDOB as a member (docs/equations.md §8): the same equations as
`dobc.TorqueNDOB`, beside a member law.

    ż = L (τ + C_nᵀ q̇ − G_n − d̂),   d̂ = z − L M_n q̇
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .law import ObserverLaw, register

if TYPE_CHECKING:
    from ..robot import RobotModel


@register
class NDOB(ObserverLaw):
    """The torque NDOB (Chen et al. 2000): ``L`` [rad/s] per joint; d̂̇ = L (d − d̂)."""

    name = "ndob"
    gains = ("L",)
    states = 1

    def estimate(z, Mv, L):
        return z - L * Mv

    def rate(z, tau, CTv, G, dhat, L):
        return L * (tau + CTv - G - dhat)

    @staticmethod
    def design(robot: RobotModel, bandwidth: np.ndarray, dt: float) -> dict[str, np.ndarray]:
        """L = the bandwidth."""
        return {"L": np.asarray(bandwidth, dtype=float)}
