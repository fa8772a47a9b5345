"""The sampled loop of any controller, linearised numerically: its growth rate.

`stability_warnings` models the built-in laws and observers in closed form (their
modes, the ZOH, the delayed loop). For any other — a member law or observer, a
`Controller` subclass with a law of its own — `loop_growth` takes the one-period map of
the closed loop as it runs, x_k → x_{k+1} with x = (q, q̇, z):

1. the controller's own `step` at the measured (q, q̇), the reference held at rest at
   q* (q_d = q*, q̇_d = q̈_d = 0), τ held over the period (zero-order hold);
2. the nominal model integrated over dt by classical RK4 (Pinocchio's ABA), d = 0;

and its Jacobian at the rest point x* = (q*, 0, z*) by central differences (q in the
tangent space, `pinocchio.integrate`), z* the observer's state at rest. The largest
eigenvalue modulus ρ gives the growth rate σ = ln ρ / dt [1/s] of the slowest-decaying
(or fastest-growing) mode of the linearised loop (docs/equations.md §12).
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from .controllers import Controller

#: Relative step of the central differences.
_H = 1e-6
#: RK4 substeps of the plant within one control period.
_SUBSTEPS = 4


def _advance(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(q, q̇) after dt of the nominal model under the constant τ (RK4 in the tangent
    space, continuous joints included: `dobc._integrate.PlantStepper` steps a `Plant`'s
    own state in place, where this map is evaluated at arbitrary states)."""
    h = dt / _SUBSTEPS

    def acc(qq: np.ndarray, vv: np.ndarray) -> np.ndarray:
        return pin.aba(model, data, qq, vv, tau).copy()

    for _ in range(_SUBSTEPS):
        a1 = acc(q, v)
        q2, v2 = pin.integrate(model, q, 0.5 * h * v), v + 0.5 * h * a1
        a2 = acc(q2, v2)
        q3, v3 = pin.integrate(model, q, 0.5 * h * v2), v + 0.5 * h * a2
        a3 = acc(q3, v3)
        q4, v4 = pin.integrate(model, q, h * v3), v + h * a3
        a4 = acc(q4, v4)
        dq = h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        q, v = pin.integrate(model, q, dq), v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return q, v


def loop_growth(controller: Controller, dt: float, q_star: np.ndarray) -> float:
    """σ = ln ρ / dt [1/s] of the linearised one-period map at rest at ``q_star`` (see
    the module's docstring): > 0, a mode grows like e^{σt}; < 0, every mode decays.
    Computed on a copy of ``controller``."""
    # a copy with a step of its own (`Controller.__setstate__` builds one): the caller's
    # state and output untouched, the robot and gains shared
    controller = copy.copy(controller)
    model = controller.robot.model
    data = model.createData()
    n, k = controller.nv, controller.state_size
    zero = np.zeros(n)
    controller.reset(q_star, zero)
    z_star = controller.state

    def one_period(x: np.ndarray) -> np.ndarray:
        q = pin.integrate(model, q_star, x[:n])
        v = x[n : 2 * n]
        controller.state = z_star + x[2 * n :]
        tau = np.array(controller.step(q, v, q_star, zero, zero, dt), dtype=float)
        z_next = controller.state - z_star
        q1, v1 = _advance(model, data, q, v, tau, dt)
        return np.concatenate((pin.difference(model, q_star, q1), v1, z_next))

    size = 2 * n + k
    J = np.empty((size, size))
    scale = np.concatenate((np.ones(2 * n), np.maximum(np.abs(z_star), 1.0)))
    for i in range(size):
        e = np.zeros(size)
        e[i] = _H * scale[i]
        J[:, i] = (one_period(e) - one_period(-e)) / (2.0 * e[i])
    if not np.all(np.isfinite(J)):
        return math.inf
    rho = float(np.max(np.abs(np.linalg.eigvals(J))))
    return math.log(rho) / dt if rho > 0 else -math.inf
