"""One `dobc.Plant` integrated for N runs ("lanes") at once: the sampled loop's RK4,
each stage one compiled call for every lane (`dobc._jit.stage_kernel`: the stage
state, the friction) and one ABA for every lane (``pinocchio.abaInParallel``, one
thread; ``pinocchio.aba`` in the world convention for a single lane, the same numbers
bit for bit).

`Lanes` is what `dobc._integrate.PlantStepper` runs for one lane (a plant whose friction
the kernels compute, with numba installed) and what `dobc.simulate_many` runs for a
batch: a run computes the same numbers alone and in a batch. The stick torque of a
revised Karnopp friction needs C v + G at the stage state; it is computed
(``pinocchio.nonLinearEffects``) only for the lanes where the stick weight
exp(−(v/band)²) of some joint is not 0.0 — elsewhere the friction does not depend on it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import _jit
from .plant import ABA_WORLD, Plant


def supported(plant: Plant) -> bool:
    """Whether `Lanes` integrates ``plant`` (numba installed, nq = nv, a friction the
    kernels compute, a Pinocchio with the world-convention ABA)."""
    return (
        _jit.lanes() is not None
        and plant.nq == plant.nv
        and bool(ABA_WORLD)
        and plant.friction_parameters() is not None
    )


def batch_supported() -> bool:
    """Whether this Pinocchio has ``abaInParallel`` (many lanes in one call)."""
    return hasattr(pin, "abaInParallel") and hasattr(pin, "ModelPool")


class Lanes:
    """``plant`` for the lanes starting at rows of ``q0``, ``v0`` (N × nv), control periods
    of ``dt``, ``substeps`` RK4 steps each, τ held over a period (zero-order hold).

    ``S[j]`` is lane j's table [q, v, a₁, a₂, a₃, a₄] (its state: ``S[:, 0]``,
    ``S[:, 1]``); ``tau`` (N × nv) the torque the drives apply, written by the caller
    before `acceleration`; ``a`` (N × nv) the acceleration of the last `acceleration`
    call (the first stage of the next `advance`).
    """

    def __init__(self, plant: Plant, dt: float, substeps: int, q0: np.ndarray, v0: np.ndarray):
        self.plant, self.model = plant, plant.model
        self._data = plant.model.createData()
        N, n = q0.shape
        self.n = n
        h = dt / substeps
        h2 = h * h
        kind, band, P = plant.friction_parameters()  # type: ignore[misc]
        self._P = P
        self._H = np.array([h / 2, h2 / 4, h, h2 / 2, h2 / 6, h / 6, h / 3, band, kind], float)
        self._net = kind == _jit.FRICTION_NET
        self._h, self._substeps = h, substeps
        self._external = plant.external if plant.external_torque is not None else None
        self._zero = np.zeros(n)
        self._t_ext, self._w_ext = None, self._zero
        self._kernel = _jit.lanes()["stage"]  # type: ignore[index]
        self._pool = pin.ModelPool(plant.model, 1) if batch_supported() else None
        self._alloc(N)
        self.S[:, 0], self.S[:, 1] = q0, v0

    def _alloc(self, N: int) -> None:
        n = self.n
        self.S = np.zeros((N, 6, n))
        self._B = np.zeros((4, N, n))
        self.tau = np.zeros((N, n))
        self._nle = np.zeros((N, n))
        self._need = np.zeros(N, dtype=np.int64)
        self._views()

    def _views(self) -> None:
        B = self._B
        self.a = B[_jit.B_A]
        self._lane_views = [
            (B[_jit.B_Q, j], B[_jit.B_V, j], B[_jit.B_U, j], B[_jit.B_A, j])
            for j in range(B.shape[1])
        ]
        self._aba_args = (B[_jit.B_Q].T, B[_jit.B_V].T, B[_jit.B_U].T, B[_jit.B_A].T)

    @property
    def size(self) -> int:
        """How many lanes."""
        return self.S.shape[0]

    def keep(self, lanes: np.ndarray) -> None:
        """Keep only ``lanes`` (indices, in that order): the others' runs have ended."""
        S, B, tau, nle = self.S[lanes], self._B[:, lanes], self.tau[lanes], self._nle[lanes]
        self._alloc(len(lanes))
        self.S[:], self._B[:], self.tau[:], self._nle[:] = S, B, tau, nle

    # ------------------------------------------------------------------
    def _stage(self, which: int, t: float | None) -> None:
        """One `dobc._jit.stage_kernel` step (the friction at time t), then, unless it
        ends the period, the ABA of every lane."""
        if self._external is None or t is None:
            w = self._zero
        elif t == self._t_ext:  # (stages 2 and 3 share their time: w_ext(t) once)
            w = self._w_ext
        else:
            w = self._w_ext = self._external(t)
            self._t_ext = t
        kern, S, B, tau, nle, need = self._kernel, self.S, self._B, self.tau, self._nle, self._need
        if kern(which, S, B, tau, w, nle, self._P, self._H, need) and self._net:
            model, data = self.model, self._data
            for j in np.flatnonzero(need):  # the stick torque's C v + G, where it counts
                qs, vs, _, _ = self._lane_views[j]
                nle[j] = pin.nonLinearEffects(model, data, qs, vs)
            kern(_jit.FRICTION_AGAIN, S, B, tau, w, nle, self._P, self._H, need)
        if which == _jit.END:
            return
        if S.shape[0] == 1:
            qs, vs, u, a = self._lane_views[0]
            np.copyto(a, pin.aba(self.model, self._data, qs, vs, u, *ABA_WORLD))
        else:
            pin.abaInParallel(1, self._pool, *self._aba_args)

    def acceleration(self, t: float) -> np.ndarray:
        """q̈ of every lane at its state under ``tau`` at time t (kept as the first RK4
        stage of `advance`); ``a``."""
        self._stage(_jit.STAGE_1, t)
        return self.a

    def advance(self, t: float) -> None:
        """Every lane one period on from the state of the last `acceleration`, ``tau``
        held."""
        h, stage = self._h, self._stage
        last = self._substeps - 1
        for s in range(self._substeps):
            ts = t + s * h
            stage(_jit.STAGE_2, ts + h / 2)
            stage(_jit.STAGE_3, ts + h / 2)
            stage(_jit.STAGE_4, ts + h)
            if s < last:
                stage(_jit.NEXT_SUBSTEP, t + (s + 1) * h)
            else:
                stage(_jit.END, None)
