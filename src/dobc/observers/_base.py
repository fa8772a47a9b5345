"""The observer interface (`Observer`) that every disturbance observer of a controller
has, the built-ins and a user's own."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from .. import _validation as check

if TYPE_CHECKING:
    from .._dynamics import NominalDynamics
    from ..robot import RobotModel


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
        return z - self.gain * (dyn.M @ v)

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
