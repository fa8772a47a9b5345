"""A member's functions as linear maps, for the numpy step (`dobc.members._numpy_step`).

The functions of a member pair are called once on symbolic per-joint vectors
(`Linear`), with the gains and dt as numbers: where every function is linear in the
table's rows, they return the coefficients of a linear map from the step's inputs to its
outputs, which the numpy step then applies as one matrix product each step (as the
built-in numpy step of `dobc._step` does with `dobc.equations.linear_step`):

- stage A: the law's ``vectors`` (w, x), from E, Ė, q, q̇, q_d, q̇_d, q̈_d, G_n, m;
- stage B: per state z⁺ = z + dt ż (with τ = the unsaturated torque, the part a
  saturation changes, dt ∂ż/∂τ (τ_sat − τ), added after), τ, d̂, from those and the
  products with M_n, C_n and the states.

A function that is not linear — a product of two inputs, a numpy function such as
``np.tanh`` on a `Linear` (a TypeError), a result that is not one — makes its stage run
the functions themselves, on whole vectors. A probe on random rows checks that what the
map gives is what the functions give.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

#: The row of constants (an affine term of a function) in a `Linear`.
ONE = "1"

#: The per-joint inputs a function may read, besides the products and the states.
BASE = ("q", "v", "q_d", "v_d", "a_d", "E", "Ed", "G", "m")


class NotLinear(Exception):
    """A function of the pair is not linear in its per-joint inputs."""


class Linear:
    """A symbolic vector: Σ_r c_r ∘ row_r over named rows, c_r per-joint coefficients
    (`ONE`: a constant term). Defined: +, −, negation, products with numbers or
    coefficient vectors, division by them (numpy defers to these:
    ``__array_ufunc__ = None``, so a numpy function of one raises TypeError)."""

    __array_ufunc__ = None
    __slots__ = ("terms",)

    def __init__(self, terms: dict[str, Any] | str) -> None:
        self.terms = {terms: 1.0} if isinstance(terms, str) else terms

    def _combine(self, other: object, sign: float) -> Linear:
        if isinstance(other, int | float) and not isinstance(other, bool) and other == 0:
            return self
        terms = dict(self.terms)
        for k, c in as_linear(other).terms.items():
            terms[k] = terms[k] + sign * c if k in terms else sign * c
        return Linear(terms)

    def __add__(self, other: object) -> Linear:
        return self._combine(other, 1.0)

    __radd__ = __add__

    def __sub__(self, other: object) -> Linear:
        return self._combine(other, -1.0)

    def __rsub__(self, other: object) -> Linear:
        return (-self)._combine(other, 1.0)

    def __neg__(self) -> Linear:
        return Linear({k: -c for k, c in self.terms.items()})

    def __pos__(self) -> Linear:
        return self

    def __mul__(self, k: object) -> Linear:
        return Linear({r: c * _number(k) for r, c in self.terms.items()})

    __rmul__ = __mul__

    def __truediv__(self, k: object) -> Linear:
        return Linear({r: c / _number(k) for r, c in self.terms.items()})

    def __bool__(self) -> bool:  # (an `if` on an unknown: not an equation of the joint)
        raise TypeError("the truth value of an unknown")

    def coefficient(self, row: str, n: int) -> np.ndarray:
        """The coefficients of ``row`` as a vector of ``n`` (zeros if absent)."""
        c = self.terms.get(row, 0.0)
        if np.ndim(c) == 0:
            return np.full(n, float(c))
        return np.broadcast_to(np.asarray(c, dtype=float), (n,)).copy()

    def substitute(self, row: str, value: Linear) -> Linear:
        """This map with ``row`` replaced by ``value``."""
        if row not in self.terms:
            return self
        rest = Linear({k: c for k, c in self.terms.items() if k != row})
        return rest + value * self.terms[row]

    def evaluate(self, values: Mapping[str, np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
        """(Σ c_r ∘ values[r], Σ |c_r ∘ values[r]|): its value at ``values``, and a scale."""
        out, scale = np.zeros(n), np.zeros(n)
        for r in self.terms:
            term = self.coefficient(r, n) * (1.0 if r == ONE else values[r])
            out += term
            scale += np.abs(term)
        return out, scale


def _number(k: object) -> Any:
    """``k`` if it is a coefficient (a number or a vector of numbers), else TypeError."""
    if isinstance(k, Linear):
        raise TypeError("a product of two unknowns is not linear")
    if isinstance(k, bool) or not isinstance(k, int | float | np.number | np.ndarray):
        raise TypeError(f"a coefficient {type(k).__name__}")
    if isinstance(k, np.ndarray) and k.dtype.kind not in "iuf":
        raise TypeError(f"a coefficient of dtype {k.dtype}")
    return k


def as_linear(value: object) -> Linear:
    """``value`` as a `Linear`: itself, or a constant (a number, a vector of numbers)."""
    if isinstance(value, Linear):
        return value
    try:
        c = _number(value)
    except TypeError:
        raise NotLinear(f"a {type(value).__name__}") from None
    if isinstance(c, int | float) and c == 0:
        return Linear({})
    return Linear({ONE: c})


class Traced:
    """What the pair's functions are as linear maps for one set of gains and dt: ``w``,
    ``x`` (stage A; None where ``vectors`` is not linear), and ``zn`` (one per state,
    with τ = ``raw``, τ before saturation), ``zn_free`` (the same without the τ term),
    ``raw``, ``dhat`` with ``dtau`` (per state, the coefficients dt ∂ż/∂τ of τ in z⁺:
    z⁺ = ``zn_free`` + ``dtau`` τ) — None where a function of stage B is not linear."""

    def __init__(self) -> None:
        self.w: Linear | None = None
        self.x: Linear | None = None
        self.zn: list[Linear] | None = None
        self.zn_free: list[Linear] | None = None
        self.raw: Linear | None = None
        self.dhat: Linear | None = None
        self.dtau: np.ndarray | None = None


def _call(spec: tuple[Callable[..., Any], tuple[str, ...]], env: Mapping[str, Any]) -> Any:
    fn, args = spec
    return fn(*[env[a] for a in args])


def trace(law, obs, lay, P: np.ndarray, same_space: bool) -> Traced:
    """The pair's functions (``law``, ``obs``: the member classes; ``lay``: their
    `dobc.members.compile.Layout`) traced with the gains and dt of ``P``."""
    n = P.shape[1]
    out = Traced()
    env: dict[str, Any] = {b: Linear(b) for b in BASE if same_space or b not in ("q", "q_d")}
    env |= {p: Linear(p) for p in lay.products}
    env |= {name: Linear(f"z{s}") for s, name in enumerate(lay.state_names)}
    env["dt"] = P[lay.p_dt]
    # (the law's and the observer's gains apart: they may share a name)
    lenv = env | {g: P[i] for g, i in lay.law_gains.items()}
    oenv = env | {g: P[i] for g, i in lay.obs_gains.items()}
    lspec = law.spec()
    ospec = obs.spec() if obs is not None else None
    try:
        w, x = _call(lspec["vectors"], lenv)
        out.w, out.x = as_linear(w), as_linear(x)
        _check_finite(out.w, out.x)
    except Exception:  # not linear (or not (w, x)): the function itself runs
        out.w = out.x = None
    try:
        dhat = as_linear(_call(ospec["estimate"], oenv)) if ospec else Linear({})
        raw = as_linear(_call(lspec["torque"], lenv | {"dhat": dhat}))
        zn: list[Linear] = []
        zn_free: list[Linear] = []
        dtau = np.zeros((lay.k, n))
        if ospec is not None:
            rates = _call(ospec["rate"], oenv | {"dhat": dhat, "tau": Linear("tau")})
            rates = (rates,) if lay.k == 1 else tuple(rates)
            if len(rates) != lay.k:
                raise NotLinear("not one rate a state")
            for s, rate in enumerate(rates):
                rate = as_linear(rate)
                dtau[s] = env["dt"] * rate.coefficient("tau", n)
                zn.append(Linear(f"z{s}") + env["dt"] * rate.substitute("tau", raw))
                zn_free.append(Linear(f"z{s}") + env["dt"] * rate.substitute("tau", Linear({})))
        _check_finite(raw, dhat, *zn)
        if not np.all(np.isfinite(dtau)):
            raise NotLinear("a coefficient is not finite")
        out.raw, out.dhat, out.zn, out.zn_free, out.dtau = raw, dhat, zn, zn_free, dtau
    except Exception:
        out.raw = out.dhat = out.zn = out.zn_free = out.dtau = None
    if out.w is not None or out.raw is not None:
        _probe(out, lspec, ospec, lenv, oenv, lay, n)
    return out


def _check_finite(*maps: Linear) -> None:
    for m in maps:
        for c in m.terms.values():
            if not (math.isfinite(c) if np.ndim(c) == 0 else np.isfinite(c).all()):
                raise NotLinear("a coefficient is not finite")


def _probe(out: Traced, lspec, ospec, lenv: dict, oenv: dict, lay, n: int) -> None:
    """Drop a stage whose map does not give, on random rows, what its functions give (a
    function that behaves otherwise on numbers than on `Linear`)."""
    rng = np.random.default_rng(20240601)
    values = {k: rng.uniform(-1.0, 1.0, n) for k, v in lenv.items() if isinstance(v, Linear)}
    values |= {f"z{s}": values[name] for s, name in enumerate(lay.state_names)}
    numeric = {k: (values[k] if isinstance(v, Linear) else v) for k, v in lenv.items()}
    onumeric = {k: (values[k] if isinstance(v, Linear) else v) for k, v in oenv.items()}

    def same(lin: Linear, got: object) -> bool:
        value, scale = lin.evaluate(values, n)
        got = np.broadcast_to(np.asarray(got, dtype=float), (n,))
        return bool(np.all(np.abs(got - value) <= 1e-9 * (scale + 1e-300)))

    with np.errstate(all="ignore"):
        if out.w is not None:
            try:
                w, x = _call(lspec["vectors"], numeric)
                ok = same(out.w, w) and same(out.x, x)  # type: ignore[arg-type]
            except Exception:
                ok = False
            if not ok:
                out.w = out.x = None
        if out.raw is not None:
            assert out.dhat is not None and out.zn is not None and out.dtau is not None
            try:
                dhat = _call(ospec["estimate"], onumeric) if ospec else np.zeros(n)
                ok = same(out.dhat, dhat)
                raw = _call(lspec["torque"], numeric | {"dhat": dhat})
                ok = ok and same(out.raw, raw)
                if ospec is not None:
                    tau = out.raw.evaluate(values, n)[0]
                    rates = _call(ospec["rate"], onumeric | {"dhat": dhat, "tau": tau})
                    rates = (rates,) if lay.k == 1 else tuple(rates)
                    dt = numeric["dt"]
                    for s, zn in enumerate(out.zn):
                        ok = ok and same(zn, values[f"z{s}"] + dt * np.asarray(rates[s]))
            except Exception:
                ok = False
            if not ok:
                out.raw = out.dhat = out.zn = out.zn_free = out.dtau = None


def blocks(
    outputs: list[Linear],
    columns: Mapping[str, int],
    width: int,
    n: int,
    check: str | None = None,
) -> np.ndarray:
    """The matrix of ``outputs`` (each n entries, one after another) from an input vector
    of ``width`` entries in which row ``r`` of a `Linear` starts at ``columns[r]``: blocks
    of per-joint diagonals. ``check`` (``"first"``, ``"last"``): one more output, every
    input entry weighed by the sum of its column's magnitudes (1 where that is 0), so
    that it is finite only if every input is."""
    extra = 0 if check is None else 1
    B = np.zeros((len(outputs) * n + extra, width))
    top = 1 if check == "first" else 0
    joints = np.arange(n)
    for o, lin in enumerate(outputs):
        for name, c in lin.terms.items():
            B[top + o * n + joints, columns[name] + joints] += np.broadcast_to(c, (n,))
    if check is not None:
        weight = np.abs(B).sum(axis=0)
        weight[weight == 0.0] = 1.0
        B[0 if check == "first" else -1] = weight
    return B


def _uniform(c: np.ndarray) -> bool:
    return bool(np.all(c == c[0]))


def scalar(
    outputs: list[Linear],
    rows: Mapping[str, int],
    n_rows: int,
    f_rows: list[int],
    k_columns: Mapping[str, int],
    k_width: int,
    n: int,
    check: str | None = None,
) -> tuple[np.ndarray | None, np.ndarray]:
    """The same map as (K, S): outputs (one row of n each) = S · [``n_rows`` input rows],
    where row ``rows[r]`` holds row r of a `Linear` and rows ``f_rows`` hold F = K · [the
    input vector of ``k_width`` entries, row r from ``k_columns[r]``] — the part of the
    coefficients that differs between joints (the per-joint gains), as one per-joint
    combination (a base) for each output whose coefficients are not the same number on
    every joint, shared by the outputs it is a multiple of (K: a row of n for each base,
    into the first rows ``f_rows``). ``check``: one more output, the sum of every input
    row. K is None where every coefficient is one number."""
    coefs = [{r: lin.coefficient(r, n) for r in lin.terms} for lin in outputs]
    varying = sorted({r for co in coefs for r, c in co.items() if not _uniform(c)})
    top = 1 if check == "first" else 0
    S = np.zeros((len(outputs) + (check is not None), n_rows))
    bases: list[np.ndarray] = []
    zero = np.zeros(n)
    for o, co in enumerate(coefs):
        own = top + o
        mixed = any(not _uniform(co[r]) for r in varying if r in co)
        for r, c in co.items():
            if not (mixed and r in varying):
                S[own, rows[r]] += c[0]
        if not mixed:
            continue
        vec = np.concatenate([co.get(r, zero) for r in varying])
        for j, b in enumerate(bases):
            i = int(np.argmax(np.abs(b)))
            alpha = vec[i] / b[i]
            if np.allclose(vec, alpha * b, rtol=4e-16, atol=0.0):
                S[own, f_rows[j]] = alpha
                break
        else:
            bases.append(vec)
            S[own, f_rows[len(bases) - 1]] = 1.0
    if check is not None:
        S[0 if check == "first" else -1] = 1.0
    if not bases:
        return None, S
    maps = [Linear({r: b[i * n : (i + 1) * n] for i, r in enumerate(varying)}) for b in bases]
    return blocks(maps, k_columns, k_width, n), S
