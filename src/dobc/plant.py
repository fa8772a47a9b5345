"""`Plant`: the true plant a simulation integrates (docs/equations.md §1).

    τ = M(q) a + C(q, v) v + G(q) + w(q, v, t),    w = friction + external torque

M, C, G are the true model's (a `RobotModel`, typically a perturbed copy of the
controller's nominal one); the controller never sees them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from . import _jit
from . import _validation as check
from .errors import InvalidParameterError
from .friction import CoulombViscous, Friction, KarnoppRevised, SumFriction
from .robot import RobotModel, _crba

__all__ = [
    "RK4_STABILITY_LIMIT",
    "STABLE_STEP_SAFETY",
    "ExternalTorque",
    "JointDynamics",
    "Plant",
    "StepTorque",
]

#: Where classical RK4's stability region meets the negative real axis: h·λ ≤ 2.785 for
#: a decaying mode ẋ = −λ x (the root of 1 − z + z²/2 − z³/6 + z⁴/24 = ±1 at z ≈ 2.7853).
RK4_STABILITY_LIMIT = 2.785

#: Safety factor of `Plant.max_stable_step` on `RK4_STABILITY_LIMIT` [-]: the damping
#: rates are those of M(q) at the reference configuration, and M changes over the
#: workspace (on xarm7 the largest, 1.46e4 1/s, stays within 2 % of it over 200 random
#: configurations; an arm whose light distal joint sees more of the proximal links' inertia
#: varies more), and the Coriolis and friction terms add rates of their own; half the
#: limit leaves room for both.
STABLE_STEP_SAFETY = 0.5

#: The extra argument of the plant's ``pinocchio.aba`` calls: the world convention, which
#: is what ``pinocchio.abaInParallel`` computes, so that a run alone and the same run in a
#: lockstep batch (`dobc.simulate_many`) compute the same numbers bit for bit (a
#: Pinocchio without conventions: none).
ABA_WORLD: tuple = (pin.Convention.WORLD,) if hasattr(pin, "Convention") else ()


@dataclass(frozen=True)
class JointDynamics:
    """What a URDF's ``<dynamics>`` tags put into the true plant, per joint (size nv).

    Attributes
    ----------
    damping
        Viscous damping b [N·m·s/rad]: the plant adds b·v to w.
    friction
        Coulomb friction c [N·m]: the plant adds c·sign(v) to w while the joint slides
        (and holds it up to c when it sticks, as `dobc.friction.KarnoppRevised`).
    """

    damping: np.ndarray
    friction: np.ndarray


ExternalTorque = Callable[[float], np.ndarray]


class StepTorque:
    """An external torque that steps from 0 to ``value`` [N·m] at ``time`` [s]."""

    def __init__(self, value: np.ndarray, time: float = 0.0) -> None:
        self.value = check._real_array(value, "StepTorque value", "a vector of torques [N·m]")
        if self.value.ndim != 1 or not np.all(np.isfinite(self.value)):
            raise InvalidParameterError(
                f"external torque value must be a finite vector, got {value!r}"
            )
        self.time = check.number(time, "StepTorque time")
        if not (np.isfinite(self.time) and self.time >= 0):
            raise InvalidParameterError(
                f"StepTorque time must be finite and >= 0 [s] (runs start at t = 0), got {time!r}"
            )
        self._zero = np.zeros_like(self.value)

    def __call__(self, t: float) -> np.ndarray:
        return self.value if t >= self.time else self._zero

    def __repr__(self) -> str:
        return f"StepTorque({self.value.tolist()}, time={self.time})"


class Plant:
    """The true plant: a robot model, friction, an external torque, limits and noise.

    Parameters
    ----------
    robot
        The true dynamics (M, C, G).
    friction
        A `dobc.friction.Friction` (one entry per joint), or None.
    joint_dynamics
        Whether the plant also applies the URDF's ``<dynamics damping=... friction=...>``
        (`RobotModel.joint_damping` b, `RobotModel.joint_friction` c), as Drake and
        MuJoCo do and Pinocchio's ABA does not: per joint b·v viscous and c Coulomb
        friction on top of ``friction``. They are composed into one model, `friction`
        (the argument itself is never changed, and is `user_friction`):
        `CoulombViscous` and `KarnoppRevised` get c added to their Coulomb level, b to
        their viscous one, and a `KarnoppRevised` c added to its static level K too
        (a URDF friction holds a stuck joint up to c, as MuJoCo's frictionloss does; where
        K defaulted to the Coulomb level it stays equal to it); no ``friction`` gives
        ``KarnoppRevised(c, b)`` (``CoulombViscous(0, b)`` when c = 0: pure damping), so
        a stuck joint sticks rather than chattering about sign(0); another `Friction`
        subclass gives a `dobc.friction.SumFriction` of it and that model. What the URDF
        contributed is `joint_dynamics` (None without ``<dynamics>`` or with False,
        which gives exactly the plant of ``friction`` alone).
    external_torque
        w_ext(t) [N·m]: a callable of time, a constant vector, or None.
    torque_limit
        Saturation of the applied torque: None (none), ``"urdf"`` (the URDF's effort
        limits; joints without one are not limited), or a scalar / per-joint vector [N·m].
    sensor_noise
        Standard deviations (σ_q [rad], σ_v [rad/s]) of white measurement noise on what
        the controller sees in sampled mode, or None.
    seed
        Seed of the noise generator.
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        friction: Friction | None = None,
        external_torque: ExternalTorque | np.ndarray | None = None,
        torque_limit: Literal["urdf"] | float | np.ndarray | None = None,
        sensor_noise: tuple[float, float] | None = None,
        seed: int | None = None,
        joint_dynamics: bool = True,
    ) -> None:
        if not isinstance(robot, RobotModel):
            raise InvalidParameterError(f"robot must be a RobotModel, got {type(robot).__name__}")
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.nq, self.nv = robot.nq, robot.nv
        if friction is not None and not isinstance(friction, Friction):
            raise InvalidParameterError(
                f"friction must be a dobc.friction.Friction (e.g. KarnoppRevised) or None,"
                f" got {friction!r}"
            )
        if friction is not None and friction.nv != self.nv:
            raise InvalidParameterError(
                f"friction is for {friction.nv} joints but robot {robot.name!r} has nv = {self.nv}"
            )
        if not isinstance(joint_dynamics, bool | np.bool_):
            raise InvalidParameterError(
                f"joint_dynamics must be True or False, got {joint_dynamics!r}"
            )
        #: The ``friction`` argument, unchanged.
        self.user_friction: Friction | None = friction
        #: The URDF's ``<dynamics>`` applied on top of it, or None.
        self.joint_dynamics: JointDynamics | None = None
        if joint_dynamics:
            b, c = robot.joint_damping, robot.joint_friction
            for what, arr in (("damping", b), ("friction", c)):
                if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
                    raise InvalidParameterError(
                        f"robot {robot.name!r}: its URDF <dynamics {what}=...> values must be"
                        f" finite and >= 0, got {arr.tolist()}; pass joint_dynamics=False to"
                        " ignore them"
                    )
            if np.any(b > 0) or np.any(c > 0):
                self.joint_dynamics = JointDynamics(b, c)
                friction = _with_joint_dynamics(friction, b, c)
        #: The friction the plant applies: ``friction`` and the URDF's `joint_dynamics`.
        self.friction: Friction | None = friction
        self._stable_step: float | None = None
        self._zero = np.zeros(self.nv)
        if external_torque is None:
            self.external_torque: ExternalTorque | None = None
        elif callable(external_torque):
            self.external_torque = external_torque
        else:
            const = check.vector(external_torque, self.nv, "external_torque")
            self.external_torque = lambda t: const
        self.torque_limit = _torque_limit(torque_limit, robot)
        if sensor_noise is None:
            self.sensor_noise: tuple[float, float] | None = None
        else:
            try:
                sq, sv = (float(s) for s in sensor_noise)  # type: ignore[union-attr]
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError(
                    "sensor_noise must be two standard deviations (σ_q [rad], σ_v [rad/s]),"
                    f" got {sensor_noise!r}"
                ) from exc
            if not (np.isfinite(sq) and np.isfinite(sv)) or sq < 0 or sv < 0:
                raise InvalidParameterError(
                    f"sensor_noise must be two standard deviations >= 0, got {sensor_noise}"
                )
            self.sensor_noise = (sq, sv)
        self.seed = seed

    # ------------------------------------------------------------------
    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """The torque actually applied: ``tau`` clipped at the torque limits [N·m]."""
        if self.torque_limit is None:
            return tau
        return np.clip(tau, -self.torque_limit, self.torque_limit)

    @property
    def is_rigid_body(self) -> bool:
        """Whether w = 0: no friction, no external torque (the acceleration is ABA alone)."""
        return self.friction is None and self.external_torque is None

    def external(self, t: float) -> np.ndarray:
        """The external torque at t [N·m] (part of w)."""
        if self.external_torque is None:
            return self._zero
        w = self.external_torque(t)
        if type(w) is not np.ndarray or w.dtype != np.float64 or w.shape != self._zero.shape:
            w = check.vector(w, self.nv, "external_torque(t)")  # numbers of another kind
        return w

    def disturbance(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """w(q, v, t): friction plus external torque [N·m] at the applied torque ``tau``."""
        w_ext = self.external(t)
        if self.friction is None:
            return w_ext
        return w_ext + self._friction_torque(self.friction, q, v, tau, w_ext)

    def _friction_torque(
        self, f: Friction, q: np.ndarray, v: np.ndarray, tau: np.ndarray, w_ext: np.ndarray
    ) -> np.ndarray:
        if not f.needs_stick_torque:
            return f.torque(v)
        if isinstance(f, SumFriction):  # each part with the stick torque of its own kind
            a, b = f.parts
            return self._friction_torque(a, q, v, tau, w_ext) + self._friction_torque(
                b, q, v, tau, w_ext
            )
        if getattr(f, "stick_torque", "net") == "applied":
            stick = tau
        else:  # what would accelerate the joint without friction
            nle = pin.nonLinearEffects(self.model, self.data, q, v)
            stick = tau - nle - w_ext
        return f.torque(v, stick)

    def max_stable_step(self) -> float:
        """The longest fixed RK4 step [s] at which the plant's viscous damping is stable.

        Viscous damping B = diag(b) (the friction's ``viscous``, URDF damping included)
        makes the velocity decay at the rates λ, the eigenvalues of M(q)⁻¹·B; RK4 is
        stable for h·λ ≤ `RK4_STABILITY_LIMIT`. This is `STABLE_STEP_SAFETY` × 2.785 /
        λ_max with M at the robot's reference configuration (inf without damping). A
        heavy damping on a light joint (xarm7's wrist: b = 2 N·m·s/rad on ~1e-4 kg·m²)
        asks for steps of tens of µs; `dobc.simulate`'s sampled mode takes enough
        ``substeps`` by default, and warns when given fewer.
        """
        if self._stable_step is None:
            self._stable_step = _max_stable_step(self)
        return self._stable_step

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """a = M⁻¹(τ − C v − G − w) [rad/s²] of the true plant (ABA)."""
        w = self.disturbance(t, q, v, tau)
        return pin.aba(self.model, self.data, q, v, tau - w, *ABA_WORLD)

    def friction_parameters(self) -> tuple[int, float, np.ndarray] | None:
        """The friction as the compiled kernels of `dobc._jit` take it: (kind, band,
        rows c₁, c₂, K), with kind `_jit.FRICTION_NONE` without friction; None for a
        friction they do not compute (another `Friction` subclass)."""
        f = self.friction
        if f is None:
            return _jit.FRICTION_NONE, 1.0, np.zeros((3, self.nv))
        if type(f) not in (CoulombViscous, KarnoppRevised):
            return None
        if isinstance(f, KarnoppRevised):
            net = f.stick_torque == "net"
            kind = _jit.FRICTION_NET if net else _jit.FRICTION_APPLIED
            band, K = f.band, f.static_level
        else:
            kind, band, K = _jit.FRICTION_SLIDING, 1.0, np.zeros(self.nv)
        return kind, float(band), np.array([f.coulomb, f.viscous, K], dtype=float)  # type: ignore[union-attr]

    def stage_acceleration(
        self,
    ) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """`acceleration` as a function for an integrator's stages: the same a(t, q, v, τ),
        on its own Pinocchio ``Data``, with the friction arithmetic one compiled call
        (`dobc._jit`) when numba is installed and the friction is this package's
        (`CoulombViscous`, `KarnoppRevised`). Anything it cannot take (an external torque
        of the wrong kind or size) goes to `acceleration`, which says what is wrong.
        """
        f = self.friction
        kern = _jit.friction() if f is not None else None
        params = self.friction_parameters()
        if kern is None or f is None or params is None:
            return self.acceleration
        kind, band, P = params
        model, data = self.model, self.model.createData()
        external, slow, zero = self.external, self.acceleration, self._zero
        nle, aba, world = pin.nonLinearEffects, pin.aba, ABA_WORLD
        net = kind == _jit.FRICTION_NET
        out = np.zeros(self.nv)

        def accel(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            try:
                w_ext = external(t)
                h = nle(model, data, q, v) if net else zero
                status = kern(v, tau, h, w_ext, P, band, kind, out)
            except (TypeError, ValueError, RuntimeError):
                status = _jit.BAD_SHAPE
            if status:
                return slow(t, q, v, tau)
            return aba(model, data, q, v, out, *world)

        accel.__doc__ = Plant.acceleration.__doc__
        return accel

    # ------------------------------------------------------------------
    # `dobc.plants.PlantProtocol`: the plant as any simulator would offer it. The
    # `dobc.Simulator` steps a Plant on preallocated tables instead
    # (`dobc._integrate.PlantStepper`, the same RK4).
    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None:
        """Put the plant in state (q0, v0) at t = 0 (`advance` starts from it)."""
        self._state = (
            check.vector(q0, self.nq, "q0").copy(),
            check.vector(v0, self.nv, "v0").copy(),
        )

    def advance(self, tau: np.ndarray, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Integrate from t to t + dt with ``tau`` held (classical RK4, steps of at most
        0.25 ms and `max_stable_step`, as the `dobc.Simulator`'s default ``substeps``);
        return the new (q, v)."""
        from ._integrate import DEFAULT_SUBSTEP, rk4_manifold

        state = getattr(self, "_state", None)
        if state is None:
            raise InvalidParameterError("Plant.advance needs a state first: call reset(q0, v0)")
        tau = check.vector(tau, self.nv, "tau")
        dt = check.positive_scalar(dt, "dt")
        t = float(t)
        n = max(1, int(np.ceil(dt / min(DEFAULT_SUBSTEP, self.max_stable_step()) - 1e-9)))
        q, v = state
        accel = self.stage_acceleration()
        q, v = rk4_manifold(self.model, accel, t, q, v, tau, accel(t, q, v, tau), dt / n, n)
        self._state = (np.array(q, dtype=float), np.array(v, dtype=float))
        return self._state[0].copy(), self._state[1].copy()

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic plus potential energy of the true plant [J]."""
        return float(
            pin.computeKineticEnergy(self.model, self.data, q, v)
            + pin.computePotentialEnergy(self.model, self.data, q)
        )

    def __repr__(self) -> str:
        friction = type(self.friction).__name__ if self.friction else None
        jd = self.joint_dynamics
        urdf = (
            ""
            if jd is None
            else f", joint_dynamics=URDF (damping up to {float(np.max(jd.damping)):g} N·m·s/rad,"
            f" friction up to {float(np.max(jd.friction)):g} N·m)"
        )
        return (
            f"Plant({self.robot.name!r}, friction={friction}{urdf},"
            f" external={'yes' if self.external_torque else 'no'},"
            f" torque_limit={'yes' if self.torque_limit is not None else 'no'})"
        )


def _with_joint_dynamics(friction: Friction | None, b: np.ndarray, c: np.ndarray) -> Friction:
    """A new friction model: ``friction`` plus viscous b·v and Coulomb c (the URDF's)."""
    if friction is None:
        if np.any(c > 0):
            return KarnoppRevised(c, b)
        return CoulombViscous(np.zeros_like(b), b)
    if type(friction) is KarnoppRevised:
        return KarnoppRevised(
            friction.coulomb + c,
            friction.viscous + b,
            band=friction.band,
            static_level=friction.static_level + c,
            stick_torque=friction.stick_torque,
        )
    if type(friction) is CoulombViscous:
        return CoulombViscous(friction.coulomb + c, friction.viscous + b)
    urdf = KarnoppRevised(c, b) if np.any(c > 0) else CoulombViscous(np.zeros_like(b), b)
    return SumFriction(friction, urdf)


def _max_stable_step(plant: Plant) -> float:
    f = plant.friction
    b = np.zeros(plant.nv) if f is None else np.asarray(f.viscous, dtype=float)
    if not np.any(b > 0):
        return float("inf")
    M = _crba(plant.model, plant.data, plant.robot.reference_configuration)  # (its own Data)
    # λ(M⁻¹B) = λ(L⁻¹ B L⁻ᵀ), M = L Lᵀ: symmetric, real and >= 0
    L = np.linalg.cholesky(0.5 * (M + M.T))
    Linv = np.linalg.inv(L)
    rate = float(np.max(np.linalg.eigvalsh(Linv @ np.diag(b) @ Linv.T)))
    return STABLE_STEP_SAFETY * RK4_STABILITY_LIMIT / rate


def _torque_limit(value: object, robot: RobotModel) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value != "urdf":
            raise InvalidParameterError(
                f"torque_limit must be None, 'urdf', or numbers [N·m], got {value!r}"
            )
        lim = robot.effort_limit.copy()
        lim[(lim <= 0) | ~np.isfinite(lim)] = np.inf  # 0 means "unset" in URDF
        return lim
    return check.gain(value, robot.nv, "torque_limit")
