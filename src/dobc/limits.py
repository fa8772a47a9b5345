"""Bounds on the work and memory a call may ask for, checked before the work starts.

The size of a run follows from its arguments: a sampled simulation takes
duration / dt × substeps plant steps and records duration / dt rows of about ten
nv-vectors; a continuous one records duration / record_dt rows; a sweep runs
samples × its grid; an animation has duration × fps frames. Past these limits a call
raises `dobc.errors.TooLargeError` (an `InvalidParameterError`) that gives the figure
and the limit — instead of running for hours or exhausting memory.

To go past them on purpose, set the environment variable ``DOBC_ALLOW_LARGE=1``
(``dobc`` commands and the library alike read it at each check).
"""

from __future__ import annotations

import math
import os

from .errors import TooLargeError

__all__ = [
    "ALLOW_LARGE_ENV",
    "MAX_ANIMATION_FRAMES",
    "MAX_MODEL_BYTES",
    "MAX_PLANT_STEPS",
    "MAX_RECORDED_BYTES",
    "MAX_SWEEP_RUNS",
    "allow_large",
    "check_frames",
    "check_run",
    "check_sweep",
]

#: The environment variable that lifts every limit of this module when set to 1.
ALLOW_LARGE_ENV = "DOBC_ALLOW_LARGE"

#: Plant integration steps of one run (sampled: duration / dt × substeps; about an
#: hour of computing at 30 µs a step).
MAX_PLANT_STEPS = 10**8

#: Memory of one run's recorded arrays [bytes]: rows × nv × 10 arrays × 8 bytes.
MAX_RECORDED_BYTES = 2 * 1024**3

#: Runs of one sweep (samples × controllers × grid).
MAX_SWEEP_RUNS = 10**6

#: Frames of an animation beyond the samples it is made of (more frames than recorded
#: samples only interpolates): 20 minutes at 30 frames a second.
MAX_ANIMATION_FRAMES = 36_000

#: Memory of one Pinocchio ``Data`` of a robot's model [bytes], estimated from nv before
#: any is made (`dobc._urdf_load._data_bytes`): its four nv × nv × nv tensors of
#: second-order derivatives make it about 32·nv³ bytes — 0.86 GB at nv = 300, 32 GB at
#: nv = 1000 — and dobc keeps several a run (nominal model, true plant, controllers).
#: 1 GiB admits up to 322 degrees of freedom.
MAX_MODEL_BYTES = 1024**3

#: Bytes a run records per row and joint: ten float64 arrays (t, q, v, q_d, v_d, E,
#: τ, d, d̂ and the simulator's working rows).
_ROW_BYTES_PER_JOINT = 10 * 8

_HOW = f"set {ALLOW_LARGE_ENV}=1 to run it anyway"


def allow_large() -> bool:
    """Whether ``DOBC_ALLOW_LARGE`` lifts the limits (set to 1, true or yes)."""
    return os.environ.get(ALLOW_LARGE_ENV, "").strip().lower() in ("1", "true", "yes")


def _g(x: float) -> str:
    return f"{x:.3g}"


def check_run(
    duration: float,
    dt: float,
    *,
    substeps: int = 1,
    nv: int = 1,
    what: str = "the run",
    names: str = "duration / dt",
) -> int:
    """The rows a run of ``duration`` at period ``dt`` records (``duration / dt + 1``),
    refused (`TooLargeError`) past `MAX_PLANT_STEPS` plant steps (rows × ``substeps``)
    or `MAX_RECORDED_BYTES` of recorded arrays. ``names`` says which arguments set the
    rows, for the message."""
    ratio = duration / dt if dt > 0 else math.inf
    rows = ratio + 1
    steps = ratio * max(int(substeps), 1)
    memory = rows * max(int(nv), 1) * _ROW_BYTES_PER_JOINT
    if allow_large():
        if not math.isfinite(rows) or rows > 2**62:
            raise TooLargeError(
                f"{what} would take {_g(rows)} steps ({names} = {_g(duration)} / {_g(dt)}),"
                " more than can be counted"
            )
        return round(rows)
    if not (steps <= MAX_PLANT_STEPS):
        sub = f" × {int(substeps)} substeps" if substeps > 1 else ""
        raise TooLargeError(
            f"{what} would take {_g(steps)} plant steps ({names} = {_g(duration)} /"
            f" {_g(dt)}{sub}), more than the limit of {_g(MAX_PLANT_STEPS)}"
            f" (dobc.limits.MAX_PLANT_STEPS); shorten the run or lengthen dt, or {_HOW}"
        )
    if not (memory <= MAX_RECORDED_BYTES):
        raise TooLargeError(
            f"{what} would record {_g(rows)} rows of {int(nv)} joints, about"
            f" {memory / 1024**3:.3g} GiB, more than the limit of"
            f" {MAX_RECORDED_BYTES / 1024**3:g} GiB (dobc.limits.MAX_RECORDED_BYTES);"
            f" shorten the run or record less often, or {_HOW}"
        )
    return round(rows)


def check_batch(runs: int, rows: int, nv: int) -> None:
    """Refuse (`TooLargeError`) a lockstep batch (`dobc.simulate_many`) of ``runs`` runs
    of ``rows`` rows each past `MAX_RECORDED_BYTES` of recorded arrays all together."""
    memory = runs * rows * max(int(nv), 1) * _ROW_BYTES_PER_JOINT
    if not allow_large() and not (memory <= MAX_RECORDED_BYTES):
        raise TooLargeError(
            f"the batch of {runs} runs would record {_g(rows)} rows of {int(nv)} joints each,"
            f" about {memory / 1024**3:.3g} GiB, more than the limit of"
            f" {MAX_RECORDED_BYTES / 1024**3:g} GiB (dobc.limits.MAX_RECORDED_BYTES); pass"
            f" fewer controllers a call (at most {max(1, int(runs * MAX_RECORDED_BYTES // memory))}"
            f" here), or {_HOW}"
        )


def check_sweep(runs: int, what: str = "the sweep") -> int:
    """``runs``, refused past `MAX_SWEEP_RUNS`."""
    if runs > MAX_SWEEP_RUNS and not allow_large():
        raise TooLargeError(
            f"{what} would run {runs:.4g} simulations, more than the limit of"
            f" {MAX_SWEEP_RUNS:.3g} (dobc.limits.MAX_SWEEP_RUNS); fewer samples or a"
            f" smaller grid, or {_HOW}"
        )
    return runs


def check_frames(frames: float, samples: int, what: str = "the animation") -> int:
    """``frames``, refused past max(``samples``, `MAX_ANIMATION_FRAMES`)."""
    bound = max(int(samples), MAX_ANIMATION_FRAMES)
    if not (frames <= bound) and not (allow_large() and math.isfinite(frames)):
        raise TooLargeError(
            f"{what} would have {_g(frames)} frames, more than the {samples} recorded"
            f" samples and the limit of {MAX_ANIMATION_FRAMES:,}"
            f" (dobc.limits.MAX_ANIMATION_FRAMES); lower fps, or {_HOW}"
        )
    return int(frames)
