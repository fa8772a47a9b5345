"""What gain design (`dobc.gains`) and the gain checks (`dobc._stability`) share.

- the gains and configurations a caller passes, checked: `_as_gain`, `_configurations`;
- an arm's inertia as its gains see it: `_joint_inertia` (m_i of each joint),
  `_modal_coupling` (how much faster than ω the fastest mode is, squared) and `_modes`
  (the modes of M Ë + K_d Ė + K_p E = 0);
- the sampled loop with a `dobc.sensing.Sensing` (docs/equations.md §15): `_sensing`
  (the argument checked), `_mode_matrix` (one mode's exact discrete model with the
  sensing's velocity filter and delays), `_mode_growth` (its growth rate: the matrix's
  eigenvalues for short delays; for long ones the largest root of the loop's
  characteristic polynomial z^d D − N, `_loop_polynomials` and `_largest_root`, whose
  cost does not grow with the delay d), `_mode_stable` (its sign, by one count of
  roots), `_observer_range`, and the rules `default_gains` designs by and
  `stability_warnings` quotes: `DELAY_DESIGN`, `OBSERVER_DELAY_DESIGN`,
  `NOISE_FRACTION` (`_noise_bandwidth`) and `DESIGN_GAIN_MARGIN` (`_keep_margin`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.polynomial.polynomial as P
import scipy.linalg

from . import _validation as check
from ._delay_roots import _largest_root as _largest_root
from ._delay_roots import _roots_inside
from .errors import DimensionError, InvalidParameterError
from .sensing import Sensing

if TYPE_CHECKING:
    from .controllers import Controller
    from .robot import RobotModel

#: Rules with a `Sensing` (docs/equations.md §15; see `default_gains`).
DELAY_DESIGN = 0.1  # ω·τ_d of the fastest mode: ≤ 12° off the ζ = 1 loop's 76° margin
OBSERVER_DELAY_DESIGN = 0.3  # L·τ_d: 4× from the delayed observer loop's instability
NOISE_FRACTION = 0.01  # σ_τ of the observer / the joint's gravity capacity m g r
DESIGN_GAIN_MARGIN = 2.0  # the exact delayed model stays stable with the loop gain × 2


# ------------------------------------------------------- gains and configurations
def _as_gain(value: object, name: str, *, strictly_positive: bool = True) -> float | np.ndarray:
    """A scalar gain as a float, a vector of gains as a float64 array; checked."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number or numbers, got {value!r}") from exc
    if arr.ndim == 0:
        return float(check.gain(arr, 1, name, strictly_positive=strictly_positive)[0])
    if arr.ndim != 1:
        raise InvalidParameterError(f"{name} must be a scalar or a 1-D array, got {arr.shape}")
    return check.gain(arr, arr.shape[0], name, strictly_positive=strictly_positive)


def _configurations(robot: RobotModel, q: np.ndarray | None) -> np.ndarray:
    """``q`` as (N, nq) finite configurations; default the reference configuration."""
    if q is None:
        return robot.reference_configuration[None, :]
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"q must be configurations (numbers), got {q!r}") from exc
    if arr.ndim <= 1:
        return check.vector(arr, robot.nq, "q")[None, :]
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] != robot.nq:
        raise DimensionError(
            f"q must be one configuration ({robot.nq},) or several (N, {robot.nq}),"
            f" got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError("q must be finite")
    return arr


def _joint_inertia(robot: RobotModel, qs: np.ndarray, *, effective: bool = False) -> np.ndarray:
    """m_i [kg·m²] averaged over the configurations ``qs``: the diagonal of M_n, or
    (``effective``) 1 / diag(M_n⁻¹)."""
    if effective:
        return np.mean([1.0 / np.diag(np.linalg.inv(robot.mass_matrix(q))) for q in qs], axis=0)
    return np.mean([np.diag(robot.mass_matrix(q)) for q in qs], axis=0)


# ------------------------------------------------------------- inertia and modes
def _modal_coupling(robot: RobotModel, qs: np.ndarray, m: np.ndarray) -> float:
    """max over ``qs`` of λ_max(M_n⁻¹ diag m): how much faster than a joint of inertia
    m_ii the fastest mode is, squared (at one q with m = diag M_n(q): λ_max(M_n⁻¹ diag M_n))."""
    return max(
        float(scipy.linalg.eigh(np.diag(m), robot.mass_matrix(q), eigvals_only=True)[-1])
        for q in qs
    )


def _modes(kp: np.ndarray, kd: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Modal frequencies ω_j [rad/s], damping ratios ζ_j and λ_max(M⁻¹K_d) [1/s] of
    M Ë + K_d Ė + K_p E = 0 (undamped modes of (K_p, M), Rayleigh damping on them)."""
    w2, phi = scipy.linalg.eigh(np.diag(kp), M)  # φᵀ M φ = I
    w = np.sqrt(np.maximum(w2, 0.0))
    g = np.einsum("ij,i,ij->j", phi, kd, phi)  # diag(φᵀ K_d φ)
    zeta = g / (2.0 * w)
    gmax = float(scipy.linalg.eigh(np.diag(kd), M, eigvals_only=True)[-1])
    return w, zeta, gmax


# ------------------------------------------------------- the delayed loop (§15)
def _mode_matrix(
    w: float,
    zeta: float,
    L: float | None,
    dt: float,
    sensing: Sensing,
    gain: float = 1.0,
    delays: tuple[int, int] | None = None,
) -> np.ndarray:
    """One period's map x_{k+1} = A x_k of one mode of the sampled, delayed loop
    (docs/equations.md §15), linearised at rest on a unit inertia.

    Per period: the plant (a double integrator, ``gain`` = m_n/m the model's inertia
    over the true one) is sampled; the velocity estimate filters the sampled positions
    (or velocities) with `Sensing`'s filter; (q̃, v̂) enters a line of
    ``measurement_delay`` periods; the law τ = −ω² q̃ − 2ζω v̂ + d̂ with the torque NDOB
    d̂ = z − L v̂, z ← z + dt L (τ + L v̂ − z) (explicit Euler, as `Controller.step`);
    τ enters a line of ``command_delay`` periods and the plant integrates the torque
    leaving it, held over the period (exact ZOH). State: q, v, the filter's past inputs
    and outputs, the two delay lines, z. Quantisation, noise and slew are left out:
    they are not linear. ``delays`` = (measurement, command) replaces the sensing's:
    (0, d) carries the whole delay d in the command line, one entry a period — the same
    non-zero eigenvalues (`_loop_polynomials`), dm fewer states.
    """
    b, a, from_q = sensing._estimator(dt)
    dm, dc = (sensing.measurement_delay, sensing.command_delay) if delays is None else delays
    nb, na = b.size - 1, a.size - 1
    o_x, o_y, o_m = 2, 2 + nb, 2 + nb + na
    o_z = o_m + 2 * dm
    o_c = o_z + (L is not None)
    n = o_c + dc
    S = np.eye(n)  # row i: state entry i as a linear form of the state
    q, v = S[0], S[1]
    xs = np.vstack([q if from_q else v, S[o_x : o_x + nb]])
    y = b @ xs - a[1:] @ S[o_y : o_y + na]
    line = np.vstack([S[o_m:o_z], q, y])  # oldest first, (q̃, v̂) pairs
    qs, vs = line[0], line[1]
    tau = -(w * w) * qs - 2.0 * zeta * w * vs
    out = np.empty((n, n))
    if L is not None:
        z = S[o_z]
        tau = tau + z - L * vs
        out[o_z] = z + dt * L * (tau + L * vs - z)
    cmd = np.vstack([S[o_c:n], tau])
    u = gain * cmd[0]
    out[0] = q + dt * v + 0.5 * dt * dt * u
    out[1] = v + dt * u
    out[o_x : o_x + nb] = xs[:nb]
    out[o_y : o_y + na] = np.vstack([y, S[o_y : o_y + na]])[:na]
    out[o_m:o_z] = line[2:]
    out[o_c:n] = cmd[1:]
    return out


def _mode_growth(
    w: float, zeta: float, L: float | None, dt: float, sensing: Sensing, gain: float = 1.0
) -> float:
    """Growth rate σ = ln ρ(A) / dt [1/s] of `_mode_matrix` (> 0: the mode grows like
    e^{σt}; < 0: it decays).

    ρ is the largest |eigenvalue| of the matrix up to `EXACT_MODEL_SIZE` states; past it
    (long delays) the largest |root| of the loop's characteristic polynomial z^d D − N
    (`_loop_polynomials`, `_largest_root`), whose cost does not grow with the delay d;
    past `POLYNOMIAL_DEGREE` (a long Savitzky–Golay window) the eigenvalues of the
    matrix with the whole delay in its command line."""
    how = _model_kind(L, dt, sensing)
    if how == "polynomial":
        rho = _largest_root(*_loop_polynomials(w, zeta, L, dt, sensing, gain))
    else:
        d = sensing.measurement_delay + sensing.command_delay
        A = _mode_matrix(w, zeta, L, dt, sensing, gain, None if how == "matrix" else (0, d))
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return math.log(rho) / dt if rho > 0 else -math.inf


def _mode_stable(
    w: float, zeta: float, L: float | None, dt: float, sensing: Sensing, gain: float = 1.0
) -> bool:
    """Whether `_mode_growth` < 0 — on the polynomial, one count (`_roots_inside`): all
    its roots within |z| < 1 − 1e-12 (σ < −1e-12/dt)."""
    if _model_kind(L, dt, sensing) != "polynomial":
        return _mode_growth(w, zeta, L, dt, sensing, gain) < 0
    N, D, roots_D, d = _loop_polynomials(w, zeta, L, dt, sensing, gain)
    if not np.any(N):
        return bool(np.all(np.abs(roots_D) < 1.0))
    roots_N = np.roots(N[::-1]) if N.size > 1 else np.zeros(0, complex)
    total = max(N.size, D.size + d) - 1
    return _roots_inside(N, D, d, 1.0 - 1e-12, roots_N, roots_D)[0] >= total


#: `_mode_growth` takes the eigenvalues of `_mode_matrix` up to this many states (its
#: figures with short delays, O(n³)); past it, the characteristic polynomial.
EXACT_MODEL_SIZE = 100
#: The largest degree of D, N (the loop without its delay) `_largest_root` is given.
POLYNOMIAL_DEGREE = 40


#: The most states `_mode_growth` takes the eigenvalues of when the polynomial cannot be
#: used (a filter past `POLYNOMIAL_DEGREE`): 160 cost ~10 ms an evaluation, which design
#: and checks repeat tens of times; a Savitzky–Golay window of 1001 (`MAX_WINDOW`) would
#: take ~1 s each, half a minute a design. Past it the exact model is not evaluated
#: (`model_too_long`): the design keeps its delay and noise rules, the check says so.
MAX_EXACT_STATES = 160


def model_too_long(sensing: Sensing, dt: float) -> int | None:
    """The states of the delayed loop's model when it is past `MAX_EXACT_STATES` and no
    cheaper method applies (a long velocity filter), else None."""
    b, a, _ = sensing._estimator(dt)
    small = 3 + (b.size - 1) + (a.size - 1)  # (with an observer)
    if small <= POLYNOMIAL_DEGREE:
        return None
    states = small + sensing.measurement_delay + sensing.command_delay
    return states if states > MAX_EXACT_STATES else None


def _model_kind(L: float | None, dt: float, sensing: Sensing) -> str:
    """How `_mode_growth` computes: ``"matrix"`` (`_mode_matrix` of at most
    `EXACT_MODEL_SIZE` states), ``"polynomial"`` (its filter and observer of at most
    `POLYNOMIAL_DEGREE` states, any delay) or ``"compact"`` (the matrix, delays in one
    line)."""
    b, a, _ = sensing._estimator(dt)
    small = 2 + (b.size - 1) + (a.size - 1) + (L is not None)  # the states but the delays
    if small + 2 * sensing.measurement_delay + sensing.command_delay <= EXACT_MODEL_SIZE:
        return "matrix"
    return "polynomial" if small <= POLYNOMIAL_DEGREE else "compact"


def _loop_polynomials(
    w: float, zeta: float, L: float | None, dt: float, sensing: Sensing, gain: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(N, D, the roots of D, d): the loop of `_mode_matrix` as z^{−d} N(z)/D(z), d =
    measurement_delay + command_delay, so that its closed-loop eigenvalues other than 0
    are the roots of z^d D(z) − N(z) (coefficients in ascending powers of z).

    Per unit of applied torque u the plant gives q = g dt² (z + 1) / (2 (z − 1)²) and
    v = g dt / (z − 1) (ZOH); the estimate v̂ = B(z)/A(z) x of x = q or v (`Sensing`'s
    filter, B, A in z⁻¹ brought to powers of z); the law τ = −ω² q̃ − 2ζω v̂, with the
    observer τ = −(ω² q̃ + 2ζω v̂)(z − 1 + dt L)/(z − 1) − L v̂ (its z ← z − dt L (ω² q̃ +
    2ζω v̂)). The delays commute with these maps: the loop gain is z^{−d} τ/u whatever
    the split, and D = A (z − 1)^{2 or 3} is kept whole (no cancellation), so the roots
    of z^d D − N are exactly the matrix's eigenvalues but for dm zeros."""
    b, a, from_q = sensing._estimator(dt)
    nb, na = b.size - 1, a.size - 1
    K = max(nb, na)
    Fn, Fd = np.zeros(K + 1), np.zeros(K + 1)
    Fn[K - np.arange(nb + 1)] = b  # B(z)·z^K, ascending
    Fd[K - np.arange(na + 1)] = a
    pq = gain * dt * dt / 2.0 * np.array([1.0, 1.0])  # q·(z − 1)²/u
    pv = gain * dt * np.array([-1.0, 1.0])  # v·(z − 1)²/u
    x = P.polymul(Fn, pq if from_q else pv)  # v̂ · A (z − 1)² / u
    E = P.polyadd(w * w * P.polymul(pq, Fd), 2.0 * zeta * w * x)  # (ω² q̃ + 2ζω v̂)·…
    D = P.polymul(Fd, [1.0, -2.0, 1.0])
    ones = 2
    if L is None:
        N = -E
    else:
        N = -P.polymul(E, [dt * L - 1.0, 1.0]) - L * P.polymul(x, [-1.0, 1.0])
        D = P.polymul(D, [-1.0, 1.0])
        ones = 3
    roots = np.concatenate([np.ones(ones), np.zeros(K - na), np.roots(a) if na else []])
    d = sensing.measurement_delay + sensing.command_delay
    return np.trim_zeros(N, "b"), D, roots.astype(complex), d


def _observer_range(controller: Controller) -> list[float | None]:
    """The observer gains the per-mode model is evaluated at: its least and largest."""
    if controller.observer is None:
        return [None]
    L = controller.observer.gain
    return sorted({float(np.min(L)), float(np.max(L))})


def _noise_bandwidth(robot: RobotModel, qs: np.ndarray, sensing: Sensing, dt: float) -> np.ndarray:
    """Per joint, the L [rad/s] at which the observer's torque noise σ_τ,i =
    L √(Σ_j (M_n,ij σ_v,j)²) reaches `NOISE_FRACTION` of the joint's gravity capacity
    m g r (`dobc.sizing`); inf where either is 0."""
    from .sizing import _gravity_capacity

    sigma = sensing.velocity_noise_std(dt, robot.nv, robot.model)
    gain = np.max([np.sqrt(robot.mass_matrix(q) ** 2 @ sigma**2) for q in qs], axis=0)
    scale = np.mean([_gravity_capacity(robot, q) for q in qs], axis=0)
    ok = (gain > 0) & (scale > 0)
    return np.where(ok, NOISE_FRACTION * scale / np.where(ok, gain, 1.0), np.inf)


def _keep_margin(
    w: float, modes: list[tuple[float, float]], bw: np.ndarray, dt: float, sensing: Sensing
) -> tuple[float, np.ndarray]:
    """ω and L lowered together by steps of 0.8 until every mode (ω_j/ω ratio, ζ_j) of
    the exact delayed model is stable with the loop gain × `DESIGN_GAIN_MARGIN` (left as
    they are where that model is too long to evaluate: `model_too_long`)."""
    if model_too_long(sensing, dt) is not None:
        return w, bw
    for _ in range(40):
        Ls = sorted({float(np.min(bw)), float(np.max(bw))})
        if all(
            _mode_stable(w * r, z, L, dt, sensing, DESIGN_GAIN_MARGIN) for r, z in modes for L in Ls
        ):
            break
        w, bw = 0.8 * w, 0.8 * bw
    return w, bw
