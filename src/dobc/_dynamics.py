"""Nominal dynamics at one state, on a private Pinocchio ``Data``, computed once per state.

A controller asks for M, C, G at (q, v) several times per step (law, observer,
estimate); `NominalDynamics.update` computes them once and keeps them until the state
changes. Each controller owns one, so controllers never share Pinocchio workspaces.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robot import RobotModel, _crba


class NominalDynamics:
    """M_n(q), C_n(q, v), G_n(q) and Ṁ_n = C_n + C_nᵀ at the last state given to `update`."""

    __slots__ = ("C", "G", "M", "_has_state", "_q", "_v", "data", "model", "nq", "nv")

    def __init__(self, robot: RobotModel) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.nq, self.nv = robot.nq, robot.nv
        self._q = np.full(self.nq, np.nan)
        self._v = np.full(self.nv, np.nan)
        self._has_state = False
        self.M = np.zeros((self.nv, self.nv))
        self.C = np.zeros((self.nv, self.nv))
        self.G = np.zeros(self.nv)

    def update(self, q: np.ndarray, v: np.ndarray) -> NominalDynamics:
        """Compute M, C, G at (q, v) unless they are already there."""
        if self._has_state and np.array_equal(q, self._q) and np.array_equal(v, self._v):
            return self
        self.M = _crba(self.model, self.data, q)
        self.C = pin.computeCoriolisMatrix(self.model, self.data, q, v)
        self.G = pin.computeGeneralizedGravity(self.model, self.data, q)
        self._q[:] = q
        self._v[:] = v
        self._has_state = True
        return self

    @property
    def Mdot(self) -> np.ndarray:
        """Ṁ_n = C_n + C_nᵀ."""
        return self.C + self.C.T

    def difference(self, q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
        """E = q_d ⊖ q (size nv)."""
        return pin.difference(self.model, q, q_d)
