"""A member pair's step on every lane of a lockstep batch (`dobc.simulate_many`).

A batch's lanes all run one pair, each on its own table (the rows of `compile.Layout`)
and coefficients. Per period, as `dobc.equations`' lockstep kernels do for the built-ins:

- ``lockstep``: the pair's compiled step on every lane at the state its controller sees,
  M_n, C_n, G_n read where Pinocchio left them in the lane's ``Data``; the lanes the
  divergence test must look at listed first in ``flag``;
- ``actuate``: the plant's clip, and where it clipped, the observer's rate evaluated
  again at the applied τ from the states before the step (`Controller.applied` of the
  run alone: the same lines);
- ``record``: the run's row (q, v, [τ, d̂, E, G_n, M_n a, C_n v]).

`program` gives the three, compiled for the pair once a process.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..equations import OK, lane_matrix
from .compile import Layout, _joint_expr, compiled_kernel
from .law import Law, ObserverLaw


class Program:
    """The lockstep kernels of one pair, and where its table keeps what the batch reads."""

    def __init__(self, lay: Layout, lockstep, actuate, record) -> None:
        self.lay = lay
        self.lockstep, self._actuate, self._record = lockstep, actuate, record
        r = lay.rows
        self.z0, self.k, self.rec0 = (r["z0"] if lay.k else 0), lay.k, r["tau"]

    def actuate(self, Ts, Ps, Fs, Ldt, MCG, limit, has_limit, status, TAU, SAT) -> int:
        return self._actuate(Ts, Ps, Fs, MCG, limit, has_limit, status, TAU, SAT)

    def record(self, k, ids, S, A, MCG, Ts, QV, REC, sat, SAT) -> int:
        return self._record(k, ids, S, A, MCG, Ts, QV, REC, sat, SAT, self.rec0)

    def state(self, Ts: np.ndarray, j: int) -> np.ndarray:
        """Lane j's observer states, state-major (as `Controller.state`)."""
        return Ts[j, self.z0 : self.z0 + self.k].reshape(-1)


def _actuate_source(law: type[Law], obs: type[ObserverLaw] | None) -> str:
    """The pair's ``actuate`` (see the module's docstring), as Python source."""
    lay = Layout(law, obs)
    r = lay.rows
    lines = [
        "def actuate(Ts, Ps, Fs, MCG, limit, has_limit, status, TAU, SAT):",
        "    n = Ts.shape[2]",
        "    for j in range(Ts.shape[0]):",
        f"        if status[j] != {OK}:",
        "            continue",
        "        clipped = False",
        "        for i in range(n):",
        f"            SAT[j, i] = Fs[j, 0] != 0 and Ts[j, {r['tau']}, i] != Ts[j, {r['raw']}, i]",
        f"            c = Ts[j, {r['tau']}, i]",
        "            if has_limit:",
        "                if c < -limit[i]:",
        "                    c = -limit[i]",
        "                elif c > limit[i]:",
        "                    c = limit[i]",
        f"                if c != Ts[j, {r['tau']}, i]:",
        "                    clipped = True",
        "                    SAT[j, i] = True",
        "            TAU[j, i] = c",
        "        if clipped:",
    ]
    if obs is not None:
        spec = obs.spec()["rate"]
        # the rate's arguments from the lane's table (the states before the step, the
        # kept inputs, G_n from the record) and M_n's diagonal from the lane's Data
        exprs = []
        for a in spec[1]:
            if a == "tau":
                exprs.append("TAU[j, i]")
            elif a in ("z", *(f"z{s}" for s in range(lay.k))):
                s = 0 if a == "z" else int(a[1:])
                exprs.append(f"Ts[j, {r[f'zp{s}']}, i]")
            elif a in lay.kept:
                exprs.append(f"Ts[j, {r['in_' + a]}, i]")
            elif a == "G":
                exprs.append(f"Ts[j, {r['G_n']}, i]")
            elif a == "m":
                exprs.append("M[i, i]")
            elif a == "dhat":
                exprs.append(f"Ts[j, {r['dhat']}, i]")
            else:
                e = _joint_expr(a, lay, lay.obs_gains)
                exprs.append(e.replace("T[", "Ts[j, ").replace("P[", "Ps[j, "))
        lines += [
            "            M = lane_matrix(MCG, j, 0, n)",
            "            for i in range(n):",
            f"                rates = obs_rate({', '.join(exprs)})",
        ]
        for s in range(lay.k):
            rate = "rates" if lay.k == 1 else f"rates[{s}]"
            lines.append(
                f"                Ts[j, {r[f'z{s}']}, i] = Ts[j, {r[f'zp{s}']}, i]"
                f" + Ps[j, {lay.p_dt}, i] * {rate}"
            )
    lines += [
        "            for i in range(n):",
        f"                Ts[j, {r['tau']}, i] = TAU[j, i]",
        f"    return {OK}",
        "",
    ]
    return "\n".join(lines)


def _record(k, ids, S, A, MCG, Ts, QV, REC, sat, SAT, rec0):  # pragma: no cover - compiled
    """Row k of each lane's run: [q, v], then [τ, d̂, E, G_n, M_n a, C_n v] from the
    table's record rows (M_n a and C_n v computed into them first, as the run alone's
    ``complete``), and the saturated joints."""
    n = S.shape[2]
    for j in range(S.shape[0]):
        M, C = lane_matrix(MCG, j, 0, n), lane_matrix(MCG, j, 1, n)
        for i in range(n):
            ma = cv = 0.0
            for jj in range(n):
                ma += M[i, jj] * A[j, jj]
                cv += C[i, jj] * S[j, 1, jj]
            Ts[j, rec0 + 4, i], Ts[j, rec0 + 5, i] = ma, cv
        r = ids[j]
        for i in range(n):
            QV[r, k, i] = S[j, 0, i]
            QV[r, k, n + i] = S[j, 1, i]
        for f in range(6):
            for i in range(n):
                REC[r, k, f * n + i] = Ts[j, rec0 + f, i]
        if SAT.shape[0] > r:
            for i in range(n):
                SAT[r, k, i] = sat[j, i]
    return 0


def _make_lockstep(kernel: Callable[..., int]) -> Callable[..., int]:
    def lockstep(k, ref, S, X, QD, VD, AD, MCG, Ts, Ps, Fs, status, v_check, flag):
        n = S.shape[2]
        count = 0
        for j in range(S.shape[0]):
            r = ref[j]
            M, C = lane_matrix(MCG, j, 0, n), lane_matrix(MCG, j, 1, n)
            G = lane_matrix(MCG, j, 2, n)[:, 0]
            status[j] = kernel(
                X[j, 0], X[j, 1], QD[r, k], VD[r, k], AD[r, k], M, C, G, Ts[j], Ps[j], Fs[j]
            )
            vv = 0.0
            for i in range(n):
                vv += S[j, 1, i] * S[j, 1, i]
            if status[j] != OK or not vv <= v_check:
                flag[count] = j
                count += 1
        return count

    return lockstep


class _Builtin:
    """The lockstep kernels of `dobc.equations` (the built-in laws and observers), with
    `Program`'s interface."""

    def __init__(self) -> None:
        from .. import _jit

        k = _jit.lanes()
        assert k is not None
        self.lockstep, self._actuate, self.record = k["lockstep"], k["actuate"], k["record"]

    def actuate(self, Ts, Ps, Fs, Ldt, MCG, limit, has_limit, status, TAU, SAT) -> int:
        return self._actuate(Ts, Fs, Ldt, limit, has_limit, status, TAU, SAT)

    def state(self, Ts: np.ndarray, j: int) -> np.ndarray:
        from .. import equations

        return Ts[j, equations._Z]


_builtin: list[_Builtin] = []


def builtin_program() -> _Builtin:
    """The built-ins' `Program` (one a process)."""
    if not _builtin:
        _builtin.append(_Builtin())
    return _builtin[0]


_programs: dict[tuple[type, type | None], Program | None] = {}


def program(law: type[Law], obs: type[ObserverLaw] | None) -> Program | None:
    """The pair's lockstep kernels, compiled (None without numba, or where its step
    could not be compiled: its runs then go one at a time)."""
    key = (law, obs)
    if key in _programs:
        return _programs[key]
    if compiled_kernel(law, obs) is None:
        _programs[key] = None
        return None
    import numba
    from numba import types

    from .. import _jit

    _jit._lane_matrix_overload()
    kernel = compiled_kernel(law, obs)
    f8, i8 = types.float64, types.int64
    vec = types.Array(f8, 1, "A", readonly=True)
    lanes2, lanes3 = types.Array(f8, 2, "C"), types.Array(f8, 3, "C")
    ints = types.Array(i8, 1, "C")
    iflags = types.Array(i8, 2, "C", readonly=True)
    addresses = types.Array(types.intp, 2, "C", readonly=True)
    lanes3_ro = types.Array(f8, 3, "C", readonly=True)
    lock_sig = i8(i8, ints, lanes3, lanes3, lanes3, lanes3, lanes3, addresses, lanes3,
                  lanes3_ro, iflags, ints, f8, ints)  # fmt: skip
    namespace: dict[str, Any] = {"lane_matrix": lane_matrix, "math": math}
    lockstep = numba.njit(lock_sig, nogil=True, error_model="numpy")(_make_lockstep(kernel))
    if obs is not None:
        namespace["obs_rate"] = numba.njit(nogil=True, error_model="numpy")(obs.spec()["rate"][0])
    src = _actuate_source(law, obs)
    exec(compile(src, f"<dobc lockstep actuate of {law.__name__}+{obs}>", "exec"), namespace)
    sat = types.Array(types.boolean, 2, "C")
    act_sig = i8(lanes3, lanes3_ro, iflags, addresses, vec, types.boolean, ints, lanes2, sat)
    actuate = numba.njit(act_sig, nogil=True, error_model="numpy")(namespace["actuate"])
    sat3 = types.Array(types.boolean, 3, "C")
    rec_sig = i8(i8, ints, lanes3, lanes2, addresses, lanes3, lanes3, lanes3, sat, sat3, i8)
    record = _record_compiled(rec_sig)
    prog = Program(Layout(law, obs), lockstep, actuate, record)
    _programs[key] = prog
    return prog


_record_cache: list = []


def _record_compiled(sig):
    if not _record_cache:
        import numba

        _record_cache.append(numba.njit(sig, nogil=True, error_model="numpy")(_record))
    return _record_cache[0]
