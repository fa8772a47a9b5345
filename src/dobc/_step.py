"""A controller's real-loop step, built once per controller: the fast one for the laws
and observers `dobc.equations` knows, the generic one for any other.

Both return a `Step`: the function ``step(q, v, q_d, v_d, a_d, dt, strict=True)`` that
`dobc.Controller.step` is, ``applied`` (the plant applied another τ), ``rearm`` (re-read
the gains at the next step), the observer state ``z`` and the `StepOutput` the
simulator reads.

The fast step evaluates M_n, C_n, G_n once on its own Pinocchio ``Data`` (read through
views taken once), then either

- **numba**: one call of the compiled `dobc.equations.step_kernel` on a `StepTable`; or
- **numpy**: E, Ė and the four products M_n w, C_n x, M_n q̇, C_nᵀ y into the table's
  input rows, then one matrix product for [check, z⁺, τ, d̂, E]. The matrix is not
  written by hand: it is what `dobc.equations.linear_step` — the same equations,
  called on symbolic vectors — gives for the controller's gains and dt, laid out as
  blocks of per-joint diagonals (up to `_BLOCKS_MAX_NV` joints; above, where the
  coefficients are numbers but for the gains' K_p E + K_d Ė, as one small product
  after that one). Its first output (the check) sums every input entry with a non-zero
  weight, so one finiteness test of the outputs covers every input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import _jit
from . import _validation as check
from . import equations as eq
from ._crba import _crba_in_data
from .errors import InvalidParameterError

if TYPE_CHECKING:
    from .controllers import Controller

#: Up to this nv, the numpy step's matrix is blocks of per-joint diagonals (its cost grows
#: as nv², cheapest while the call overhead dominates); above, the scalar form where the
#: gains allow it (`_scalar_map`).
_BLOCKS_MAX_NV = 10

#: What a bad input makes numpy or Pinocchio raise before the full check names it
#: (RuntimeWarning: when warnings are errors, e.g. under pytest, inf − inf in E).
_BAD_INPUT = (AttributeError, TypeError, ValueError, RuntimeError, IndexError, RuntimeWarning)


class StepOutput:
    """What a controller leaves after each `Controller.step`, for whoever records the run.

    The arrays are overwritten in place by the next step (copy them to keep them):

    - ``tau``: the τ the step returned (after `Controller.applied`: the τ applied);
    - ``dhat``: d̂ at the state the step measured, before the observer's update;
    - ``E``: q_d ⊖ q;
    - ``G``, ``Ma``, ``Cv``: after ``complete(q, v, a)``, the nominal terms G_n(q),
      M_n(q) a and C_n(q, v) v, whose sum a simulator subtracts from τ to record the
      disturbance d the run met (docs/equations.md §1);
    - ``record``: [τ, d̂, E, G, Ma, Cv] as one contiguous vector (6 nv), one row of a run;
    - ``saturated``: the joints the controller's own ``torque_limit`` clipped (None
      without a limit).
    """

    __slots__ = ("Cv", "E", "G", "Ma", "complete", "dhat", "record", "saturated", "tau")

    #: The fields of ``record``, in order.
    RECORD = ("tau", "dhat", "E", "G", "Ma", "Cv")

    def __init__(self, record: np.ndarray, n: int, saturated: np.ndarray | None) -> None:
        self.record = record
        for i, name in enumerate(self.RECORD):
            setattr(self, name, record[i * n : (i + 1) * n])
        self.saturated = saturated
        #: ``complete(q, v, a)`` writes ``G``, ``Ma``, ``Cv`` = G_n(q), M_n(q) a, C_n(q, v) v
        #: for the (q, v) the last step measured and the acceleration ``a`` the plant then
        #: had (the step's own function, set by whoever builds the step).
        self.complete: Callable[[np.ndarray, np.ndarray, np.ndarray], None]


class Step:
    """A built step (see the module's docstring); ``backend`` is ``"numba"``,
    ``"numpy"`` or ``"python"`` (the generic step)."""

    __slots__ = ("applied", "backend", "lane", "output", "program", "rearm", "step", "z")

    step: Callable[..., np.ndarray | None]
    applied: Callable[[np.ndarray], None]
    rearm: Callable[[], None]
    z: np.ndarray
    output: StepOutput
    backend: str
    #: ``lane(dt)`` → (T, P, F, dt L): the compiled step's table, coefficients for
    #: ``dt``, flags and the NDOB's correction factor, for a lockstep batch
    #: (`dobc.simulate_many`) to run the same `dobc.equations.step_kernel`; None for
    #: the numpy and generic steps.
    lane: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None
    #: ``program()`` → the lockstep kernels that run ``lane``'s table
    #: (`dobc.members.lanes.Program`, compiled at the first call; None if they cannot
    #: be: the runs then go one at a time); None where ``lane`` is.
    program: Callable[[], object] | None

    @property
    def fast(self) -> bool:
        """Whether this is the step of `dobc.equations` (not the generic one)."""
        return self.backend != "python"


def checked_input(ctrl: Controller, q, v, q_d, v_d, a_d) -> tuple[np.ndarray, ...]:
    return (
        check.vector(q, ctrl.nq, "q"),
        check.vector(v, ctrl.nv, "v"),
        check.vector(q_d, ctrl.nq, "q_d"),
        check.vector(v_d, ctrl.nv, "v_d"),
        check.vector(a_d, ctrl.nv, "a_d"),
    )


def finite_output(value: np.ndarray, what: str, who: str) -> np.ndarray:
    if not np.all(np.isfinite(value)):
        raise InvalidParameterError(
            f"{who}: {what} is not finite although every input is: the gains or inputs are so"
            f" large that it overflows float64 ({what} = {value})"
        )
    return value


def bounded_state(z: np.ndarray, who: str) -> None:
    """Refuse a next observer state past `dobc.equations.STATE_BOUND` (the step is
    refused before it is committed: the observer keeps its state)."""
    top = float(np.max(np.abs(z), initial=0.0))
    if top > eq.STATE_BOUND:
        raise InvalidParameterError(
            f"{who}: the next observer state would reach |z| = {top:.3g}, past"
            f" {eq.STATE_BOUND:.0e} (dobc.equations.STATE_BOUND): the step's inputs are far"
            " outside any arm's range; the step is refused and the observer keeps its state"
        )


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


# ------------------------------------------------------------------ the numpy map
def _numpy_map(lin: dict[str, eq.Linear], n: int) -> np.ndarray:
    """The matrix of the numpy step: outputs [check, z⁺, τ, d̂, E] from the inputs
    `dobc.equations.StepTable.INPUTS`, as blocks of diagonals ((4n + 1) × 8n; the check
    one entry, every input entry weighed by the sum of its column's magnitudes)."""
    names = ("z_next", "tau", "dhat", "E_out")
    rows = eq.StepTable.INPUTS
    B = np.zeros((1 + len(names) * n, len(rows) * n))
    for o, name in enumerate(names):
        for r, row in enumerate(rows):
            c = lin[name].coefficient(row, n)
            B[1 + o * n : 1 + (o + 1) * n, r * n : (r + 1) * n] = np.diag(c)
    weight = np.abs(B[1:]).sum(axis=0)
    weight[weight == 0.0] = 1.0
    B[0] = weight
    return B


def _scalar_map(lin: dict[str, eq.Linear], n: int) -> tuple[np.ndarray | None, np.ndarray] | None:
    """The same map as (K, S), outputs = S · [inputs; F] with F = K · [E; Ė], when every
    coefficient is one number for all joints but those of E and Ė, which are
    α (k_E, k_Ė) + (β, γ) for one pair of per-joint vectors (k_E, k_Ė) — the gains
    K_p, K_d — and numbers α, β, γ per output. None when they are not (per-joint observer
    gains, an observer built for other gains than its law's): then blocks."""
    names = ("z_next", "tau", "dhat", "E_out")
    rows = eq.StepTable.INPUTS

    def same(x: np.ndarray, y: np.ndarray) -> bool:
        return bool(np.allclose(x, y, rtol=4e-16, atol=0.0))

    S = np.zeros((1 + len(names), len(rows) + 1))
    S[0] = 1.0  # the check: every input row, and F
    base: tuple[np.ndarray, np.ndarray] | None = None
    for o, name in enumerate(names, start=1):
        for r, row in enumerate(rows):
            c = lin[name].coefficient(row, n)
            if row not in ("E", "Ed"):
                if not same(c, np.full(n, c[0])):
                    return None
                S[o, r] = c[0]
        cE, cEd = lin[name].coefficient("E", n), lin[name].coefficient("Ed", n)
        if same(cE, np.full(n, cE[0])) and same(cEd, np.full(n, cEd[0])):
            S[o, 0], S[o, 1] = cE[0], cEd[0]  # one number each (E_out: 1, 0)
            continue
        if base is None:
            base = (cE, cEd)
        stacked, b = np.concatenate((cE, cEd)), np.concatenate(base)
        j = int(np.argmax(np.abs(b)))
        alpha = stacked[j] / b[j]
        if not same(stacked, alpha * b):
            return None
        S[o, len(rows)] = alpha
    K = None if base is None else np.hstack((np.diag(base[0]), np.diag(base[1])))
    return K, S


# ------------------------------------------------------------------ the fast step
def fast_step(ctrl: Controller, law: int, obs: int) -> Step:
    """The step of `dobc.equations` for ``ctrl`` (law `PAPER`/`PD`/`CT`, observer kind)."""
    model = ctrl.robot.model
    data = model.createData()
    n, nq = ctrl.nv, ctrl.nq
    same_space = nq == n
    crba, coriolis = _crba_in_data(), pin.computeCoriolisMatrix
    gravity = pin.computeGeneralizedGravity
    difference = pin.difference
    M, C, G = data.M, data.C, data.g  # views of data's storage (see robot._crba_in_data)
    observer = ctrl.observer
    has_obs = obs != eq.NO_OBSERVER
    decouple = bool(getattr(observer, "decouple", True))
    y_is_vd = eq.observer_vector(obs, decouple) == "v_d"
    limit = ctrl.torque_limit
    t = eq.StepTable(n)
    T = t.T
    F = eq.flag_table(law, obs, y_is_vd, limit is not None, not same_space)
    # dt the coefficients are for, the compiled step's P, the gains, dt the numpy map is for
    cell: list = [None, None, None, None]
    saturated = np.zeros(n, dtype=bool) if limit is not None else None
    out = StepOutput(t.record, n, saturated)
    jit = _jit.kernel()  # the compiled step, or None (numpy)
    Ldt = np.zeros(n)
    delta = np.zeros(n)

    def coefficients(dt: float) -> None:
        """The gains (re-read: `Controller.reset` may follow a change), for ``dt``."""
        kp, kd = ctrl.kp, getattr(ctrl, "kd", np.zeros(n))  # type: ignore[attr-defined]
        L = observer.gain if has_obs else np.zeros(n)  # type: ignore[union-attr]
        if not math.isfinite(float(np.max(L, initial=0.0)) * dt):
            raise InvalidParameterError(
                f"dt = {dt!r} s times the observer gain {float(np.max(L))!r} overflows;"
                " dt is a control period [s]"
            )
        if obs == eq.PAPER_OBSERVER:
            kpo, kdo = observer.kp, observer.kd  # type: ignore[union-attr]
        else:
            kpo, kdo = np.zeros(n), np.zeros(n)
        Ldt[:] = L * dt
        cell[1] = eq.gain_table(n, kp, kd, L, kpo, kdo, limit, dt)
        cell[2] = (kp, kd, L, kpo, kdo, dt)
        cell[0] = dt
        if jit is None:
            numpy_map()

    def numpy_map() -> None:
        """The numpy step's map for the gains `coefficients` read (the compiled step's
        fallback too, on the same table: built the first time it is needed)."""
        kp, kd, L, kpo, kdo, dt = cell[2]
        nonlocal W_dot, U_dot, K_dot, S_dot
        lin = eq.linear_step(law, obs, kp, kd, L, kpo, kdo, dt)
        scalar = None if n <= _BLOCKS_MAX_NV else _scalar_map(lin, n)
        W_dot = _numpy_map(lin, n).dot if scalar is None else None
        if scalar is not None:
            K, S_mat = scalar
            K_dot, S_dot = (None if K is None else K.dot), S_mat.dot
        if law == eq.CT:  # u = [c_a | c_E | c_Ė] · [q̈_d, E, Ė]
            u = eq.linear_acceleration(kp, kd)
            U_dot = np.hstack([np.diag(u.coefficient(r, n)) for r in ("a", "E", "Ed")]).dot
        cell[3] = dt

    # bound methods looked up once (C_nᵀ y through the C-ordered view of C_n's storage)
    M_dot, C_dot, CT_dot = M.dot, C.dot, C.T.dot
    sub, add, mul, copyto = np.subtract, np.add, np.multiply, np.copyto
    minimum, maximum, not_equal = np.minimum, np.maximum, np.not_equal
    isfinite = math.isfinite
    z_bound2 = eq.STATE_BOUND**2
    law_ct = law == eq.CT
    sq, sv = (nq,), (n,)
    out_flat = t.outputs.reshape(-1)
    out_head = out_flat[n - 1 :]  # blocks: the check is the last entry of its row
    in_flat = t.inputs.reshape(-1)
    r_inputs_F, r_F, r_EEd = t.inputs_F, t.F, t.EEd
    out_dot = out_flat.dot
    who = type(ctrl).__name__
    # the map's product (blocks), or K_E E + K_Ė Ė and the scalars; computed torque's u
    W_dot = U_dot = K_dot = S_dot = None  # (set by `coefficients`)

    # the table's rows as locals (an attribute lookup each would cost ~0.3 µs a step)
    r_E, r_Ed, r_a, r_aEEd, r_u = t.E, t.Ed, t.a, t.aEEd, t.u
    r_Mw, r_Cx, r_G, r_Mv, r_CTy = t.Mw, t.Cx, t.G, t.Mv, t.CTy
    r_outputs, r_tau, r_z_next, r_raw, r_z = t.outputs, t.tau, t.z_next, t.raw, t.z
    r_G_n, r_Ma, r_Cv = t.G_n, t.Ma, t.Cv

    def step(q, v, q_d, v_d, a_d, dt, strict=True, _checked=False):
        if dt != cell[0]:
            coefficients(check.positive_scalar(dt, "dt"))
        if cell[3] != cell[0]:  # (the compiled step's fallback, the first time)
            numpy_map()
        try:
            # the shapes numpy would broadcast without complaint (the others reach a
            # Pinocchio call or a matrix product, which refuse them)
            if q_d.shape != sq or (law_ct and (v_d.shape != sv or a_d.shape != sv)):
                raise ValueError("shape")
            crba(model, data, q)
            coriolis(model, data, q, v)
            gravity(model, data, q)
            if same_space:
                sub(q_d, q, r_E)  # E = q_d − q
            else:
                copyto(r_E, difference(model, q, q_d))  # E = q_d ⊖ q
            sub(v_d, v, r_Ed)  # Ė = q̇_d − q̇
            if law_ct:  # u = q̈_d + K_d Ė + K_p E, then M_n u, C_n q̇
                copyto(r_a, a_d)
                U_dot(r_aEEd, r_u)
                M_dot(r_u, r_Mw)
                C_dot(v, r_Cx)
            else:  # M_n q̈_d, C_n q̇_d
                M_dot(a_d, r_Mw)
                C_dot(v_d, r_Cx)
            copyto(r_G, G)
            if has_obs:
                M_dot(v, r_Mv)
                CT_dot(v_d if y_is_vd else v, r_CTy)
            # [check, z⁺, τ, d̂, E] = (the equations' map) · inputs
            if W_dot is not None:
                W_dot(in_flat, out_head)
            else:  # S · [inputs; K_E E + K_Ė Ė]
                if K_dot is not None:
                    K_dot(r_EEd, r_F)
                S_dot(r_inputs_F, r_outputs)
            # one number for every output and the check: its sum of squares is finite and
            # at most STATE_BOUND² only if every output is (z⁺ within the bound that keeps
            # later steps sound); a NaN compares False; past the bound with finite
            # values: a false alarm, which the slow path below clears
            ok = out_dot(out_flat) <= z_bound2
            if _checked and ok:  # the slow path: look at every output
                ok = bool(np.isfinite(r_outputs).all())
            if not same_space and ok:  # q ⊖ q_d can be finite for an infinite (cos, sin)
                ok = isfinite(q.dot(q) + q_d.dot(q_d))
        except _BAD_INPUT:
            if _checked:
                raise
            if strict:  # a DOBCError naming the argument, or arrays of the right kind
                q, v, q_d, v_d, a_d = checked_input(ctrl, q, v, q_d, v_d, a_d)
            with np.errstate(all="ignore"):  # (non-strict: inf − inf in a diverged run)
                return step(q, v, q_d, v_d, a_d, dt, strict, True)
        if not ok and strict:
            checked_input(ctrl, q, v, q_d, v_d, a_d)  # names a non-finite input
            if not np.all(np.isfinite(r_tau)):
                finite_output(r_tau, "τ", who)
            finite_output(r_z_next, "the next observer state", who)
            bounded_state(r_z_next, who)
            ok = True  # a false alarm: squares of large finite values
        if limit is not None:
            copyto(r_raw, r_tau)
            minimum(r_tau, limit, out=r_tau)  # τ_sat = min(max(τ, −τ_max), τ_max)
            maximum(r_tau, -limit, out=r_tau)
            not_equal(r_tau, r_raw, out=saturated)
            if obs == eq.NDOB:  # ż is linear in τ: z⁺ += dt L (τ_sat − τ)
                sub(r_tau, r_raw, delta)
                mul(Ldt, delta, delta)
                add(r_z_next, delta, r_z_next)
        copyto(r_z, r_z_next)
        return tau_ro if ok else None  # (None: non-strict, something is not finite)

    def step_jit(q, v, q_d, v_d, a_d, dt, strict=True, _checked=False):
        # `step` with the arithmetic after Pinocchio one compiled call; anything it does
        # not take or judge finite goes to `step`, which names it
        if dt != cell[0]:
            coefficients(check.positive_scalar(dt, "dt"))
        try:
            crba(model, data, q)
            coriolis(model, data, q, v)
            gravity(model, data, q)
            if not same_space:
                copyto(r_E, difference(model, q, q_d))
            status = jit(q, v, q_d, v_d, a_d, M, C, G, T, cell[1], F)
        except _BAD_INPUT:  # (a list, integers, a 2-D array: no compiled signature)
            status = eq.BAD_SHAPE
        if status == eq.BAD_SHAPE and strict and not _checked:
            # numbers of another kind (lists, integers) as float64 arrays, then the same
            # compiled arithmetic; a DOBCError naming the argument if they are not numbers
            q, v, q_d, v_d, a_d = checked_input(ctrl, q, v, q_d, v_d, a_d)
            return step_jit(q, v, q_d, v_d, a_d, dt, strict, True)
        if status:  # (the numpy step leaves G_n to `complete`: write it here)
            tau_or_none = step(q, v, q_d, v_d, a_d, dt, strict, _checked)
            copyto(r_G_n, G)
            return tau_or_none
        if limit is not None:
            not_equal(r_tau, r_raw, out=saturated)
        return tau_ro

    def applied(tau_applied: np.ndarray) -> None:
        if obs == eq.NDOB:  # ż is linear in τ: z⁺ += dt L (τ_applied − τ)
            sub(tau_applied, r_tau, delta)
            mul(Ldt, delta, delta)
            add(r_z, delta, r_z)
        copyto(r_tau, tau_applied)

    def rearm() -> None:  # (reset) gains re-read at the next step, the table cleared
        cell[0] = cell[3] = None
        T[:] = 0.0

    def complete(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        copyto(r_G_n, G)  # this step's G_n, M_n, C_n
        M_dot(a, r_Ma)
        C_dot(v, r_Cv)

    def complete_jit(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        # (G_n: written by the compiled step) this step's M_n a, C_n v, by the lines a
        # lockstep batch runs
        products(M, C, a, v, T)

    def lane(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if dt != cell[0]:
            coefficients(check.positive_scalar(dt, "dt"))
        return T, cell[1], F, Ldt

    tau_ro = _read_only(t.tau)
    products = _jit.products() if jit is not None else None
    out.complete = complete_jit if products is not None else complete
    s = Step()
    s.step = step_jit if jit is not None else step
    s.applied, s.rearm, s.output = applied, rearm, out
    s.backend = "numba" if jit is not None else "numpy"
    s.lane = lane if products is not None else None
    if products is not None:
        from .members.lanes import builtin_program

        s.program = builtin_program
    else:
        s.program = None
    s.z = t.z if has_obs else np.zeros(0)
    return s


# ------------------------------------------------------------------ the generic step
def generic_step(ctrl: Controller) -> Step:
    """The step from `Controller.law` and the observer's methods (any subclass, any
    `dobc.observers.Observer`), on the controller's `dobc._dynamics.NominalDynamics`."""
    n = ctrl.nv
    record = np.zeros(len(StepOutput.RECORD) * n)
    limit = ctrl.torque_limit
    saturated = np.zeros(n, dtype=bool) if limit is not None else None
    out = StepOutput(record, n, saturated)
    tau_ro = _read_only(out.tau)
    z = np.zeros(ctrl.state_size)
    last: list = [None]  # (q, v, q_d, v_d, a_d, x before the step, dt)
    model = ctrl.robot.model
    who = type(ctrl).__name__

    def step(q, v, q_d, v_d, a_d, dt, strict=True):
        if strict:
            q, v, q_d, v_d, a_d = checked_input(ctrl, q, v, q_d, v_d, a_d)
            dt = check.positive_scalar(dt, "dt")
        raw = ctrl._torque_raw(q, v, q_d, v_d, a_d, z)
        out.tau[:] = raw
        if limit is not None:
            np.clip(out.tau, -limit, limit, out=out.tau)
            np.not_equal(out.tau, raw, out=saturated)
        finite = bool(np.all(np.isfinite(out.tau)))
        if strict and not finite:
            finite_output(out.tau, "τ", who)
        out.dhat[:] = ctrl._estimate(q, v, z)
        out.E[:] = pin.difference(model, q, q_d)
        x = z.copy()
        last[0] = (q, v, q_d, v_d, a_d, x, dt)
        if z.size:
            z[:] = x + dt * ctrl._state_derivative(q, v, q_d, v_d, a_d, x, out.tau)
        return tau_ro if finite else None

    def applied(tau_applied: np.ndarray) -> None:
        if z.size and last[0] is not None:
            q, v, q_d, v_d, a_d, x, dt = last[0]
            z[:] = x + dt * ctrl._state_derivative(q, v, q_d, v_d, a_d, x, tau_applied)
        out.tau[:] = tau_applied

    def complete(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        dyn = ctrl._dyn.update(q, v)  # the step's M_n, C_n, G_n
        out.G[:] = dyn.G
        out.Ma[:] = dyn.M @ a
        out.Cv[:] = dyn.C @ v

    out.complete = complete
    s = Step()
    s.step, s.applied, s.rearm, s.output = step, applied, (lambda: None), out
    s.backend = "python"
    s.lane = s.program = None
    s.z = z
    return s


# ------------------------------------------------------------------ which step
def build(ctrl: Controller) -> Step:
    """The member step of the pair ``ctrl`` runs (`dobc.controllers.member_pair`), or
    the generic step of a law or observer of its own."""
    from .controllers import member_pair

    if member_pair(ctrl) is None:
        return generic_step(ctrl)
    from .members.compile import member_step

    return member_step(ctrl)


def same_kind(ctrl: Controller, step: Step) -> bool:
    """Whether ``step`` is still the kind of step ``ctrl`` takes (a reset re-arms it)."""
    from .controllers import member_pair

    return (member_pair(ctrl) is not None) == step.fast
