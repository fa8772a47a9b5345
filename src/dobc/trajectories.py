"""References: each gives the desired (q_d, v_d, a_d) at a time t.

A trajectory is defined in the tangent space around a start configuration,
q_d(t) = q₀ ⊕ δ(t), v_d = δ̇, a_d = δ̈, so continuous joints (nq ≠ nv) work: for
one-DOF joints ⊕ acts joint by joint and the derivatives are exact.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from . import _validation as check
from .errors import InvalidParameterError
from .robot import _check_unit_pairs

if TYPE_CHECKING:
    from .robot import RobotModel

__all__ = ["Constant", "MinimumJerk", "Reference", "Sampled", "Sinusoid", "Trajectory"]

#: Largest argument of sin(2π f t + phase) a `Sinusoid` evaluates (beyond, float64
#: has no digits left for the phase within a period, and the product may overflow).
_ARG_MAX = 1e15


class Reference(NamedTuple):
    """The desired motion at one instant: q_d (size nq), v_d and a_d (size nv)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


def _array(value: object, name: str) -> np.ndarray:
    """``value`` as a float64 array, or an error naming ``name``."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be an array of numbers, got {value!r}") from exc


def _nv(robot: RobotModel | None, first: object, name: str) -> int:
    """nv of the robot, or (no robot) the size of the first configuration given."""
    if robot is not None:
        return robot.nv
    return int(_array(first, name).size)


def _check_peaks(name: str, **peaks: np.ndarray) -> None:
    """Refuse parameters whose velocity or acceleration overflows float64."""
    for what, value in peaks.items():
        if not np.all(np.isfinite(value)):
            raise InvalidParameterError(
                f"{name}: the reference's peak {what} overflows float64 (parameters too"
                " large or a duration too short)"
            )


class Trajectory(ABC):
    """A reference q_d(t) = q₀ ⊕ δ(t): subclasses give δ, δ̇, δ̈ (size nv)."""

    def __init__(self, q0: np.ndarray, nv: int, robot: RobotModel | None) -> None:
        from .robot import RobotModel

        if robot is not None and not isinstance(robot, RobotModel):
            raise InvalidParameterError(
                f"robot must be a dobc.RobotModel or None, got {type(robot).__name__}"
            )
        if nv < 1:
            raise InvalidParameterError("a trajectory needs at least one joint, got size 0")
        if robot is None:
            self.q0 = check.vector(q0, nv, "q0")
            self._model = None
        else:
            self.q0 = check.vector(q0, robot.nq, "q0")
            self._model = robot.model if robot.nq != robot.nv else None
            if self._model is not None:
                _check_unit_pairs(self._model, self.q0, "q0")
        self.nq = self.q0.shape[0]
        self.nv = nv

    @abstractmethod
    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """δ(t) [rad], δ̇(t) [rad/s], δ̈(t) [rad/s²] (each size nv)."""

    def sample(self, t: float) -> Reference:
        """The reference at time t [s]: finite for every finite t it accepts.

        A non-finite t gives a reference of NaN rather than an error: an adaptive
        integrator whose state has blown up probes NaN times, and the simulator must see
        a non-finite reference there and stop with the run recorded so far.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InvalidParameterError(f"t must be a time in seconds, got {t!r}") from None
        if not math.isfinite(t):
            nan = np.full(self.nv, np.nan)
            return Reference(np.full(self.nq, np.nan), nan, nan.copy())
        d, dd, ddd = self.offset(t)
        q = self.q0 + d if self._model is None else pin.integrate(self._model, self.q0, d)
        return Reference(q, dd, ddd)

    __call__ = sample

    def sample_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, v_d, a_d stacked over the times t: shapes (len(t), nq|nv)."""
        refs = [self.sample(float(ti)) for ti in np.atleast_1d(_array(t, "t")).ravel()]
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
        nv = _nv(robot, center, "center")
        super().__init__(center, nv, robot)
        self.amplitude = check.gain(amplitude, nv, "amplitude", strictly_positive=False)
        self.frequency_hz = check.gain(frequency_hz, nv, "frequency_hz", strictly_positive=False)
        self.phase = check.per_joint(phase, nv, "phase")
        with np.errstate(all="ignore"):
            self._w = 2 * np.pi * self.frequency_hz
            peaks = {
                "velocity": self.amplitude * self._w,
                "acceleration": self.amplitude * self._w**2,
            }
            if self._model is None:
                peaks["position"] = np.abs(self.q0) + self.amplitude
        _check_peaks("Sinusoid", frequency=self._w, **peaks)
        if np.any(np.abs(self.phase) > _ARG_MAX / 2):
            raise InvalidParameterError(f"phase must be within ±{_ARG_MAX / 2:g} rad, got {phase}")
        # sin(w t + phase) needs a finite argument: the times at which it is defined
        self._t_max = (_ARG_MAX - float(np.max(np.abs(self.phase)))) / max(
            float(np.max(self._w)), 1e-300
        )

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if abs(t) > self._t_max:
            raise InvalidParameterError(
                f"t = {t:g} s is too large for this Sinusoid: beyond |2π f t| = {_ARG_MAX:g}"
                " float64 has no digits left for the phase"
            )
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
        nv = _nv(robot, start, "start")
        super().__init__(start, nv, robot)
        goal_arr = check.vector(goal, self.nq, "goal")
        if self._model is not None:
            _check_unit_pairs(self._model, goal_arr, "goal")
        self.duration = check.positive_scalar(duration, "duration")
        self.start_time = check.per_joint(start_time, 1, "start_time")[0] * 1.0
        with np.errstate(all="ignore"):
            if self._model is None:
                self.delta = goal_arr - self.q0
            else:
                self.delta = pin.difference(self._model, self.q0, goal_arr)
            T = np.float64(self.duration)
            # peaks of s'(τ) and s''(τ): 15/8 at τ = ½ and 10/√3 at τ = ½ ∓ √3/6; offset()
            # divides by T² (which underflows to 0 for T < 1e-154)
            _check_peaks(
                "MinimumJerk",
                displacement=self.delta,
                velocity=1.875 * np.abs(self.delta) / T,
                acceleration=(10 / np.sqrt(3)) * np.abs(self.delta) / (T * T),
                end_time=np.array(self.start_time + T),
            )
        self.start_time = float(self.start_time)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = self.duration
        tau = min(max((t - self.start_time) / T, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        inside = 0.0 < (t - self.start_time) < T
        ds = 30 * tau**2 * (1 - tau) ** 2 / T if inside else 0.0
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / (T * T) if inside else 0.0  # T**2 raises
        return self.delta * s, self.delta * ds, self.delta * dds


class Constant(Trajectory):
    """Hold one configuration (regulation)."""

    def __init__(self, q: Sequence[float] | np.ndarray, *, robot: RobotModel | None = None):
        nv = _nv(robot, q, "q")
        super().__init__(q, nv, robot)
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

        t_arr = _array(t, "t")
        q_arr = _array(q, "q")
        if t_arr.ndim != 1 or t_arr.size < 2:
            raise InvalidParameterError(f"t must be 1-D with at least 2 samples, got {t_arr.shape}")
        if not np.all(np.isfinite(t_arr)):
            raise InvalidParameterError("t must be finite")
        with np.errstate(all="ignore"):
            steps = np.diff(t_arr)
        if not np.all(steps > 0) or not np.all(np.isfinite(steps)):
            raise InvalidParameterError("t must be strictly increasing (and its steps finite)")
        if q_arr.ndim != 2 or q_arr.shape[0] != t_arr.size:
            raise InvalidParameterError(
                f"q must have shape (len(t), nq) = ({t_arr.size}, nq), got {q_arr.shape}"
            )
        if not np.all(np.isfinite(q_arr)):
            raise InvalidParameterError("q must be finite")
        nv = robot.nv if robot is not None else q_arr.shape[1]
        super().__init__(q_arr[0], nv, robot)
        with np.errstate(all="ignore"):
            if self._model is None:
                deltas = q_arr - q_arr[0]
            else:
                for k, qi in enumerate(q_arr):
                    _check_unit_pairs(self._model, qi, f"q[{k}]")
                deltas = np.array([pin.difference(self._model, q_arr[0], qi) for qi in q_arr])
            _check_peaks("Sampled", displacement=deltas)
            try:
                self._spline = CubicSpline(t_arr, deltas, axis=0, bc_type="clamped")
            except ValueError as exc:  # steps so small that the slopes overflow
                raise InvalidParameterError(
                    f"Sampled: cannot interpolate these samples ({exc}); are the time steps"
                    " too small for the changes in q?"
                ) from exc
            # on each interval δ = c₀ x³ + c₁ x² + c₂ x + c₃, 0 ≤ x ≤ h: bound δ, δ̇, δ̈
            c, h = np.abs(self._spline.c), steps[:, None]
            base = np.abs(q_arr[0]) if self._model is None else 0.0
            _check_peaks(
                "Sampled",
                position=base + (((c[0] * h + c[1]) * h + c[2]) * h + c[3]),
                velocity=(3 * c[0] * h + 2 * c[1]) * h + c[2],
                acceleration=6 * c[0] * h + 2 * c[1],
            )
        self._t0, self._t1 = t_arr[0], t_arr[-1]

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tc = min(max(t, self._t0), self._t1)
        inside = self._t0 <= t <= self._t1
        d = self._spline(tc)
        if not inside:
            return d, np.zeros(self.nv), np.zeros(self.nv)
        return d, self._spline(tc, 1), self._spline(tc, 2)
