"""The largest root modulus of z^d D(z) − N(z) without its O((d + deg D)³) eigenvalues:
how `dobc._gain_models._mode_growth` takes the growth rate of a loop with a long delay
(docs/equations.md §15). `_largest_root` bisects ln r on exact counts of the roots
inside |z| < r (`_roots_inside`, the argument principle on Λ = N / (z^d D), which never
samples the d turns of z^d) and polishes the roots it meets by Newton's method."""

from __future__ import annotations

import math

import numpy as np
import numpy.polynomial.polynomial as P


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
