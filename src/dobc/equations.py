"""The equations of dobc's control laws and observers, as code (docs/equations.md §14).

Each function below is one line of docs/equations.md, written for one joint (floats) or
for all joints at once (numpy vectors): the products with M_n and C_n are its inputs
(``Ma_d`` is M_n q̈_d, ``CTv`` is C_nᵀ q̇, …), so everything else is per joint. These
are the only statements of the equations:

- the controllers' own methods (`dobc.controllers.Controller.law`, the observers'
  ``derivative``) call them on vectors: the continuous mode and any subclass use those;
- `step_kernel`, the compiled controller step (numba, `dobc._jit`), calls them joint by
  joint, between the four products and the finiteness verdict;
- the numpy step (`dobc._step`) calls them once on symbolic vectors (`Linear`) to find
  the linear map from the step's inputs to τ, d̂ and the next observer state, then
  applies that map as one matrix product each step.

So a change to an equation here changes every backend, and `tests/test_equations.py`
checks that each line below is also a line of docs/equations.md §14.
"""

from __future__ import annotations

import math

import numpy as np

# The laws and observers the compiled step knows (`Controller.LAW`, the observer's kind).
PAPER, PD, CT = 0, 1, 2
NO_OBSERVER, PAPER_OBSERVER, NDOB = 0, 1, 2


# ------------------------------------------------------------------ the equations
def tracking_error(q_d, q):
    """E = q_d − q"""
    return q_d - q


def error_rate(v_d, v):
    """Ė = q̇_d − q̇"""
    return v_d - v


def paper_torque(Ma_d, Cv_d, G, E, dhat, kp):
    """τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + d̂"""
    return Ma_d + Cv_d + G + kp * E + dhat


def pd_plus_torque(Ma_d, Cv_d, G, E, Ed, dhat, kp, kd):
    """τ = M_n q̈_d + C_n q̇_d + G_n + K_p E + K_d Ė + d̂"""
    return Ma_d + Cv_d + G + kp * E + kd * Ed + dhat


def computed_torque_acceleration(a_d, E, Ed, kp, kd):
    """u = q̈_d + K_d Ė + K_p E"""
    return a_d + kd * Ed + kp * E


def computed_torque(Mu, Cv, G, dhat):
    """τ = M_n u + C_n q̇ + G_n + d̂"""
    return Mu + Cv + G + dhat


def disturbance_estimate(z, Mv, L):
    """d̂ = z − L M_n q̇"""
    return z - L * Mv


def paper_observer_rate(Ma_d, Cv_d, CTx, E, Ed, kp, kd, L):
    """ż = L (M_n q̈_d + C_n q̇_d + C_nᵀ x + K_p E + K_d Ė)"""
    return L * (Ma_d + Cv_d + CTx + kp * E + kd * Ed)


def ndob_rate(tau, CTv, G, dhat, L):
    """ż = L (τ + C_nᵀ q̇ − G_n − d̂)"""
    return L * (tau + CTv - G - dhat)


def euler(z, zdot, dt):
    """z⁺ = z + dt ż"""
    return z + dt * zdot


def saturate(tau, limit):
    """τ_sat = min(max(τ, −τ_max), τ_max)"""
    return np.minimum(np.maximum(tau, -limit), limit)


#: The equations above, in the order of docs/equations.md §14.
FUNCTIONS = (
    tracking_error, error_rate, paper_torque, pd_plus_torque, computed_torque_acceleration,
    computed_torque, disturbance_estimate, paper_observer_rate, ndob_rate, euler, saturate,
)  # fmt: skip


# ------------------------------------------------------------------ one step, composed
def law_torque(law, Mw, Cx, G, E, Ed, dhat, kp, kd):
    """τ of the law ``law`` (`PAPER`, `PD`, `CT`) with d̂ added, from the products
    ``Mw`` = M_n w and ``Cx`` = C_n x the law asks for (`law_vectors`)."""
    if law == CT:
        return computed_torque(Mw, Cx, G, dhat)
    if law == PAPER:
        return paper_torque(Mw, Cx, G, E, dhat, kp)
    return pd_plus_torque(Mw, Cx, G, E, Ed, dhat, kp, kd)


def observer_rate(obs, tau, Mw, Cx, CTy, G, E, Ed, dhat, kpo, kdo, L):
    """ż of the observer ``obs`` (`PAPER_OBSERVER`, `NDOB`; zero for `NO_OBSERVER`), with
    τ the torque applied and ``CTy`` = C_nᵀ y (`observer_vector`)."""
    if obs == NDOB:
        return ndob_rate(tau, CTy, G, dhat, L)
    if obs == PAPER_OBSERVER:
        return paper_observer_rate(Mw, Cx, CTy, E, Ed, kpo, kdo, L)
    return 0.0 * dhat


def law_vectors(law: int) -> tuple[str, str]:
    """What M_n and C_n multiply for ``law``: (w, x) = (q̈_d, q̇_d), or (u, q̇) for
    computed torque."""
    return ("u", "v") if law == CT else ("a_d", "v_d")


def observer_vector(obs: int, decouple: bool) -> str:
    """What C_nᵀ multiplies for ``obs``: q̇, or q̇_d for the paper's observer as printed
    (``decouple=False``: its Ṁ_n q̇_d = C_n q̇_d + C_nᵀ q̇_d)."""
    return "v_d" if obs == PAPER_OBSERVER and not decouple else "v"


# ------------------------------------------------------------------ the compiled step
# The rows of a step's table (`StepTable`), known to this module alone: q̈_d, the inputs
# of the numpy step's linear map, its outputs, then scratch. ``step_kernel`` writes the
# same rows, so both backends leave their results in the same places.
_A, _E, _ED, _MW, _CX, _G, _MV, _CTY, _Z, _F = range(10)
_N_IN = 9  # (q̈_d, then the map's inputs; F: the numpy step's K_E E + K_Ė Ė, above blocks)
_CHECK, _ZN, _TAU, _DHAT, _EO, _GN, _MA, _CV = range(_N_IN + 1, _N_IN + 9)
_U, _RAW, _ROWS = _CV + 1, _CV + 2, _CV + 3
#: Rows of a step's coefficients (`gain_table`).
_KP, _KD, _L, _KPO, _KDO, _LIM, _DT, _P_ROWS = range(8)
#: Entries of a step's flags (`flag_table`).
_F_LAW, _F_OBS, _F_Y_IS_VD, _F_LIMIT, _F_E_GIVEN, _F_SIZE = range(6)

#: ``step_kernel``'s verdicts.
OK, NOT_FINITE, BAD_SHAPE = 0, 1, 2

#: The largest |z| an observer state may reach [N·m]: a step whose next state would be
#: past it — inputs far outside any arm's range, such as 1e300 — is refused and the
#: state kept, rather than carried into every later step (its square stays finite).
STATE_BOUND = 1e150


class StepTable:
    """The vectors of one controller step as the rows of one array ``T`` (``T`` itself
    goes to `step_kernel`), by name.

    ``a`` (q̈_d, what computed torque's u reads), then the inputs of the map (what the
    last equations read): ``E``, ``Ed``, ``Mw``, ``Cx``, ``G``, ``Mv``, ``CTy``, ``z``;
    outputs: ``check`` (the numpy step's finiteness check), ``z_next``, ``tau``,
    ``dhat``, ``E_out``, then the nominal terms a simulator records (``G_n``, ``Ma``,
    ``Cv``: G_n, M_n a, C_n v); scratch: ``u``, ``raw`` (τ before saturation).
    ``inputs`` and ``outputs`` are the contiguous blocks the numpy step multiplies;
    ``record`` is [τ, d̂, E, G_n, M_n a, C_n v], one row of a run.
    """

    INPUTS = ("E", "Ed", "Mw", "Cx", "G", "Mv", "CTy", "z")
    OUTPUTS = ("check", "z_next", "tau", "dhat", "E_out", "G_n", "Ma", "Cv")

    def __init__(self, n: int) -> None:
        self.n = n
        self.T = np.zeros((_ROWS, n))
        rows = list(self.T)
        names = ("a", *self.INPUTS, "F", *self.OUTPUTS, "u", "raw")
        for name, row in zip(names, rows, strict=True):
            setattr(self, name, row)
        self.inputs = self.T[_E:_N_IN]
        self.inputs_F = self.T[_E : _F + 1]  # the inputs and F
        self.outputs = self.T[_CHECK:_GN]
        self.record = self.T[_TAU : _CV + 1].reshape(-1)
        self.EEd = self.T[_E : _ED + 1].reshape(-1)  # [E, Ė]
        self.aEEd = self.T[_A : _ED + 1].reshape(-1)  # [q̈_d, E, Ė]


def gain_table(n, kp, kd, L, kpo, kdo, limit, dt) -> np.ndarray:
    """A step's coefficients for `step_kernel`: per joint K_p, K_d, L, the observer's
    K_p,o and K_d,o, the torque limit (inf: none) and dt."""
    P = np.zeros((_P_ROWS, n))
    P[_KP], P[_KD], P[_L], P[_KPO], P[_KDO], P[_DT] = kp, kd, L, kpo, kdo, dt
    P[_LIM] = np.inf if limit is None else limit
    return P


def flag_table(law: int, obs: int, y_is_vd: bool, has_limit: bool, e_given: bool) -> np.ndarray:
    """A step's flags for `step_kernel` (read-only)."""
    F = np.zeros(_F_SIZE, dtype=np.int64)
    F[_F_LAW], F[_F_OBS], F[_F_Y_IS_VD] = law, obs, y_is_vd
    F[_F_LIMIT], F[_F_E_GIVEN] = has_limit, e_given
    F.flags.writeable = False
    return F


def step_kernel(q, v, q_d, v_d, a_d, M, C, G, T, P, F):  # pragma: no cover - compiled
    """One controller step after Pinocchio's M_n, C_n, G_n: E, Ė, the products, then
    per joint d̂, τ (saturated), ż and z⁺ by the equations above.

    Compiled by `dobc._jit` (its equations inlined). Returns `OK` (the table's outputs
    written, z committed), `NOT_FINITE` (an input or output is not finite, or the next
    z is past `STATE_BOUND`; z untouched) or `BAD_SHAPE` (nothing written).
    """
    n, nq = v.shape[0], q.shape[0]
    if (
        q_d.shape[0] != nq or v_d.shape[0] != n or a_d.shape[0] != n
        or M.shape[0] != n or M.shape[1] != n or C.shape[0] != n or C.shape[1] != n
        or G.shape[0] != n or T.shape[1] != n or P.shape[1] != n
    ):  # fmt: skip
        return BAD_SHAPE
    law, obs, has_limit = F[_F_LAW], F[_F_OBS], F[_F_LIMIT] != 0
    kp, kd, L, kpo, kdo, lim, dt = P[_KP], P[_KD], P[_L], P[_KPO], P[_KDO], P[_LIM], P[_DT]
    E, Ed, u, z = T[_E], T[_ED], T[_U], T[_Z]
    acc = 0.0  # every input enters this sum: it is finite only if they all are
    for i in range(nq):
        acc += q[i] + q_d[i]
    for i in range(n):
        if F[_F_E_GIVEN] == 0:  # (else the caller wrote q_d ⊖ q)
            E[i] = tracking_error(q_d[i], q[i])
        Ed[i] = error_rate(v_d[i], v[i])
        T[_A, i] = a_d[i]
        acc += v[i] + v_d[i] + a_d[i] + E[i]
        if law == CT:
            u[i] = computed_torque_acceleration(a_d[i], E[i], Ed[i], kp[i], kd[i])
    w = u if law == CT else T[_A]
    x = v if law == CT else v_d
    y = v_d if F[_F_Y_IS_VD] != 0 else v
    Mw, Cx, Mv, CTy = T[_MW], T[_CX], T[_MV], T[_CTY]
    for i in range(n):  # the four products, one pass over M_n and C_n
        mw = cx = mv = cty = 0.0
        for j in range(n):
            mw += M[i, j] * w[j]
            cx += C[i, j] * x[j]
            mv += M[i, j] * v[j]
            cty += C[j, i] * y[j]
        Mw[i], Cx[i], Mv[i], CTy[i] = mw, cx, mv, cty
    zmax = 0.0
    for i in range(n):
        dhat = disturbance_estimate(z[i], Mv[i], L[i]) if obs != NO_OBSERVER else 0.0
        raw = law_torque(law, Mw[i], Cx[i], G[i], E[i], Ed[i], dhat, kp[i], kd[i])
        tau = saturate(raw, lim[i]) if has_limit else raw
        zdot = observer_rate(
            obs, tau, Mw[i], Cx[i], CTy[i], G[i], E[i], Ed[i], dhat, kpo[i], kdo[i], L[i]
        )
        zn = euler(z[i], zdot, dt[i]) if obs != NO_OBSERVER else 0.0
        T[_RAW, i], T[_TAU, i], T[_DHAT, i], T[_ZN, i], T[_EO, i] = raw, tau, dhat, zn, E[i]
        T[_GN, i] = G[i]  # (the record's G_n; the numpy step leaves it to `complete`)
        acc += raw + zn + Mv[i] + CTy[i]
        zmax = max(zmax, abs(zn))
    if not math.isfinite(acc) or zmax > STATE_BOUND:
        return NOT_FINITE
    for i in range(n):
        z[i] = T[_ZN, i]
    return OK


def products_kernel(M, C, a, v, T):  # pragma: no cover - compiled
    """The record's nominal terms M_n a and C_n v into the table's rows ``Ma``, ``Cv``
    (`StepOutput.complete` of the compiled step; the lockstep record the same lines)."""
    n = v.shape[0]
    for i in range(n):
        ma = cv = 0.0
        for j in range(n):
            ma += M[i, j] * a[j]
            cv += C[i, j] * v[j]
        T[_MA, i], T[_CV, i] = ma, cv
    return OK


# ------------------------------------------------------------------ many steps in lockstep
# `dobc.simulate_many`: lane j of a batch is one run, its table Ts[j] the table its
# controller's own step would use, so each lane does what `step_kernel` does alone.
def lane_matrix(addresses, j, which, n):  # pragma: no cover - compiled code only
    """In compiled code (`dobc._jit` gives its implementation): the n × n column-major
    matrix (n = 1: the vector) at address ``addresses[j, which]`` — lane j's M_n, C_n or
    G_n where Pinocchio left them in the lane's ``Data``."""
    raise NotImplementedError("lane_matrix exists in compiled code only")


def lockstep_kernel(  # pragma: no cover - compiled
    k, ref, S, X, QD, VD, AD, MCG, Ts, Ps, Fs, status, v_check, flag
):
    """`step_kernel` on every lane at period ``k``: the state its controller sees X[j, 0],
    X[j, 1] (the plant's S[j, 0], S[j, 1], or what a sensing measured), the reference
    ``ref[j]``'s row k, M_n, C_n, G_n in the lane's Pinocchio ``Data`` (their addresses:
    ``MCG[j]``); the verdict of each in ``status``. Returns how many lanes the run's
    divergence test must look at — a step not `OK`, or Σ v² of the plant's v past
    ``v_check`` — their indices first in ``flag``."""
    n = S.shape[2]
    count = 0
    for j in range(S.shape[0]):
        r = ref[j]
        M, C = lane_matrix(MCG, j, 0, n), lane_matrix(MCG, j, 1, n)
        G = lane_matrix(MCG, j, 2, n)[:, 0]
        status[j] = step_kernel(
            X[j, 0], X[j, 1], QD[r, k], VD[r, k], AD[r, k], M, C, G, Ts[j], Ps[j], Fs[j]
        )
        vv = 0.0
        for i in range(n):
            vv += S[j, 1, i] * S[j, 1, i]
        if status[j] != OK or not vv <= v_check:
            flag[count] = j
            count += 1
    return count


def actuate_kernel(Ts, Fs, Ldt, limit, has_limit, status, TAU, SAT):  # pragma: no cover
    """What the drives of each lane whose step is `OK` apply: τ clipped at the plant's
    ``limit`` (as numpy's clip), the NDOB's state corrected for the clipped part as
    `Controller.applied` does (z += dt L (τ_applied − τ)) and τ set to it; ``SAT`` the
    joints the controller's or the plant's limit clipped; ``TAU`` the τ applied.
    (Here and below every element is indexed in full: a view per lane would cost a
    reference count each.)"""
    n = Ts.shape[2]
    for j in range(Ts.shape[0]):
        if status[j] != OK:
            continue
        clipped = False
        for i in range(n):
            SAT[j, i] = Fs[j, _F_LIMIT] != 0 and Ts[j, _TAU, i] != Ts[j, _RAW, i]
            c = Ts[j, _TAU, i]
            if has_limit:
                if c < -limit[i]:
                    c = -limit[i]
                elif c > limit[i]:
                    c = limit[i]
                if c != Ts[j, _TAU, i]:
                    clipped = True
                    SAT[j, i] = True
            TAU[j, i] = c
        if clipped:
            for i in range(n):
                if Fs[j, _F_OBS] == NDOB:
                    Ts[j, _Z, i] = Ts[j, _Z, i] + Ldt[j, i] * (TAU[j, i] - Ts[j, _TAU, i])
                Ts[j, _TAU, i] = TAU[j, i]
    return OK


def record_kernel(k, ids, S, A, MCG, Ts, QV, REC, sat, SAT):  # pragma: no cover - compiled
    """Row k of each lane's run: [q, v] into ``QV[ids[j], k]``, the step's record
    [τ, d̂, E, G_n, M_n a, C_n v] (a: the plant's acceleration ``A[j]``; M_n a and C_n v
    by `products_kernel`, as the step of a run alone) into ``REC[ids[j], k]``, and the
    saturated joints ``sat[j]`` into ``SAT[ids[j], k]`` (if ``SAT`` has a row a run)."""
    n = S.shape[2]
    for j in range(S.shape[0]):
        products_kernel(lane_matrix(MCG, j, 0, n), lane_matrix(MCG, j, 1, n), A[j], S[j, 1], Ts[j])
        r = ids[j]
        for i in range(n):
            QV[r, k, i] = S[j, 0, i]
            QV[r, k, n + i] = S[j, 1, i]
        for f in range(6):
            for i in range(n):
                REC[r, k, f * n + i] = Ts[j, _TAU + f, i]
        if SAT.shape[0] > r:
            for i in range(n):
                SAT[r, k, i] = sat[j, i]
    return OK


# ------------------------------------------------------------------ the numpy step's map
class Linear:
    """A symbolic vector: Σ_r c_r ∘ row_r over named rows, c_r per-joint coefficients.

    The equations above, called on `Linear` inputs and numpy gains, return the
    coefficients of their outputs: how the numpy step finds its one matrix product.
    Only what the equations use is defined: +, −, negation and products with numbers or
    coefficient vectors (numpy defers to these: ``__array_ufunc__ = None``).
    """

    __array_ufunc__ = None
    __slots__ = ("terms",)

    def __init__(self, terms: dict[str, np.ndarray | float] | str) -> None:
        self.terms = {terms: 1.0} if isinstance(terms, str) else terms

    def _combine(self, other: object, sign: float) -> Linear:
        if isinstance(other, int | float) and other == 0:
            return self
        if not isinstance(other, Linear):
            raise TypeError(f"a constant {other!r} in a linear equation")
        terms = dict(self.terms)
        for k, c in other.terms.items():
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

    def __mul__(self, k: object) -> Linear:
        if isinstance(k, Linear):
            raise TypeError("a product of two unknowns is not linear")
        return Linear({r: c * k for r, c in self.terms.items()})  # type: ignore[operator]

    __rmul__ = __mul__

    def coefficient(self, row: str, n: int) -> np.ndarray:
        """The coefficients of ``row`` as a vector of ``n`` (zeros if absent)."""
        return np.broadcast_to(np.asarray(self.terms.get(row, 0.0), dtype=float), (n,)).copy()


def linear_step(law, obs, kp, kd, L, kpo, kdo, dt) -> dict[str, Linear]:
    """τ (unsaturated), d̂, z⁺ and E as `Linear` maps of the rows of `StepTable.INPUTS`:
    the equations of `step_kernel`'s last loop, called on whole vectors."""
    r = {name: Linear(name) for name in StepTable.INPUTS}
    has_obs = obs != NO_OBSERVER
    dhat = disturbance_estimate(r["z"], r["Mv"], L) if has_obs else 0.0 * r["z"]
    tau = law_torque(law, r["Mw"], r["Cx"], r["G"], r["E"], r["Ed"], dhat, kp, kd)
    zdot = observer_rate(
        obs, tau, r["Mw"], r["Cx"], r["CTy"], r["G"], r["E"], r["Ed"], dhat, kpo, kdo, L
    )
    z_next = euler(r["z"], zdot, dt) if has_obs else 0.0 * r["z"]
    return {"z_next": z_next, "tau": tau, "dhat": dhat, "E_out": r["E"]}


def linear_acceleration(kp, kd) -> Linear:
    """Computed torque's u as a `Linear` map of the rows a, E, Ė."""
    return computed_torque_acceleration(Linear("a"), Linear("E"), Linear("Ed"), kp, kd)
