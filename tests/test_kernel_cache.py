"""The compiled kernels of member pairs, cached on disk (`dobc.members._kernel_cache`).

Oracles: a second process loads a pair's step and lockstep kernels from the cache
(numba's dispatchers count cache hits and no miss; no file is written) and steps bit
for bit as the first; a member whose code changes gets a new entry, which computes the
new code; where nothing can be cached (a directory that cannot be written, a member not
importable by its path) the step is compiled in memory and runs, without a warning.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import dobc
from dobc import _jit
from dobc.members import _kernel_cache as kc
from dobc.members.compile import compiled_kernel
from dobc.members.lanes import program

pytest.importorskip("numba")
pytestmark = pytest.mark.skipif(not _jit.enabled(), reason="the compiled step needs numba")

TESTS = Path(__file__).resolve().parent

#: A process that builds two pairs (a built-in's, a user's of tests/user_members.py),
#: steps them and prints their torques and the cache hits and misses of their kernels.
SCRIPT = """
import json

import numpy as np

import dobc
import user_members as um
from dobc.compare import make_controller
from dobc.members.compile import compiled_kernel
from dobc.members.lanes import program
from dobc.members.law import resolve_law, resolve_observer

robot = dobc.RobotModel.from_urdf(dobc.two_link.urdf_path("nominal"))
pairs = {
    "slotine_li+ndob": (
        make_controller("slotine_li", "ndob", robot, 1e-3),
        resolve_law("slotine_li"),
        resolve_observer("ndob"),
    ),
    "user": (
        um.SlidingMode.controller(
            robot, lam=30.0, k=5.0, phi=0.05, observer=um.TwoState(L0=100.0, L1=2500.0)
        ),
        um.SlidingMode,
        um.TwoState,
    ),
}
out = {}
for name, (ctrl, law, obs) in pairs.items():
    q, v = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    ctrl.reset(q, v)
    taus = []
    for k in range(5):
        tau = ctrl.step(q, v, q + 0.01 * k, v - 0.02, np.array([1.0, -0.5]), 1e-3)
        taus += [float(x).hex() for x in tau]
    kernel, prog = compiled_kernel(law, obs), program(law, obs)
    fns = (kernel, prog.lockstep, prog._actuate, prog._record)
    out[name] = {
        "backend": ctrl.backend,
        "tau": taus,
        "hits": [sum(f.stats.cache_hits.values()) for f in fns],
        "misses": [sum(f.stats.cache_misses.values()) for f in fns],
    }
print(json.dumps(out))
"""


def _run(cache: Path) -> dict:
    env = dict(os.environ, DOBC_CACHE_DIR=str(cache))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(TESTS), env.get("PYTHONPATH")) if p)
    env.pop("DOBC_BACKEND", None)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _files(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_mtime_ns, p.stat().st_size)
        for p in root.rglob("*")
        if p.is_file()
    }


def test_a_second_process_loads_the_step_and_the_lockstep_from_the_cache(tmp_path):
    cache = tmp_path / "cache"
    first = _run(cache)
    written = _files(cache)
    assert any(f.startswith("kernels/step_") for f in written)
    second = _run(cache)
    assert _files(cache) == written  # nothing compiled, nothing written
    for name in ("slotine_li+ndob", "user"):
        assert first[name]["backend"] == second[name]["backend"] == "numba"
        assert first[name]["hits"] == [0, 0, 0, 0], name
        assert second[name]["hits"] == [1, 1, 1, 1], name
        assert second[name]["misses"] == [0, 0, 0, 0], name
        assert second[name]["tau"] == first[name]["tau"], name  # bit for bit


_MEMBER = """
import dobc


class PD(dobc.Law):
    name = "{name}"
    gains = ("kp",)

    def vectors(a_d, v_d):
        return a_d, v_d

    def torque(Mw, Cx, G, E, Ed, dhat, kp):
        return Mw + Cx + G + kp * E + 10.0 * Ed + dhat{extra}
"""


def _member(tmp_path: Path, monkeypatch, name: str, extra: str = "") -> object:
    """A member law in a module of its own under ``tmp_path`` (importable by path)."""
    mods = tmp_path / "mods"
    mods.mkdir(exist_ok=True)
    (mods / f"{name}.py").write_text(_MEMBER.format(name=name, extra=extra), encoding="utf-8")
    monkeypatch.syspath_prepend(str(mods))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    if name in sys.modules:
        module = importlib.reload(sys.modules[name])
    else:
        module = importlib.import_module(name)
        monkeypatch.setitem(sys.modules, name, module)  # (gone after the test)
    return module


def _tau(ctrl) -> np.ndarray:
    q, v = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    ctrl.reset(q, v)
    return ctrl.step(q, v, q + 0.01, v - 0.02, np.array([1.0, -0.5]), 1e-3).copy()


def test_a_member_whose_code_changes_gets_a_new_entry(tmp_path, monkeypatch, two_link):
    cache = tmp_path / "cache"
    monkeypatch.setenv("DOBC_CACHE_DIR", str(cache))
    name = "kernel_cache_changed_member"
    old = _member(tmp_path, monkeypatch, name)
    a = old.PD.controller(two_link, kp=100.0)
    steps = set((cache / "kernels").glob("step_*.py"))
    assert a.backend == "numba" and len(steps) == 1
    new = _member(tmp_path, monkeypatch, name, extra=" + 1.0")
    b = new.PD.controller(two_link, kp=100.0)
    added = set((cache / "kernels").glob("step_*.py")) - steps
    assert b.backend == "numba" and len(added) == 1
    assert compiled_kernel(new.PD, None).py_func.__module__ == kc.PREFIX + added.pop().stem
    np.testing.assert_array_equal(_tau(b), _tau(a) + 1.0)  # the new code, not the old


def test_a_cache_dir_that_cannot_be_written_falls_back_to_memory(tmp_path, monkeypatch, two_link):
    blocker = tmp_path / "a_file"
    blocker.write_text("", encoding="utf-8")
    monkeypatch.setenv("DOBC_CACHE_DIR", str(blocker / "cache"))  # (even for root)
    assert kc.directory() is None
    law = _member(tmp_path, monkeypatch, "kernel_cache_unwritable").PD
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = law.controller(two_link, kp=100.0)
        prog = program(law, None)
    assert ctrl.backend == "numba" and prog is not None
    assert not (compiled_kernel(law, None).py_func.__module__ or "").startswith(kc.PREFIX)
    with _jit.disabled():
        twin = law.controller(two_link, kp=100.0)
    assert twin.backend == "numpy"
    np.testing.assert_allclose(_tau(ctrl), _tau(twin), rtol=1e-12, atol=1e-12)


def test_a_member_not_importable_by_its_path_compiles_in_memory(tmp_path, monkeypatch, two_link):
    cache = tmp_path / "cache"
    monkeypatch.setenv("DOBC_CACHE_DIR", str(cache))

    class Local(dobc.Law):  # (test_…<locals>.Local: no path leads back to it)
        name, gains = "kernel_cache_local", ("kp",)

        def vectors(a_d, v_d):
            return a_d, v_d

        def torque(Mw, Cx, G, E, Ed, dhat, kp):
            return Mw + Cx + G + kp * E + 10.0 * Ed + dhat

    assert kc.import_path(Local.torque) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = Local.controller(two_link, kp=100.0)
    assert ctrl.backend == "numba"
    assert np.all(np.isfinite(_tau(ctrl)))
    assert not list(cache.rglob("*.py"))


def test_the_fingerprint_follows_the_code_and_the_values_it_reads():
    """numba freezes a function's globals into its machine code: the cache's key reads
    them, and a value it cannot state keeps the kernel out of the cache."""
    ns: dict = {"np": np, "K": 2.0}
    exec("def f(x):\n    return K * np.tanh(x)\n", ns)
    first = kc.fingerprint(ns["f"])
    assert first is not None and kc.fingerprint(ns["f"]) == first
    ns["K"] = 3.0
    assert kc.fingerprint(ns["f"]) not in (None, first)
    ns["K"] = object()
    assert kc.fingerprint(ns["f"]) is None
    ns["K"] = 2.0
    exec("def f(x):\n    return K * np.sinh(x)\n", ns)  # the same bytecode, another name
    assert kc.fingerprint(ns["f"]) not in (None, first)
