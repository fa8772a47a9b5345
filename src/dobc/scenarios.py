"""Named robots and the standard test scenario of `dobc compare`, `animate` and `sweep`.

A scenario is a nominal model (what the controller knows), a true plant (a perturbed
copy plus friction plus an external torque step), a smooth reference that exercises
every joint within its limits, a duration and a control period.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _validation as check
from . import two_link as tl
from .errors import InvalidParameterError, RobotFileNotFoundError
from .friction import Friction, KarnoppRevised
from .plant import Plant, StepTorque
from .robot import RobotModel, example_robot_names
from .trajectories import Sinusoid, Trajectory

__all__ = ["DEFAULT_LOCKED_JOINTS", "Scenario", "load_robot", "make_scenario", "robot_label"]

#: Joints locked by default, per example robot: a gripper's fingers are not part of the arm.
DEFAULT_LOCKED_JOINTS: dict[str, tuple[str, ...]] = {
    "panda": ("panda_finger_joint1", "panda_finger_joint2"),
    "panda_collision": ("panda_finger_joint1", "panda_finger_joint2"),
    # its finger links are massless: unlocked, M would be singular (RobotModel refuses it)
    "bravo7_gripper": ("bravo_finger1_joint", "bravo_finger2_joint"),
}


def _spec(spec: object) -> str:
    try:
        return os.fspath(spec)  # type: ignore[arg-type]
    except TypeError:
        raise InvalidParameterError(
            f"robot must be a name, a URDF path or a RobotModel, got {type(spec).__name__}"
        ) from None


def _is_path(spec: str) -> bool:
    return spec.endswith((".urdf", ".xml")) or os.sep in spec or Path(spec).is_file()


def load_robot(spec: str | os.PathLike[str], locked_joints: list[str] | None = None) -> RobotModel:
    """A robot by name or path: ``"two_link"`` (the paper's nominal arm), an
    example-robot-data name (``"ur5"``, ``"panda"``, ...), or a URDF file.

    ``locked_joints`` defaults to `DEFAULT_LOCKED_JOINTS` for example robots.
    """
    s = _spec(spec)
    if s == "two_link":
        return RobotModel.from_urdf(tl.urdf_path("nominal"), locked_joints or ())
    if _is_path(s):
        if Path(s).is_dir():
            raise RobotFileNotFoundError(f"URDF file not found: {s} is a folder, not a file")
        if not Path(s).is_file():
            raise RobotFileNotFoundError(f"URDF file not found: {s}")
        robot = RobotModel.from_urdf(s, locked_joints or ())
        robot.name = Path(s).stem
        return robot
    if locked_joints is None and s in example_robot_names():
        locked_joints = list(DEFAULT_LOCKED_JOINTS.get(s, ()))
    try:
        return RobotModel.from_example(s, locked_joints or ())
    except KeyError as exc:  # UnknownNameError: add the two names dobc knows itself
        raise type(exc)(f"{exc}; or 'two_link', or a path to a .urdf file") from None


def robot_label(spec: str | os.PathLike[str]) -> str:
    """A short name for tables and file names."""
    s = os.fspath(spec)
    return Path(s).stem if _is_path(s) else s


@dataclass
class Scenario:
    """One closed-loop experiment: nominal model, true plant, reference, timing."""

    name: str
    nominal: RobotModel
    plant: Plant
    reference: Trajectory
    duration: float
    dt: float
    description: dict = field(default_factory=dict)


def exercising_reference(robot: RobotModel, *, amplitude: float = 0.3) -> Sinusoid:
    """A smooth multi-joint sinusoid about the reference configuration, inside the limits.

    Each joint moves ± min(``amplitude``, 20 % of its range) [rad] at its own frequency
    (0.25–0.5 Hz), about a centre kept that far from its limits.
    """
    center = robot.reference_configuration.copy()
    amp = np.full(robot.nv, float(amplitude))
    for k, j in enumerate(robot.model.joints[1:]):
        if j.nq != 1:  # continuous joint: no limits
            continue
        lo = float(robot.model.lowerPositionLimit[j.idx_q])
        hi = float(robot.model.upperPositionLimit[j.idx_q])
        if np.isfinite(lo) and np.isfinite(hi) and hi > lo and hi - lo < 1e3:
            amp[k] = min(amp[k], 0.2 * (hi - lo))
            center[j.idx_q] = np.clip(center[j.idx_q], lo + 1.1 * amp[k], hi - 1.1 * amp[k])
    freqs = np.linspace(0.25, 0.5, robot.nv) if robot.nv > 1 else np.array([0.4])
    return Sinusoid(center, amp, freqs, robot=robot)


def default_friction(robot: RobotModel) -> Friction:
    """Karnopp friction scaled to the robot: Coulomb 1 % of the effort limit (0.5 N·m where
    unset), viscous 0.05 N·m·s/rad."""
    effort = robot.effort_limit
    coulomb = np.where(effort > 0, 0.01 * effort, 0.5)
    return KarnoppRevised(coulomb, np.full(robot.nv, 0.05))


def make_scenario(
    robot: str | os.PathLike[str] | RobotModel,
    *,
    payload_kg: float | None = None,
    mass_scale: float | None = None,
    friction: bool = True,
    external_torque: bool = True,
    duration: float | None = None,
    dt: float = 1e-3,
    locked_joints: list[str] | None = None,
) -> Scenario:
    """The standard scenario of `dobc compare` for a robot (name, path or model).

    For ``"two_link"``: the paper's nominal model and true plant (its URDF), the paper's
    friction and reference over 3 s. For any other robot: the true plant is the model
    with masses × ``mass_scale`` (default 1.2) and a ``payload_kg`` (default 1 kg) on
    the last link, `default_friction`, and `exercising_reference` over 4 s. In both, an
    external torque step at mid-run: 5 % of the effort limit (1 N·m where unset),
    alternating in sign along the arm; (5, −2) N·m on the two-link arm.
    ``locked_joints`` is passed to `load_robot` when ``robot`` is a name or path.
    """
    # every number first, before a robot takes a second to load
    dt = check.positive_scalar(dt, "dt")
    if duration is not None:
        duration = check.positive_scalar(duration, "duration")
    if payload_kg is not None:
        payload_kg = check.positive_scalar(payload_kg, "payload_kg", allow_zero=True)
    if mass_scale is not None:
        mass_scale = check.positive_scalar(mass_scale, "mass_scale")
    spec = robot if isinstance(robot, RobotModel) else _spec(robot)
    is_two_link = spec == "two_link"
    T = duration if duration is not None else (tl.PAPER_DURATION if is_two_link else 4.0)
    if dt > T:
        raise InvalidParameterError(f"dt ({dt} s) must not exceed duration ({float(T)} s)")
    nominal = spec if isinstance(spec, RobotModel) else load_robot(spec, locked_joints)
    name = nominal.name if isinstance(spec, RobotModel) else robot_label(spec)
    if is_two_link:
        true = RobotModel.from_urdf(tl.urdf_path("true"))
        if mass_scale is not None or payload_kg is not None:
            true = true.perturbed(mass_scale=mass_scale or 1.0, payload_kg=payload_kg or 0.0)
        fric: Friction | None = KarnoppRevised() if friction else None
        reference: Trajectory = tl.paper_reference()
    else:
        ms = 1.2 if mass_scale is None else mass_scale
        pl = 1.0 if payload_kg is None else payload_kg
        true = nominal.perturbed(mass_scale=ms, payload_kg=pl, name=f"{name} (true plant)")
        fric = default_friction(nominal) if friction else None
        reference = exercising_reference(nominal)
    effort = nominal.effort_limit
    sign = np.where(np.arange(nominal.nv) % 2, -1.0, 1.0)
    # the bundled arm's 1000 N·m effort limit is a placeholder: use a step of the size
    # of its gravity torques instead (G ≈ 14 and 5 N·m at rest)
    step = np.array([5.0, -2.0]) if is_two_link else np.where(effort > 0, 0.05 * effort, 1.0) * sign
    ext = StepTorque(step, time=T / 2) if external_torque else None
    plant = Plant(true, friction=fric, external_torque=ext)
    description = {
        "robot": name,
        "nv": nominal.nv,
        "true_plant": true.name,
        "mass_ratio": true.total_mass() / nominal.total_mass(),
        "friction": type(fric).__name__ if fric else None,
        "external_torque_step": step.tolist() if ext else None,
        "external_torque_time": T / 2 if ext else None,
        "duration": T,
        "dt": dt,
    }
    return Scenario(name, nominal, plant, reference, T, dt, description)
