"""A member pair's step on every lane of a lockstep batch (`dobc.simulate_many`).

A batch's lanes all run one pair, each on its own table (the rows of `compile.Layout`)
and coefficients. Per period:

- ``lockstep``: the pair's compiled step on every lane at the state its controller sees,
  M_n, C_n, G_n read where Pinocchio left them in the lane's ``Data``; the lanes the
  divergence test must look at listed first in ``flag``;
- ``actuate``: the plant's clip, and where it clipped, the observer's rate evaluated
  again at the applied τ from the states before the step (`Controller.applied` of the
  run alone: the same lines);
- ``record``: the run's row (q, v, [τ, d̂, E, G_n, M_n a, C_n v]).

`program` gives the three, compiled for the pair once a process — loaded from the
cache on disk after the first time (`dobc.members._kernel_cache`: each is generated
source, which that module writes into a file numba can cache beside).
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

    def actuate(self, Ts, Ps, Fs, MCG, limit, has_limit, status, TAU, SAT) -> int:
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


def _lockstep_source() -> str:
    """The pair's ``lockstep`` (see the module's docstring), as Python source: ``kernel``
    is the pair's compiled step."""
    return f"""def lockstep(k, ref, S, X, QD, VD, AD, MCG, Ts, Ps, Fs, status, v_check, flag):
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
        if status[j] != {OK} or not vv <= v_check:
            flag[count] = j
            count += 1
    return count
"""


_programs: dict[tuple[type, type | None], Program | None] = {}


def _who(law: type[Law], obs: type[ObserverLaw] | None) -> str:
    return law.__name__ + (f" with {obs.__name__}" if obs is not None else "")


def _program_text(law: type[Law], obs: type[ObserverLaw] | None, kernel: Any) -> str | None:
    """The module file of the pair's ``lockstep`` and ``actuate`` for
    `dobc.members._kernel_cache`, or None where they cannot be cached (its step is not:
    a member not importable by path, or a directory not writable)."""
    from . import _kernel_cache as kc

    step = getattr(getattr(kernel, "py_func", None), "__module__", None)
    if not isinstance(step, str) or not step.startswith(kc.PREFIX):
        return None
    lines = [*kc.header(f"The lockstep kernels of {_who(law, obs)}"), "import math", ""]
    lines += ["import numba", "", "from dobc.equations import lane_matrix"]
    lines += ["from dobc.members._kernel_cache import loaded, member, signature", ""]
    lines += [f"kernel = loaded({step!r}).kernel"]
    if obs is not None:
        path = kc.import_path(obs.spec()["rate"][0])
        if path is None:
            return None
        lines += [f"obs_rate = member({path[0]!r}, {path[1]!r})"]
    lines += ["", "", _lockstep_source(), "", _actuate_source(law, obs), ""]
    lines += [f'lockstep = numba.njit(signature("lockstep"), {kc.CACHED})(lockstep)']
    lines += [f'actuate = numba.njit(signature("actuate"), {kc.CACHED})(actuate)']
    return "\n".join(lines) + "\n"


def program(law: type[Law], obs: type[ObserverLaw] | None) -> Program | None:
    """The pair's lockstep kernels, compiled (None without numba, or where its step
    could not be compiled: its runs then go one at a time). Loaded from the cache on
    disk after the first time (`dobc.members._kernel_cache`), as its step is."""
    key = (law, obs)
    if key in _programs:
        return _programs[key]
    kernel = compiled_kernel(law, obs)
    if kernel is None:
        _programs[key] = None
        return None
    import numba

    from .. import _jit
    from . import _kernel_cache as kc

    _jit._lane_matrix_overload()  # (before anything is compiled or loaded)
    rate = [obs.spec()["rate"][0]] if obs is not None else []
    text = _program_text(law, obs, kernel)
    deps = [kc.code(_jit._lane_matrix_overload), *rate]
    module = kc.load("lanes", text, deps, ("lockstep", "actuate")) if text else None
    if module is not None:
        lockstep, actuate = module.lockstep, module.actuate
    else:  # (not cacheable here: compiled for this process alone)
        namespace: dict[str, Any] = {"lane_matrix": lane_matrix, "math": math, "kernel": kernel}
        if obs is not None:
            namespace["obs_rate"] = kc.njitted(rate[0])
        where = f"<dobc lockstep of {law.__name__}+{obs}>"
        exec(compile(_lockstep_source(), where, "exec"), namespace)
        exec(compile(_actuate_source(law, obs), where, "exec"), namespace)
        opts: dict[str, Any] = {"nogil": True, "error_model": "numpy"}
        lockstep = numba.njit(kc.signature("lockstep"), **opts)(namespace["lockstep"])
        actuate = numba.njit(kc.signature("actuate"), **opts)(namespace["actuate"])
    prog = Program(Layout(law, obs), lockstep, actuate, _record_compiled())
    _programs[key] = prog
    return prog


_record_cache: list = []


def _record_compiled() -> Callable[..., int]:
    """`_record` compiled (one for every pair; cached on disk as the pairs' kernels)."""
    if not _record_cache:
        import inspect

        import numba

        from .. import _jit
        from . import _kernel_cache as kc

        _jit._lane_matrix_overload()
        module = None
        try:
            source = inspect.getsource(_record)
        except (OSError, TypeError):  # (no source file: compiled in memory)
            source = None
        if source is not None:
            lines = [*kc.header("The record of member pairs' lockstep runs"), "import numba", ""]
            lines += ["from dobc.equations import lane_matrix"]
            lines += ["from dobc.members._kernel_cache import signature", "", "", source, ""]
            lines += [f'record = numba.njit(signature("record"), {kc.CACHED})(_record)']
            text = "\n".join(lines) + "\n"
            module = kc.load("record", text, (kc.code(_jit._lane_matrix_overload),), ("record",))
        if module is not None:
            record = module.record
        else:
            opts = {"nogil": True, "error_model": "numpy"}
            record = numba.njit(kc.signature("record"), **opts)(_record)
        _record_cache.append(record)
    return _record_cache[0]


def _products(M, C, a, v, Ma, Cv):  # pragma: no cover - compiled
    """``Ma``, ``Cv`` = M_n a, C_n v by the lines `_record` computes them (a run alone's
    record, so that it equals the same run's in lockstep bit for bit)."""
    n = v.shape[0]
    for i in range(n):
        ma = cv = 0.0
        for jj in range(n):
            ma += M[i, jj] * a[jj]
            cv += C[i, jj] * v[jj]
        Ma[i], Cv[i] = ma, cv
    return 0


_products_cache: list = []


def products() -> Callable[..., int]:
    """`_products` compiled (numba's cache beside this file, or its user-wide one)."""
    if not _products_cache:
        import numba
        from numba import types

        f8 = types.float64
        vec, row = types.Array(f8, 1, "A", readonly=True), types.Array(f8, 1, "C")
        mat = types.Array(f8, 2, "A", readonly=True)
        sig = types.int64(mat, mat, vec, vec, row, row)
        _products_cache.append(
            numba.njit(sig, cache=True, nogil=True, error_model="numpy")(_products)
        )
    return _products_cache[0]
