"""The sampled loop of any controller, linearised numerically: its growth rate.

`stability_warnings` models the built-in laws and observers in closed form (their
modes, the ZOH, the delayed loop per mode). For any other — a member law or observer,
a `Controller` subclass with a law of its own — `loop_growth` takes the one-period map
of the closed loop as `dobc.simulate` runs it, through a `dobc.Sensing`'s linear parts:

1. the sensing samples the plant: q̃ = q, and the velocity estimate v̂ is its filter
   v̂_k = Σ_j b_j x_{k−j} − Σ_{i≥1} a_i v̂_{k−i} of x = the positions (tangent
   coordinate) or the velocities (`Sensing._estimator`, the coefficients `SensingLoop`
   runs); (q̃, v̂) reach the controller ``measurement_delay`` periods late;
2. the controller's own `step` at (q̃, v̂), the reference held at a point (q_d, q̇_d,
   q̈_d) — by default at rest at q* (q̇_d = q̈_d = 0) —, its observer state z advanced;
3. τ reaches the plant ``command_delay`` periods late, held over the period (ZOH);
4. the nominal model integrated over dt by classical RK4 (`_SUBSTEPS` substeps,
   Pinocchio's ABA), d = 0.

Quantisation, noise and the torque slew are left out (not linear; a slew is inactive
for small deviations). The nonlinear pieces are differentiated by central differences
at the point — the step's (τ, z⁺) in (q̃, v̂, z), the RK4's (q, q̇)⁺ in (q, q̇, u), q in
the tangent space (`pinocchio.integrate`) — with h = `_H` = 1e-6: the step's by h on
q̃ [rad] and v̂ [rad/s] and h·max(|z*|, 1) on z; the plant's by steps of a like effect
one period on, h on q, h/dt on q̇ and h·m_ii/dt² on u (m_ii = M_n(q)_ii: q moves
≈ h/2), lest its one-period change in q (≈ dt·δq̇) drown in q's rounding. Truncation
is O(h²) and rounding ≈ 1e-16/h = 1e-10 relative on the Jacobian's entries: σ agrees
with the exact per-mode models to ~1e-8 relative where they are exact (decoupled modes,
gravity off; tests/test_linearise.py). The shift registers (the
filter's past inputs and outputs, the delay lines) are exact linear maps, assembled
around them. The whole delay D_m + D_c sits in the command line (one τ a period):
the delays commute with the loop's other blocks, so the non-zero eigenvalues are those
with (q̃, v̂) delayed D_m periods, and the state is nv·(2 + n_b + n_a + D_m + D_c) + the
observer's. With ρ the largest eigenvalue modulus of that matrix, σ = ln ρ / dt [1/s]
is the growth rate of the slowest-decaying (or fastest-growing) mode (docs/equations.md
§12). The closed forms (`dobc._gain_models._mode_growth`) are exact per mode where the
arm's modes decouple and gravity is cancelled; this map also holds gravity's stiffness
against a held or delayed torque and the modes' coupling (Panda: 0.04 % at 1 kHz, 1.3 %
with a 4-period delay).

At a moving point of the reference (q̇_d ≠ 0) the map is that of the deviations from
the reference over one period, frozen there (the plant's Jacobian at (q_d, q̇_d, τ_d),
τ_d the step's torque on the reference): a frozen-time approximation of the
time-varying loop.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .sensing import Sensing, non_ideal

if TYPE_CHECKING:
    from .controllers import Controller

#: Step of the central differences (relative; see the module's docstring).
_H = 1e-6
#: RK4 substeps of the plant within one control period.
_SUBSTEPS = 4
#: The most states the linearised loop is evaluated at (its eigenvalues, O(n³): 200
#: states cost ~20 ms): a 7-DOF arm with a 5-period delay and the preset's filtered
#: difference has 70; past it `loop_growth` raises `LoopTooLong` and the check says
#: it was not done.
MAX_STATES = 240


class LoopTooLong(ValueError):
    """The linearised loop has more than `MAX_STATES` states (``states``)."""

    def __init__(self, states: int) -> None:
        super().__init__(f"the linearised loop has {states} states, past {MAX_STATES}")
        self.states = states


#: A point of the reference: (q_d, q̇_d, q̈_d); q̇_d, q̈_d None for 0.
Point = tuple[np.ndarray, np.ndarray | None, np.ndarray | None]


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


def _central(f, size: int, scale: np.ndarray) -> np.ndarray:
    """∂f/∂x at 0 by central differences, step `_H`·scale per column."""
    cols = []
    for i in range(size):
        e = np.zeros(size)
        e[i] = _H * scale[i]
        cols.append((f(e) - f(-e)) / (2.0 * e[i]))
    return np.array(cols).T


def loop_states(controller: Controller, dt: float, sensing: Sensing | None = None) -> int:
    """The states of `loop_growth`'s matrix: nv·(2 + n_b + n_a + D_m + D_c) + the
    observer's (n_b, n_a the velocity filter's past inputs and outputs)."""
    nb, na, d = _sensing_parts(sensing, dt)[1:]
    return controller.nv * (2 + nb + na + d) + controller.state_size


def _sensing_parts(sensing: Sensing | None, dt: float) -> tuple[tuple, int, int, int]:
    s = non_ideal(sensing)
    if s is None:
        return (np.ones(1), np.ones(1), False), 0, 0, 0
    b, a, from_q = s._estimator(dt)
    return (b, a, from_q), b.size - 1, a.size - 1, s.measurement_delay + s.command_delay


def _jacobians(controller: Controller, dt: float, point: Point) -> tuple[np.ndarray, np.ndarray]:
    """(J_c, J_p) at ``point``: the step's (τ, z⁺) in (q̃, v̂, z), and the RK4's (q, q̇)⁺
    in (q, q̇, u), all as deviations from the point (q in the tangent space)."""
    # a copy with a step of its own (`Controller.__setstate__` builds one): the caller's
    # state and output untouched, the robot and gains shared
    controller = copy.copy(controller)
    model = controller.robot.model
    data = model.createData()
    n, k = controller.nv, controller.state_size
    q_d, v_d, a_d = point
    v_d = np.zeros(n) if v_d is None else np.asarray(v_d, dtype=float)
    a_d = np.zeros(n) if a_d is None else np.asarray(a_d, dtype=float)
    controller.reset(q_d, v_d)  # d̂ = 0: the observer's state on the nominal model
    z_star = controller.state

    def ctrl(x: np.ndarray) -> np.ndarray:
        controller.state = z_star + x[2 * n :]
        q = pin.integrate(model, q_d, x[:n])
        tau = np.array(controller.step(q, v_d + x[n : 2 * n], q_d, v_d, a_d, dt), dtype=float)
        return np.concatenate((tau, controller.state))

    at = ctrl(np.zeros(2 * n + k))
    tau_star = at[:n]
    ones = np.ones(n)
    # the step's: h on q̃ and v̂ (a law may be sharp in them: a boundary layer), z by
    # h·max(|z*|, 1); the plant's: of a like effect one period on (below)
    Jc = _central(ctrl, 2 * n + k, np.concatenate((ones, ones, np.maximum(np.abs(z_star), 1.0))))
    q1, v1 = _advance(model, data, q_d, v_d, tau_star, dt)

    def plant(x: np.ndarray) -> np.ndarray:
        q = pin.integrate(model, q_d, x[:n])
        qn, vn = _advance(model, data, q, v_d + x[n : 2 * n], tau_star + x[2 * n :], dt)
        return np.concatenate((pin.difference(model, q1, qn), vn - v1))

    m = np.maximum(np.diag(controller.robot.mass_matrix(q_d)), 1e-12)  # u by h·m_ii/dt²
    Jp = _central(plant, 3 * n, np.concatenate((ones, ones / dt, m / (dt * dt))))
    return Jc, Jp


def loop_matrix(
    controller: Controller,
    dt: float,
    q_star: np.ndarray,
    sensing: Sensing | None = None,
    *,
    v_d: np.ndarray | None = None,
    a_d: np.ndarray | None = None,
    gain: float = 1.0,
) -> np.ndarray:
    """The linearised one-period map A of the loop (module docstring) at the point
    (``q_star``, ``v_d``, ``a_d``) of the reference (default at rest), with ``sensing``'s
    filter and delays (None or ideal: none). ``gain`` scales the torque the plant
    receives (the loop gain: 2 is a plant half as heavy as the model, as
    `dobc._gain_models._mode_matrix`'s). State, in blocks of nv: q, q̇, then z
    (the observer's), the filter's past inputs x_{k−1} … and outputs v̂_{k−1} …, then
    the command line, oldest first. Raises `LoopTooLong` past `MAX_STATES`."""
    size = loop_states(controller, dt, sensing)
    if size > MAX_STATES:
        raise LoopTooLong(size)
    jac = _jacobians(controller, dt, (q_star, v_d, a_d))
    return _assemble(*jac, controller.state_size, dt, sensing, gain)


def _assemble(
    Jc: np.ndarray, Jp: np.ndarray, k: int, dt: float, sensing: Sensing | None, gain: float
) -> np.ndarray:
    """`loop_matrix` from the step's and the plant's Jacobians (`_jacobians`)."""
    (b, a, from_q), nb, na, d = _sensing_parts(sensing, dt)
    n = Jp.shape[0] // 2
    o_x = 2 * n + k
    o_y = o_x + nb * n
    o_c = o_y + na * n
    size = o_c + d * n
    S = np.eye(size)  # rows: the state's entries as linear forms of the state

    def block(start: int, j: int = 0) -> np.ndarray:
        return S[start + j * n : start + (j + 1) * n]

    q, v, z = S[:n], S[n : 2 * n], S[2 * n : o_x]
    xs = [q if from_q else v, *(block(o_x, j) for j in range(nb))]
    ys = [block(o_y, i) for i in range(na)]
    y = sum(b[j] * xs[j] for j in range(nb + 1)) - sum(a[i + 1] * ys[i] for i in range(na))
    out_c = Jc @ np.vstack((q, y, z))
    tau, z_next = out_c[:n], out_c[n:]
    cmd = [*(block(o_c, j) for j in range(d)), tau]
    A = np.empty((size, size))
    A[: 2 * n] = Jp @ np.vstack((q, v, gain * cmd[0]))
    A[2 * n : o_x] = z_next
    if nb:
        A[o_x:o_y] = np.vstack(xs[:nb])
    if na:
        A[o_y:o_c] = np.vstack([y, *ys][:na])
    if d:
        A[o_c:] = np.vstack(cmd[1:])
    return A


def _growth(A: np.ndarray, dt: float) -> float:
    """σ = ln ρ(A) / dt; inf where A is not finite."""
    if not np.all(np.isfinite(A)):
        return math.inf
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return math.log(rho) / dt if rho > 0 else -math.inf


def loop_growth(
    controller: Controller,
    dt: float,
    q_star: np.ndarray,
    sensing: Sensing | None = None,
    *,
    v_d: np.ndarray | None = None,
    a_d: np.ndarray | None = None,
    gain: float = 1.0,
) -> float:
    """σ = ln ρ / dt [1/s] of `loop_matrix` (module docstring): > 0, a mode grows like
    e^{σt}; < 0, every mode decays; inf where the Jacobian is not finite. Computed on a
    copy of ``controller``. Raises `LoopTooLong` past `MAX_STATES`."""
    A = loop_matrix(controller, dt, q_star, sensing, v_d=v_d, a_d=a_d, gain=gain)
    return _growth(A, dt)


def growth_rates(
    controller: Controller,
    dt: float,
    points: Sequence[Point],
    sensing: Sensing | None = None,
    gains: Sequence[float] = (1.0,),
) -> np.ndarray:
    """`loop_growth` [1/s] at each of ``points`` (each (q_d, q̇_d, q̈_d)) and loop gain
    of ``gains``, shape (points, gains): the Jacobians once per point. Raises
    `LoopTooLong` past `MAX_STATES`."""
    size = loop_states(controller, dt, sensing)
    if size > MAX_STATES:
        raise LoopTooLong(size)
    out = np.empty((len(points), len(gains)))
    for i, point in enumerate(points):
        jac = _jacobians(controller, dt, point)
        for j, g in enumerate(gains):
            out[i, j] = _growth(_assemble(*jac, controller.state_size, dt, sensing, g), dt)
    return out
