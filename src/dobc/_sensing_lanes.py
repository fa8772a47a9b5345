"""One `dobc.Sensing` for N runs ("lanes") in lockstep: what `dobc.sensing.SensingLoop`
does for one run, on arrays with a leading axis of lanes.

`dobc.simulate_many` builds it from the lanes' own loops, each already reset as
`dobc.simulate` resets it (so a lane starts where its run alone starts: its delay lines,
filter history, previous torque and noise generator), and writes each lane's slew
counts back into its loop when the lane's run ends (what `Result.info` and the reason
of a diverged run read). The arithmetic is `dobc.sensing`'s own functions
(`_round_to`, `_estimate`, `_drive`): elementwise, taps in order, so a lane computes
what its run alone computes, bit for bit. Only arms with nq = nv (no continuous joints)
come here; the noise of each lane is drawn from its own generator, in lane order.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .sensing import SensingLoop, _drive, _estimate, _round_to


class SensingLanes:
    """The sensing state of the lanes whose reset loops are ``loops`` (one `Sensing`)."""

    def __init__(self, loops: Sequence[SensingLoop]) -> None:
        first = loops[0]
        s = first.sensing
        self.loops = list(loops)
        self._b, self._a, self._from_q = first._b, first._a, first._from_q
        self._q_ideal, self._step = first._q_ideal, first.resolution
        self._tau_step, self._slew, self._slew_counts = (
            first._tau_step, first._slew, first._slew_counts
        )  # fmt: skip
        self._pos_noise, self._vel_noise = s.position_noise, s.velocity_noise
        self._rngs = [x._rng for x in loops]
        self.X = np.stack([x._x for x in loops], axis=1)  # (taps, N, nv)
        self.Y = np.stack([x._y for x in loops], axis=1)
        self._meas = [
            tuple(np.stack([x._meas[d][f] for x in loops]) for f in (0, 1))
            for d in range(s.measurement_delay)
        ]
        self._cmd = [np.stack([x._cmd[d] for x in loops]) for d in range(s.command_delay)]
        self.prev = np.stack([x._prev for x in loops])
        self.hits = np.stack([x._slew_hits for x in loops])
        self.periods = first._periods

    def keep(self, lanes: np.ndarray) -> None:
        """Keep only ``lanes`` (indices, in that order): the others' runs have ended."""
        self.loops = [self.loops[j] for j in lanes]
        self._rngs = [self._rngs[j] for j in lanes]
        self.X, self.Y = self.X[:, lanes], self.Y[:, lanes]
        self._meas = [(q[lanes], v[lanes]) for q, v in self._meas]
        self._cmd = [c[lanes] for c in self._cmd]
        self.prev, self.hits = self.prev[lanes], self.hits[lanes]

    def settle(self, lanes: Sequence[int]) -> None:
        """Each of ``lanes``' slew counts into its own loop (`SensingLoop.slew_limited`)."""
        for j in lanes:
            loop = self.loops[j]
            loop._slew_hits, loop._periods = self.hits[j].copy(), self.periods

    def _noise(self, sigma: float, n: int) -> np.ndarray:
        return np.stack([rng.normal(0.0, sigma, n) for rng in self._rngs])

    def measure(self, Q: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) every lane's controller sees this period, from the true Q, V (N × nv),
        as `SensingLoop.measure`."""
        n = Q.shape[1]
        if self._q_ideal:
            q_meas, u = Q.copy(), Q.copy()
        else:
            u = Q + self._noise(self._pos_noise, n) if self._pos_noise > 0 else Q.copy()
            u = _round_to(u, self._step)
            q_meas = u.copy()
        if self._from_q:
            x = u
        else:
            x = V + self._noise(self._vel_noise, n) if self._vel_noise else V
        y = _estimate(self._b, self._a, self.X, self.Y, x)
        self._meas.append((q_meas, y.copy()))
        q_seen, v_seen = self._meas.pop(0)
        return q_seen.copy(), v_seen.copy()

    def actuate(self, TAU: np.ndarray) -> np.ndarray:
        """The torque every lane's plant applies this period from its controller's τ
        (N × nv), as `SensingLoop.actuate`."""
        self._cmd.append(TAU.copy())
        target = self._cmd.pop(0)
        self.periods += 1
        out, self.prev = _drive(
            target, self.prev, self._tau_step, self._slew, self._slew_counts, self.hits
        )
        return out
