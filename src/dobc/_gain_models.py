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


def _largest_root(N: np.ndarray, D: np.ndarray, roots_D: np.ndarray, d: int) -> float:
    """ρ = max |z| over the roots of p(z) = z^d D(z) − N(z) (ascending coefficients;
    ``roots_D`` those of D, exactly), without its O((d + deg D)³) eigenvalues.

    ρ is the least r at which `_roots_inside` counts all deg p roots. Between |p_0/p_n|
    ^{1/n} ≤ ρ (the product of the roots) and the least r > max |roots_D| with r^d min|D|
    > max|N| on |z| = r (then |Λ| < 1 on the circle: all roots inside), ln r is bisected
    to 1e-12; and from each circle's points |Λ| = 1 (and η + 1/Λ'(η) by each root η of N,
    where a root of p nearly cancels one of N), Newton's method on ln Λ(z) = 0
    (`_polish`) finds roots: one past the lower end z* raises it to |z*|, and ends the
    search when the count at |z*|(1 + 1e-10) has them all (a few circles, mostly). The
    growth rate is then within 1e-10/dt of the exact one: about what the coefficients
    of N and D carry when the loop's roots cluster at z = 1 (ω dt ≪ 1)."""
    p = np.zeros(max(N.size, D.size + d))
    p[d : d + D.size] += D
    p[: N.size] -= N
    nonzero = np.flatnonzero(p)
    q = p[nonzero[0] : nonzero[-1] + 1]  # (roots at 0 stripped)
    if q.size == 1:
        return 0.0
    if not np.any(N):
        return float(np.max(np.abs(roots_D)))
    roots_N = np.roots(N[::-1]) if N.size > 1 else np.zeros(0, complex)
    total = p.size - 1
    moduli = np.abs(roots_D)
    lo, hi = math.log(abs(q[0]) / abs(q[-1])) / (q.size - 1), _outer_bound(N, D, d, moduli)

    def count(x: float) -> tuple[int, np.ndarray]:
        r = math.exp(x)
        if np.any(np.abs(moduli - r) < 1e-12 * r):  # (D's roots never on the circle)
            r *= 1.0 + 1e-11
        return _roots_inside(N, D, d, r, roots_N, roots_D)

    with np.errstate(all="ignore"):  # next to each root η of N, Λ ≈ Λ'(η)(z − η) = 1
        eta = roots_N[np.abs(roots_N) > 0]
        slope = P.polyval(eta, P.polyder(N)) / (
            eta**d * D[-1] * np.prod(eta[:, None] - roots_D[None, :], axis=1)
        )
        near = eta + 1.0 / slope
        near = near[np.isfinite(near)]
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        n, ends = count(mid)
        if n >= total:
            hi = mid
        else:
            lo = mid
        found = _polish(N, D, d, roots_N, roots_D, np.concatenate([ends, near]))
        top = math.log(float(np.max(np.abs(found)))) if found.size else -math.inf
        if lo < top <= hi + 1e-12:  # a root past lo: ρ ≥ |z|
            lo = min(top, hi)
            if count(top + 1e-10)[0] >= total:  # and none past it
                return math.exp(top)
            lo = min(top + 1e-10, hi)
    return math.exp(hi)


def _outer_bound(N: np.ndarray, D: np.ndarray, d: int, moduli: np.ndarray) -> float:
    """ln of an r past which p has no roots: the least r > max |roots of D| (found by
    bisection on ln r) with d ln r + ln|D_lead| + Σ ln(r − |ζ|) > ln Σ |N_k| r^k, i.e.
    r^d min|D| > max|N| on |z| = r."""
    a = abs(N)
    lead = math.log(abs(D[-1]))

    def clear(x: float) -> bool:
        r = math.exp(x)
        gaps = r - moduli
        if np.any(gaps <= 0):
            return False
        return d * x + lead + float(np.sum(np.log(gaps))) > math.log(float(np.polyval(a[::-1], r)))

    lo = math.log(max(float(np.max(moduli)), 1e-300)) + 1e-12
    step = 1.0 / max(d, 1)
    hi = lo + step
    for _ in range(200):
        if clear(hi):
            break
        lo, hi, step = hi, hi + 2.0 * step, 2.0 * step
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        if clear(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _polish(
    N: np.ndarray, D: np.ndarray, d: int, roots_N: np.ndarray, roots_D: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """The roots of p that Newton's method on ln Λ(z) = ln N − d ln z − ln D reaches
    from ``z`` (all at once; each step at most half the way to the nearest root of N or
    D, where ln Λ is singular; those whose last of ≤ 40 steps moved them under 1e-10,
    with |ln Λ| < 1e-3: next to a root of N, ln Λ is known to ~1e-6 only, so its root
    to ~1e-11 — `_largest_root` checks each by a count)."""
    if not z.size:
        return z
    dN = P.polyder(N)
    singular = np.concatenate([roots_N, roots_D])[None, :]
    for _ in range(40):
        with np.errstate(all="ignore"):
            gaps = z[:, None] - roots_D[None, :]
            n = P.polyval(z, N)
            f = np.log(n) - d * np.log(z) - np.log(D[-1] * np.prod(gaps, axis=1))
            f = f.real + 1j * ((f.imag + math.pi) % _TWO_PI - math.pi)  # (the branch at 0)
            step = f / (P.polyval(z, dN) / n - d / z - np.sum(1.0 / gaps, axis=1))
            room = 0.5 * np.min(np.abs(z[:, None] - singular), axis=1)
            z = z - step * np.minimum(1.0, room / np.abs(step))
        if not np.any(np.abs(step) > 1e-13 * np.abs(z)):  # (all still or lost)
            break
    ok = np.isfinite(z) & (np.abs(step) < 1e-10 * np.abs(z)) & (np.abs(f) < 1e-3)
    return z[ok]


_TWO_PI = 2.0 * math.pi


def _roots_inside(
    N: np.ndarray, D: np.ndarray, d: int, r: float, roots_N: np.ndarray, roots_D: np.ndarray
) -> tuple[int, np.ndarray]:
    """How many roots p(z) = z^d D(z) − N(z) has in |z| < r (no root of D on the circle),
    and the points of the circle where |Λ| = 1 (where `_polish` starts).

    The argument principle with p = z^d D (1 − Λ), Λ = N / (z^d D): the roots inside are
    d + those of D inside + the turns of Λ around 1 along the circle, and those are its
    signed crossings of the ray (1, ∞): where arg Λ passes a multiple of 2π on an arc
    where |Λ| > 1. The arcs' ends solve g(θ) = ln|N| − ln|D| − d ln r = 0 — a function
    that does not turn with z^d. g is sampled (`_angles`: refined around each root of N
    and D, and around the near-unit roots of the polynomial |N(ru)|² − r^{2d}|D(ru)|²),
    its extrema between samples added (a dip or a peak that only just crosses 0: a
    narrow gap or arc, as next to a root of p near a root of N), and each sign change
    solved (`_newton`). Along an arc, arg Λ = arg N − dθ − arg D is followed exactly: its
    value at the start, and at the end the branch that the closed-form change of
    arg(re^{iθ} − ζ) over the roots ζ of N and D gives (`_arg_change`) — so the count
    does not rest on sampling the d turns."""
    circle = _Circle(N, D, d, r, roots_D)
    inside_N = int(np.sum(np.abs(roots_N) < r))
    inside_D = int(np.sum(np.abs(roots_D) < r))
    theta = _angles(np.concatenate([roots_N, roots_D]), r, circle.crossings())
    g, slope = circle.g(theta)
    slope[(theta == 0.0) | (theta == math.pi)] = 0.0  # (g is even: extrema there, sampled)
    turns = np.flatnonzero(slope * np.roll(slope, -1) < 0)
    if turns.size:  # g's extrema between samples: where a narrow gap or arc may hide
        a, b = _bracket(theta, turns)
        peaks = _newton(circle.slope, a, b, 1e-10)  # (inside a gap of depth ~1e-13)
        theta = np.unique(np.append(theta, peaks % _TWO_PI))
        g, _ = circle.g(theta)
    above = g > 0
    none = np.zeros(0, complex)
    if above.all():  # |Λ| > 1 on the whole circle: Λ turns as N / z^d D
        return inside_N, none
    if not above.any():
        return d + inside_D, none
    change = np.flatnonzero(above != np.roll(above, -1))
    a, b = _bracket(theta, change)
    c = _newton(circle.g, a, b, 1e-14) % _TWO_PI
    rises = ~above[change]  # g goes up through 0: an arc starts
    order = np.argsort(c)
    c, rises = c[order], rises[order]
    first = int(np.argmax(rises))
    c, rises = np.roll(c, -first), np.roll(rises, -first)
    starts = c[rises]
    ends = np.append(c, c[0] + _TWO_PI)[np.flatnonzero(rises) + 1]  # (rises, falls alternate)
    ends = np.where(ends <= starts, ends + _TWO_PI, ends)
    f1, f2 = circle.phase(starts), circle.phase(ends)
    turn = (
        -d * (ends - starts)
        + _arg_change(roots_N, r, starts, ends)
        - _arg_change(roots_D, r, starts, ends)
    )
    f2 += _TWO_PI * np.round((f1 + turn - f2) / _TWO_PI)
    crossed = int(np.sum(np.floor(f2 / _TWO_PI) - np.floor(f1 / _TWO_PI)))
    return d + inside_D + crossed, r * np.exp(1j * c)


class _Circle:
    """N, D and Λ = N / (z^d D) on the circle z = r e^{iθ}, vectorised over θ."""

    def __init__(self, N: np.ndarray, D: np.ndarray, d: int, r: float, roots_D: np.ndarray):
        self.Nr = N * r ** np.arange(N.size)  # N(ru), D(ru): coefficients
        self.Dr = D * r ** np.arange(D.size)
        self.d, self.s = d, d * math.log(r)
        self.poles = roots_D / r
        self.scale = D[-1] * r**roots_D.size

    def _values(self, theta: np.ndarray) -> tuple[np.ndarray, ...]:
        """u = e^{iθ}, N(ru) and its first two u-derivatives (Horner), D(ru) — from its
        roots: near a cluster of them (z = 1) its coefficients cancel — and u − ζ/r."""
        u = np.exp(1j * theta)
        n = np.full(theta.size, self.Nr[-1], dtype=complex)
        n1 = np.zeros(theta.size, dtype=complex)
        n2 = np.zeros(theta.size, dtype=complex)
        for c in self.Nr[-2::-1]:
            n2 = n2 * u + 2.0 * n1
            n1 = n1 * u + n
            n = n * u + c
        gaps = u[:, None] - self.poles[None, :]
        return u, n, n1, n2, self.scale * np.prod(gaps, axis=1), gaps

    def g(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g = ln|N| − ln|D| − d ln r and g' = dg/dθ = −Im(u N'/N) + Σ Im(u / (u − ζ/r))."""
        u, n, n1, _, dd, gaps = self._values(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.log(np.abs(n)) - np.log(np.abs(dd)) - self.s
            slope = -np.imag(u * n1 / n) + np.imag(np.sum(u[:, None] / gaps, axis=1))
        return g, slope

    def slope(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g' and g'' = −Re(u N'/N + u² (N''/N − (N'/N)²)) − Σ Re(u (ζ/r) / (u − ζ/r)²)."""
        u, n, n1, n2, _, gaps = self._values(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = n1 / n
            slope = -np.imag(u * k) + np.imag(np.sum(u[:, None] / gaps, axis=1))
            bend = -np.real(u * k + u * u * (n2 / n - k * k))
            bend -= np.real(np.sum(u[:, None] * self.poles[None, :] / gaps**2, axis=1))
        return slope, bend

    def phase(self, theta: np.ndarray) -> np.ndarray:
        """arg Λ in (−π, π]."""
        _, n, _, _, dd, _ = self._values(theta)
        return np.angle(n * np.conj(dd) * np.exp(-1j * self.d * (theta % _TWO_PI)))

    def crossings(self) -> np.ndarray:
        """Angles of the roots near the unit circle of u^k (|N(ru)|² − e^{2s} |D(ru)|²):
        the arcs' ends, roughly where they cluster (`_angles` refines around them)."""
        a, b = self.Nr.size - 1, self.Dr.size - 1
        M = max(a, b)
        F = np.zeros(2 * M + 1)
        wn, wd = (math.exp(-2.0 * self.s), 1.0) if self.s > 0 else (1.0, math.exp(2.0 * self.s))
        F[M - a : M + a + 1] += wn * np.convolve(self.Nr, self.Nr[::-1])
        F[M - b : M + b + 1] -= wd * np.convolve(self.Dr, self.Dr[::-1])
        F = np.trim_zeros(F)
        if F.size < 2:
            return np.zeros(0)
        u = np.roots(F[::-1])
        return np.angle(u[np.abs(np.abs(u) - 1.0) < 0.05])


def _angles(roots: np.ndarray, r: float, crossings: np.ndarray) -> np.ndarray:
    """Angles [0, 2π) on which `_roots_inside` samples g: 64 even ones, ``crossings``
    (± 1e-9, and midway between neighbours), and around each root ζ ≠ 0 of N and D
    arg ζ ± δ 2^k up to π, δ = |r − |ζ|| / √(r|ζ|) (the width of its dip or peak in g)."""
    parts = [np.linspace(0.0, _TWO_PI, 64, endpoint=False)]  # (0 and π among them)
    if crossings.size:
        e = np.sort(crossings % _TWO_PI)
        mid = 0.5 * (e + np.append(e[1:], e[0] + _TWO_PI))
        parts += [e, e - 1e-9, e + 1e-9, mid]
    for z in roots:
        size = abs(z)
        if size == 0.0:
            continue
        delta = max(abs(size - r) / math.sqrt(size * r), 1e-15)
        off = delta * 2.0 ** np.arange(-2, max(1, math.ceil(math.log2(math.pi / delta))) + 1)
        off = off[off < math.pi]
        parts.append(math.atan2(z.imag, z.real) + np.concatenate([[0.0], off, -off]))
    return np.unique(np.concatenate(parts) % _TWO_PI)


def _bracket(theta: np.ndarray, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The intervals (θ_i, θ_{i+1}) of ``where`` on the circle (the last wraps past 2π)."""
    a = theta[where]
    b = np.append(theta[1:], theta[0] + _TWO_PI)[where]
    return a, b


def _newton(f, a: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """The zeros of f (a function giving values and slopes) in the brackets (a, b), f(a)
    and f(b) of opposite signs: Newton's steps kept inside the shrinking brackets
    (bisection where one would leave), all at once, to ``tol`` [rad]."""
    (fa, _), (fb, _) = f(a), f(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a - fa * (b - a) / (fb - fa)  # (the false position to start)
    x = np.where((x > a) & (x < b), x, 0.5 * (a + b))
    for _ in range(100):
        fx, slope = f(x)
        right = (fx > 0) == (fa > 0)  # the zero is in (x, b)
        a, fa = np.where(right, x, a), np.where(right, fx, fa)
        b = np.where(right, b, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = fx / slope
        inside = (x - step > a) & (x - step < b)
        x = np.where(inside, x - step, 0.5 * (a + b))
        if np.all((b - a < tol) | (inside & (np.abs(step) < tol))):
            break
    return x


def _arg_change(roots: np.ndarray, r: float, t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """Per arc (t1 < t2), Σ over ``roots`` ζ of the change of arg(re^{iθ} − ζ) from t1
    to t2, in closed form: θ + arg(r − ζe^{−iθ}) for |ζ| < r, arg(−ζ) + arg(1 −
    (r/ζ)e^{iθ}) for |ζ| > r, each continuous along the circle."""
    t1, t2 = t1[:, None], t2[:, None]
    z = roots[None, :]
    inner = np.abs(z) < r
    zi = np.where(inner, z, 0.0)
    ro = np.where(inner, 0.0, r / np.where(inner, 1.0, z))  # r/ζ outside
    e1, e2 = np.exp(1j * t1), np.exp(1j * t2)
    change = np.where(
        inner,
        (t2 - t1) + np.angle(r - zi / e2) - np.angle(r - zi / e1),
        np.angle(1.0 - ro * e2) - np.angle(1.0 - ro * e1),
    )
    return change.sum(axis=1)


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
