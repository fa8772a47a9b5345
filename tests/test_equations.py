"""`dobc.equations`: the one statement of the laws and observers, and what is built on it.

Oracles: docs/equations.md §14 (each equation's line), the equations evaluated directly
on vectors (against the symbolic map the numpy step applies), and a law written here as a
plain-numpy subclass (against the built-in law, over whole runs).
"""

from __future__ import annotations

import inspect
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import dobc
from dobc import equations as eq
from dobc.bench import NumpyPDPlus
from dobc.controllers import Controller, PDPlusController
from dobc.gains import DOBCStabilityWarning, joint_space_gains
from dobc.observers import TorqueNDOB
from dobc.plant import Plant
from dobc.scenarios import default_friction

DOCS = Path(__file__).resolve().parents[1] / "docs" / "equations.md"


def _section_14() -> str:
    text = DOCS.read_text(encoding="utf-8")
    return text[text.index("## 14.") :]


def test_each_equation_is_a_line_of_the_docs_in_order():
    lines = [ln.strip() for ln in _section_14().splitlines() if ln.startswith("    ")]
    stated = [inspect.getdoc(f).strip() for f in eq.FUNCTIONS]
    assert stated == lines[: len(stated)]


def test_each_equation_reads_as_its_line():
    """The code of each equation is its docstring's right-hand side, term for term (up to
    names): the symbols of the line, mapped to the argument names, appear in the return
    expression, and nothing else does."""
    symbols = {
        "M_n q̈_d": "Ma_d", "C_n q̇_d": "Cv_d", "G_n": "G", "K_p E": "kp * E",
        "K_d Ė": "kd * Ed", "d̂": "dhat", "M_n u": "Mu", "C_n q̇": "Cv", "q̈_d": "a_d",
        "L M_n q̇": "L * Mv", "C_nᵀ x": "CTx", "C_nᵀ q̇": "CTv", "dt ż": "dt * zdot",
        "τ": "tau", "z": "z",
    }  # fmt: skip
    for f in eq.FUNCTIONS[2:9]:
        line = inspect.getdoc(f)
        body = inspect.getsource(f).split("return", 1)[1].strip()
        rhs = line.split("=", 1)[1]
        for sym, code in sorted(symbols.items(), key=lambda kv: -len(kv[0])):
            if sym in rhs:
                assert code in body, (f.__name__, sym, code, body)
                rhs = rhs.replace(sym, "")
        assert not re.sub(r"[\s+−()L]", "", rhs), (f.__name__, rhs)


def test_the_equations_give_the_same_numbers_on_floats_and_on_vectors():
    rng = np.random.default_rng(0)
    for f in eq.FUNCTIONS:
        n_args = len(inspect.signature(f).parameters)
        vectors = [rng.normal(size=5) for _ in range(n_args)]
        if f is eq.saturate:
            vectors[1] = np.abs(vectors[1])
        whole = f(*vectors)
        for j in range(5):
            assert f(*(float(x[j]) for x in vectors)) == pytest.approx(whole[j], abs=1e-15)


@pytest.mark.parametrize("law", [eq.PAPER, eq.PD, eq.CT])
@pytest.mark.parametrize("obs", [eq.NO_OBSERVER, eq.PAPER_OBSERVER, eq.NDOB])
def test_the_numpy_steps_map_is_the_equations(law, obs):
    """`linear_step` (what the numpy step multiplies by) gives, on random rows, what the
    equations give called directly on them."""
    if law == eq.CT and obs == eq.PAPER_OBSERVER:
        pytest.skip("the paper's observer is refused beside computed torque")
    rng = np.random.default_rng(law * 3 + obs)
    n = 6
    kp, kd, L, kpo, kdo = (rng.uniform(1, 50, n) for _ in range(5))
    dt = 1e-3
    rows = {name: rng.normal(size=n) for name in eq.StepTable.INPUTS}
    lin = eq.linear_step(law, obs, kp, kd, L, kpo, kdo, dt)
    r = rows
    dhat = eq.disturbance_estimate(r["z"], r["Mv"], L) if obs else 0.0 * r["z"]
    tau = eq.law_torque(law, r["Mw"], r["Cx"], r["G"], r["E"], r["Ed"], dhat, kp, kd)
    zdot = eq.observer_rate(
        obs, tau, r["Mw"], r["Cx"], r["CTy"], r["G"], r["E"], r["Ed"], dhat, kpo, kdo, L
    )
    direct = {"tau": tau, "dhat": dhat, "z_next": eq.euler(r["z"], zdot, dt) if obs else 0 * tau}
    for name, value in direct.items():
        mapped = sum(lin[name].coefficient(k, n) * x for k, x in rows.items())
        np.testing.assert_allclose(mapped, value, rtol=1e-13, atol=1e-13)


def test_linear_refuses_what_is_not_linear():
    x = eq.Linear("E")
    with pytest.raises(TypeError, match="not linear"):
        x * x
    with pytest.raises(TypeError, match="constant"):
        x + 1.0


# ---------------------------------------------------------- a user's plain-numpy law
class PlainPDPlus(Controller):
    """PD+ as a user writes a new law: nothing but `law`, in numpy."""

    def __init__(self, robot, kp, kd, observer=None, torque_limit=None):
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        super().__init__(robot, observer, torque_limit=torque_limit)

    def law(self, dyn, v, v_d, a_d, E, Edot):
        return dyn.M @ a_d + dyn.C @ v_d + dyn.G + self.kp * E + self.kd * Edot


@pytest.mark.parametrize("limit", [None, 3.0], ids=["free", "saturating"])
@pytest.mark.parametrize("observer", [False, True], ids=["none", "ndob"])
def test_a_plain_numpy_subclass_runs_in_simulate_as_the_built_in_law(panda, limit, observer):
    """Over a whole run, with friction, a plant limit and every `Result` feature: τ to
    1e-12 of its size, and d, d̂, E, the saturation flags and the verdict as well."""
    q0 = panda.reference_configuration
    kp, kd = joint_space_gains(panda, 20.0, 0.9, q0)
    bw = 30.0
    mine = PlainPDPlus(
        panda, kp, kd, TorqueNDOB(panda, bw) if observer else None, torque_limit=limit
    )
    builtin = PDPlusController(
        panda, kp, kd, observer="ndob" if observer else None,
        observer_bandwidth=bw if observer else None, torque_limit=limit,
    )  # fmt: skip
    assert mine.backend == "python" and builtin.backend in ("numba", "numpy")
    true = panda.perturbed(mass_scale=1.2)
    plant = Plant(true, friction=default_friction(panda), torque_limit=2.5 if limit else None)
    ref = dobc.scenarios.exercising_reference(panda)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        a = dobc.simulate(plant, mine, ref, 1.0, mode="sampled")
        b = dobc.simulate(plant, builtin, ref, 1.0, mode="sampled")
    assert a.t.size == b.t.size == 1001
    # 1e-12 of τ's size, τ's size at least 10 N·m: the two steps round differently (numpy
    # against the compiled lines), and the loop's gains carry differences of 1e-16 in
    # the state to ~5e-12 N·m in τ (measured), more than 1e-12 of a τ clipped at 2.5 N·m
    scale = max(10.0, float(np.abs(b.tau).max()))
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-12 * scale)
    for field in ("d", "dhat", "E", "q", "v"):
        x, y = getattr(a, field), getattr(b, field)
        size = max(1.0, float(np.abs(y).max()))
        if field == "d":  # τ − (G_n + M_n a + C_n v): rounded at the size of its terms
            size = max(size, scale)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * size)
    if limit:
        assert b.saturated.any()
        np.testing.assert_array_equal(a.saturated, b.saturated)
    assert a.verdict == b.verdict
    assert limit or a.verdict == "tracked"


def test_the_bench_subclass_is_pd_plus(panda):
    """`dobc.bench.NumpyPDPlus` (the bench's figure for a plain-numpy law) is PD+."""
    builtin = dobc.compare.make_controller("pd_plus", "ndob", panda, 1e-3)
    mine = NumpyPDPlus.like(builtin)
    assert mine.backend == "python"
    rng = np.random.default_rng(3)
    q, v = panda.random_configuration(rng), rng.normal(size=panda.nv)
    for c in (mine, builtin):
        c.reset(q, v)
    for _ in range(20):
        q_d, v_d, a_d = panda.random_configuration(rng), rng.normal(size=7), rng.normal(size=7)
        t1 = mine.step(q, v, q_d, v_d, a_d, 1e-3).copy()
        t2 = builtin.step(q, v, q_d, v_d, a_d, 1e-3)
        np.testing.assert_allclose(t1, t2, rtol=0, atol=1e-12 * np.abs(t2).max())
