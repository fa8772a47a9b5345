"""References: each gives the desired (q_d, v_d, a_d) at a time t.

A trajectory is defined in the tangent space around a start configuration,
q_d(t) = q₀ ⊕ δ(t), v_d = δ̇, a_d = δ̈, so continuous joints (nq ≠ nv) work: for
one-DOF joints ⊕ acts joint by joint and the derivatives are exact.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from . import _validation as check
from .errors import InvalidParameterError

if TYPE_CHECKING:
    from .robot import RobotModel

__all__ = ["Constant", "MinimumJerk", "Reference", "Sampled", "Sinusoid", "Trajectory"]


class Reference(NamedTuple):
    """The desired motion at one instant: q_d (size nq), v_d and a_d (size nv)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Trajectory(ABC):
    """A reference q_d(t) = q₀ ⊕ δ(t): subclasses give δ, δ̇, δ̈ (size nv)."""

    def __init__(self, q0: np.ndarray, nv: int, robot: RobotModel | None) -> None:
        if robot is None:
            self.q0 = check.vector(q0, nv, "q0")
            self._model = None
        else:
            self.q0 = check.vector(q0, robot.nq, "q0")
            self._model = robot.model if robot.nq != robot.nv else None
        self.nq = self.q0.shape[0]
        self.nv = nv

    @abstractmethod
    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """δ(t) [rad], δ̇(t) [rad/s], δ̈(t) [rad/s²] (each size nv)."""

    def sample(self, t: float) -> Reference:
        """The reference at time t [s]."""
        d, dd, ddd = self.offset(float(t))
        q = self.q0 + d if self._model is None else pin.integrate(self._model, self.q0, d)
        return Reference(q, dd, ddd)

    __call__ = sample

    def sample_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, v_d, a_d stacked over the times t: shapes (len(t), nq|nv)."""
        refs = [self.sample(float(ti)) for ti in np.asarray(t, dtype=float)]
        return (
            np.array([r.q for r in refs]),
            np.array([r.v for r in refs]),
            np.array([r.a for r in refs]),
        )


class Sinusoid(Trajectory):
    """q_d(t) = center ⊕ amplitude · sin(2π f t + phase), per joint.

    Parameters
    ----------
    center
        Configuration the motion oscillates about (size nq).
    amplitude
        Per-joint amplitude [rad] (size nv, or a scalar).
    frequency_hz
        Per-joint frequency [Hz] (size nv, or a scalar).
    phase
        Per-joint phase [rad] (size nv, or a scalar).
    robot
        Needed only when the robot has continuous joints (nq ≠ nv).
    """

    def __init__(
        self,
        center: Sequence[float] | np.ndarray,
        amplitude: float | Sequence[float] | np.ndarray,
        frequency_hz: float | Sequence[float] | np.ndarray,
        phase: float | Sequence[float] | np.ndarray = 0.0,
        *,
        robot: RobotModel | None = None,
    ) -> None:
        nv = robot.nv if robot is not None else np.asarray(center).size
        super().__init__(np.asarray(center, dtype=float), nv, robot)
        self.amplitude = check.gain(amplitude, nv, "amplitude", strictly_positive=False)
        self.frequency_hz = check.gain(frequency_hz, nv, "frequency_hz", strictly_positive=False)
        self.phase = check.per_joint(phase, nv, "phase")
        self._w = 2 * np.pi * self.frequency_hz

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = self._w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return self.amplitude * s, self.amplitude * self._w * c, -self.amplitude * self._w**2 * s


class MinimumJerk(Trajectory):
    """Point to point, start to goal in ``duration`` [s], zero velocity and acceleration at
    both ends (quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵); holds the goal afterwards.

    ``start`` and ``goal`` are configurations (size nq); ``robot`` is needed for continuous
    joints.
    """

    def __init__(
        self,
        start: Sequence[float] | np.ndarray,
        goal: Sequence[float] | np.ndarray,
        duration: float,
        *,
        start_time: float = 0.0,
        robot: RobotModel | None = None,
    ) -> None:
        nv = robot.nv if robot is not None else np.asarray(start).size
        super().__init__(np.asarray(start, dtype=float), nv, robot)
        goal_arr = check.vector(goal, self.nq, "goal")
        self.duration = check.positive_scalar(duration, "duration")
        self.start_time = float(start_time)
        if self._model is None:
            self.delta = goal_arr - self.q0
        else:
            self.delta = pin.difference(self._model, self.q0, goal_arr)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = self.duration
        tau = min(max((t - self.start_time) / T, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        inside = 0.0 < (t - self.start_time) < T
        ds = 30 * tau**2 * (1 - tau) ** 2 / T if inside else 0.0
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2 if inside else 0.0
        return self.delta * s, self.delta * ds, self.delta * dds


class Constant(Trajectory):
    """Hold one configuration (regulation)."""

    def __init__(self, q: Sequence[float] | np.ndarray, *, robot: RobotModel | None = None):
        nv = robot.nv if robot is not None else np.asarray(q).size
        super().__init__(np.asarray(q, dtype=float), nv, robot)
        self._zero = np.zeros(nv)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._zero, self._zero, self._zero


class Sampled(Trajectory):
    """A reference given as samples: times t (increasing, [s]) and q_d (len(t), nq).

    v_d and a_d are given, or differentiated by a cubic spline through q₀ ⊕ δ.
    Between samples δ is the cubic spline; outside, it holds the end values.
    """

    def __init__(
        self,
        t: Sequence[float] | np.ndarray,
        q: np.ndarray,
        *,
        robot: RobotModel | None = None,
    ) -> None:
        from scipy.interpolate import CubicSpline

        t_arr = np.asarray(t, dtype=float)
        q_arr = np.asarray(q, dtype=float)
        if t_arr.ndim != 1 or t_arr.size < 2:
            raise InvalidParameterError(f"t must be 1-D with at least 2 samples, got {t_arr.shape}")
        if not np.all(np.diff(t_arr) > 0):
            raise InvalidParameterError("t must be strictly increasing")
        if q_arr.ndim != 2 or q_arr.shape[0] != t_arr.size:
            raise InvalidParameterError(
                f"q must have shape (len(t), nq) = ({t_arr.size}, nq), got {q_arr.shape}"
            )
        nv = robot.nv if robot is not None else q_arr.shape[1]
        super().__init__(q_arr[0], nv, robot)
        if self._model is None:
            deltas = q_arr - q_arr[0]
        else:
            deltas = np.array([pin.difference(self._model, q_arr[0], qi) for qi in q_arr])
        self._spline = CubicSpline(t_arr, deltas, axis=0, bc_type="clamped")
        self._t0, self._t1 = t_arr[0], t_arr[-1]

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tc = min(max(t, self._t0), self._t1)
        inside = self._t0 <= t <= self._t1
        d = self._spline(tc)
        if not inside:
            return d, np.zeros(self.nv), np.zeros(self.nv)
        return d, self._spline(tc, 1), self._spline(tc, 2)
