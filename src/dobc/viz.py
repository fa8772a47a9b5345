"""Meshcat: show a robot, play a run with the desired motion as a ghost, export HTML.

Three ways to look at a robot, none of which opens a browser or waits for one:

- `start_viewer` starts a meshcat server that listens on the loopback interface
  only (127.0.0.1) and returns a `meshcat.Visualizer`; open ``viewer.url()`` in a
  browser yourself, and ``viewer.close()`` stops the server.
- `show` and `play` draw a configuration or a whole run (a `dobc.Result`, or any
  object with ``t``, ``q`` and ``q_d``) in such a viewer, the desired motion as a
  translucent ghost of the robot.
- `export_html` writes a self-contained HTML page (the meshcat viewer, the meshes and
  the animation inlined) that plays offline in any browser; it needs no server at
  all: the scene is recorded in memory by `offline_viewer`.

Geometry comes from the robot's visual model (`visual_model`), read from the URDF the
first time it is needed.

The work lives beside this module: the loopback server in `dobc._viz_server`, the
offline viewer and the HTML page in `dobc._viz_html`, the geometry, camera and drawing
in `dobc._viz_scene`, resampling a run into animation tracks in `dobc._viz_animation`.
"""

from __future__ import annotations

import html as _html
import math
import os
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

with warnings.catch_warnings():
    # meshcat 0.3 imports a module pyzmq ≥ 17 deprecates; nothing a user can act on
    warnings.filterwarnings("ignore", "zmq.eventloop.ioloop is deprecated", DeprecationWarning)
    import meshcat
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

from . import _io, limits
from ._viz_animation import _configurations, _positive, _resample, _times, _tracks, _trajectory
from ._viz_html import _camera_script, offline_viewer
from ._viz_scene import _load, _meshcat, camera_framing, visual_model
from ._viz_server import ViewerError, start_viewer
from .errors import DimensionError, InvalidParameterError
from .gains import DEFAULT_CONTROLLER
from .robot import RobotModel

__all__ = [
    "DEFAULT_ANIMATION_CONTROLLER",
    "GHOST_COLOR",
    "AnimatedRun",
    "ViewerError",
    "animate_scenario",
    "camera_framing",
    "export_html",
    "offline_viewer",
    "play",
    "run_title",
    "save_html",
    "set_animation",
    "show",
    "start_viewer",
    "visual_model",
]

#: RGBA of the ghost that draws the desired motion q_d: translucent blue.
GHOST_COLOR: tuple[float, float, float, float] = (0.25, 0.55, 1.0, 0.35)

_ROBOT_ROOT = "robot"
_GHOST_ROOT = "ghost"


# --------------------------------------------------------------- drawing robots
def show(robot: RobotModel, q: np.ndarray, viewer: Any = None) -> MeshcatVisualizer:
    """Draw the robot at configuration ``q`` (nq,) [rad].

    ``viewer`` is a `meshcat.Visualizer` (default: a new `start_viewer`). Returns
    pinocchio's ``MeshcatVisualizer``: ``.display(q)`` moves the robot again,
    ``.viewer`` is the meshcat viewer (``.viewer.url()``, ``.viewer.close()``).
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.nq,):
        raise DimensionError(f"q must have size {robot.nq}, got shape {q.shape}")
    mc = start_viewer() if viewer is None else _meshcat(viewer)
    pviz = _load(mc, robot, _ROBOT_ROOT)
    pviz.display(q)
    return pviz


def set_animation(
    viz: Any,
    robot: RobotModel,
    t: np.ndarray,
    q: np.ndarray,
    q_d: np.ndarray | None = None,
    *,
    fps: float = 30.0,
    speed: float = 1.0,
    repetitions: int = 1,
    play: bool = True,
    ghost_color: Sequence[float] = GHOST_COLOR,
) -> Animation:
    """Animate the robot along ``q`` and, when ``q_d`` is given, a ghost along ``q_d``.

    The robot is drawn under the node ``robot``, the desired motion as a translucent
    copy of it (``ghost_color``, RGBA) under ``ghost``; both replace what was there.
    The run is resampled to ``fps`` frames a second, so the animation's size does not
    depend on the simulation's time step.

    Parameters
    ----------
    viz
        A `meshcat.Visualizer` (`start_viewer`, `offline_viewer`) or pinocchio's
        ``MeshcatVisualizer``.
    t
        Times (N,) [s], strictly increasing.
    q, q_d
        Measured and desired configurations (N, nq) [rad].
    fps
        Frames a second of the animation [Hz].
    speed
        Playback speed: 2 plays twice as fast as real time [-].
    repetitions
        How many times it plays; it then holds the last frame.
    play
        Start playing at once (else press "play" in the viewer's menu).

    Returns the meshcat ``Animation`` that was sent.
    """
    viewer = _meshcat(viz)
    t = _times(t)
    q = _configurations(q, len(t), robot.nq, "q")
    q_d = None if q_d is None else _configurations(q_d, len(t), robot.nq, "q_d")
    fps = _positive(fps, "fps")
    speed = _positive(speed, "speed")
    if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
        raise InvalidParameterError(f"repetitions must be an integer >= 1, got {repetitions!r}")
    color = [float(c) for c in ghost_color]
    if len(color) != 4 or not all(0.0 <= c <= 1.0 for c in color):
        raise InvalidParameterError(f"ghost_color must be 4 numbers in [0, 1] (RGBA), got {color}")

    limits.check_frames((t[-1] - t[0]) * fps + 1, len(t), what=f"the animation at fps {fps:g}")
    frames = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    times = t[0] + np.arange(frames) / fps
    animation = Animation(default_framerate=fps * speed)
    # keys are frame numbers; the clip's rate turns them into seconds: fps·speed plays
    # the resampled run `speed` times faster than real time
    drawn = [(_load(viewer, robot, _ROBOT_ROOT), q)]
    if q_d is not None:
        drawn.append((_load(viewer, robot, _GHOST_ROOT, color), q_d))
    else:
        viewer[_GHOST_ROOT].delete()
    for pviz, qq in drawn:
        qs = _resample(robot.model, t, qq, times)
        pviz.display(qs[0])
        animation.clips.update(_tracks(pviz, qs, fps * speed))
    viewer.set_animation(animation, play=play, repetitions=repetitions)
    return animation


def play(
    robot: RobotModel,
    result: Any,
    viewer: Any = None,
    ghost: bool = True,
    speed: float = 1.0,
    *,
    fps: float = 30.0,
) -> meshcat.Visualizer:
    """Play a run in meshcat: the robot along ``result.q``, a ghost along ``result.q_d``.

    ``result`` is a `dobc.Result` (or any object with ``t`` (N,) [s], ``q`` and
    ``q_d`` (N, nq) [rad]; or a tuple ``(t, q)`` / ``(t, q, q_d)``). ``viewer`` is a
    `meshcat.Visualizer` (default: a new `start_viewer`); it is returned, and nothing is
    opened: the animation plays when ``viewer.url()`` is opened in a browser.
    ``ghost=False`` leaves out the desired motion; ``speed`` scales playback [-].
    """
    t, q, q_d = _trajectory(result)
    mc = start_viewer() if viewer is None else _meshcat(viewer)
    set_animation(mc, robot, t, q, q_d if ghost else None, fps=fps, speed=speed)
    return mc


# ------------------------------------------------------------------------ export
def save_html(
    viewer: Any,
    path: str | os.PathLike[str],
    *,
    camera: tuple[Sequence[float], Sequence[float]] | None = None,
    title: str | None = None,
    _make_folder: bool = False,
) -> Path:
    """Write the viewer's scene (and animation) as a self-contained HTML page.

    ``viewer`` is an `offline_viewer` or a live `start_viewer` one. ``camera`` is
    ``(position, target)`` in the world frame [m] (default: meshcat's). ``title`` is the
    page's ``<title>``, what a browser tab shows (default: meshcat's). The file is
    written whole or not at all (a temporary file in the same folder, then renamed).
    """
    mc = _meshcat(viewer)
    out = _io.check_output_path(path, "path", folder=False)
    if not out.parent.is_dir() and not _make_folder:
        raise InvalidParameterError(f"cannot write {out}: folder {out.parent} does not exist")
    html = mc.static_html()
    if title is not None:
        tag = f"<title>{_html.escape(str(title))}</title>"
        html, found = re.subn(r"<title>.*?</title>", lambda _m: tag, html, count=1, flags=re.S)
        if not found:
            html = html.replace("<head>", f"<head>\n{tag}", 1)
    if camera is not None:
        position, target = camera
        script = _camera_script(position, target)
        cut = html.rfind("</body>")
        html = html[:cut] + script + html[cut:] if cut >= 0 else html + script
    return _io.write_text(out, html, parents=_make_folder)


def export_html(
    robot: RobotModel,
    result: Any,
    path: str | os.PathLike[str],
    *,
    fps: float = 30.0,
    ghost: bool = True,
    speed: float = 1.0,
    repetitions: int = 1,
    camera: tuple[Sequence[float], Sequence[float]] | None = None,
    title: str | None = None,
    _make_folder: bool = False,
) -> Path:
    """Write a run as a self-contained HTML animation that plays offline in a browser.

    ``result`` is a `dobc.Result` (or an object with ``t``, ``q``, ``q_d``, or a tuple
    ``(t, q)`` / ``(t, q, q_d)``); the robot follows ``q`` and, with ``ghost``, a
    translucent copy follows ``q_d``. The run is resampled to ``fps`` frames a second
    [Hz]; ``speed`` scales playback [-]. ``camera`` is ``(position, target)`` [m]
    (default: `camera_framing` of the whole run). ``title`` is the page's ``<title>``
    (default: the robot's name and, for a `dobc.Result`, its controller, rms error and
    verdict). No server is started and no browser opened; the file is written
    atomically. Returns its path.
    """
    if title is None:
        title = run_title(robot.name, result)
    t, q, q_d = _trajectory(result)
    viewer = offline_viewer()
    q_d = q_d if ghost else None
    set_animation(viewer, robot, t, q, q_d, fps=fps, speed=speed, repetitions=repetitions)
    if camera is None:
        qs = np.asarray(q, dtype=float)
        if q_d is not None:
            qs = np.vstack([qs, np.asarray(q_d, dtype=float)])
        camera = camera_framing(robot, qs)
    return save_html(viewer, path, camera=camera, title=title, _make_folder=_make_folder)


def run_title(robot: str, result: Any = None, controller: str | None = None) -> str:
    """A one-line title for a run: ``"panda — computed_torque + ndob — rms error
    0.000118 rad, tracked — dobc"``. ``controller`` defaults to what ``result.info``
    says; the rms error [rad] and verdict are read from ``result`` when it is a
    `dobc.Result`."""
    parts = [str(robot)]
    info = getattr(result, "info", None)
    if controller is None and isinstance(info, dict) and info.get("controller"):
        controller = str(info["controller"])
    if controller:
        parts.append(controller)
    summary = getattr(result, "summary", None)
    if callable(summary):
        s = summary()
        parts.append(f"rms error {s['rms_error']:.3g} rad, {s['verdict']}")
    return " — ".join([*parts, "dobc"])


# ----------------------------------------------------------------- dobc animate
#: The controller `animate_scenario` (and ``dobc animate``) runs when none is named: the
#: one `dobc.default_controller` recommends, computed torque with the torque NDOB.
DEFAULT_ANIMATION_CONTROLLER = "+".join(DEFAULT_CONTROLLER)


@dataclass(frozen=True)
class AnimatedRun:
    """What `animate_scenario` wrote: the page, the run it animates and how it was made."""

    path: Path
    result: Any  # a dobc.Result
    robot: str
    controller: str
    observer: str
    warnings: list[str] = field(default_factory=list)


def _controller_spec(spec: str) -> tuple[str, str]:
    """``NAME`` or ``NAME+OBSERVER`` (`dobc.compare.parse_pair`)."""
    from .compare import parse_pair

    return parse_pair(spec)


def _output_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a file that can be written, checked creating nothing."""
    text = os.fspath(path) if isinstance(path, str | os.PathLike) else path
    out = Path(path)
    if out.is_dir() or (isinstance(text, str) and text.endswith(("/", os.sep))):
        raise InvalidParameterError(
            f"out {text} is a folder; give the page's file name, e.g. {out / 'run.html'}"
        )
    return _io.check_output_path(out, "out", folder=False)


def animate_scenario(
    robot: str | os.PathLike[str] | RobotModel,
    out: str | os.PathLike[str],
    *,
    controller: str = DEFAULT_ANIMATION_CONTROLLER,
    duration: float | None = None,
    dt: float = 1e-3,
    fps: float = 30.0,
    locked_joints: list[str] | None = None,
    payload_frame: str | None = None,
    fixed_base: bool = False,
    urdf_dynamics: bool = False,
    progress: Callable[[str], None] | None = None,
) -> AnimatedRun:
    """Simulate `dobc compare`'s scenario with one controller and export it as HTML.

    What ``dobc animate`` runs: `dobc.scenarios.make_scenario` for ``robot`` (a name
    such as ``"two_link"``, ``"ur5"``, ``"panda"``, a URDF path or a `RobotModel`),
    the controller ``controller`` (``NAME`` or ``NAME+OBSERVER`` of
    `dobc.compare.CONFIGURATIONS`, with `dobc.default_gains`; default
    `DEFAULT_ANIMATION_CONTROLLER`) sampled every ``dt`` [s] for ``duration`` [s]
    (default the scenario's), then `export_html` at ``fps`` [Hz] into ``out``: the
    robot along the run and a translucent ghost along the reference. The page plays
    offline; no server is started. Inputs are checked before the simulation runs, and
    nothing is created (not even ``out``'s folder) until the page is written.

    The gains' `dobc.gains.stability_warnings` are returned in ``warnings``, not
    emitted. A run that diverges is still exported, up to where it stopped.
    """
    from .compare import make_controller
    from .gains import DOBCStabilityWarning, stability_warnings
    from .scenarios import make_scenario
    from .simulate import simulate

    say = progress or (lambda _m: None)
    name, observer = _controller_spec(controller)
    fps = _positive(fps, "fps")
    target = _output_file(out)
    sc = make_scenario(
        robot, duration=duration, dt=dt, locked_joints=locked_joints,
        payload_frame=payload_frame, fixed_base=fixed_base, urdf_dynamics=urdf_dynamics,
    )  # fmt: skip
    for note in sc.notes:
        say(note)
    if sc.dt > sc.duration:  # simulate says so too, but only after our progress line
        raise InvalidParameterError(f"dt ({sc.dt} s) must not exceed duration ({sc.duration} s)")
    limits.check_frames(
        sc.duration * fps + 1, round(sc.duration / sc.dt) + 1, what=f"the animation at fps {fps:g}"
    )
    ctrl = make_controller(name, observer, sc.nominal, sc.dt)
    found = stability_warnings(ctrl, sc.dt, q=sc.reference(0.0).q)
    say(f"simulating {name} + {observer} on {sc.name}: {sc.duration:g} s at {1 / sc.dt:g} Hz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DOBCStabilityWarning)
        result = simulate(
            sc.plant, ctrl, sc.reference, sc.duration, mode="sampled", dt=sc.dt,
            velocity_bound=sc.velocity_bound,
        )  # fmt: skip
    say(f"writing {target} ({len(result.t)} samples at {fps:g} frames a second)")
    # the folder is made only when the page is ready: bad input leaves nothing behind
    title = run_title(sc.name, result, f"{name} + {observer}")
    path = export_html(sc.nominal, result, target, fps=fps, title=title, _make_folder=True)
    return AnimatedRun(path, result, sc.name, name, observer, found)
