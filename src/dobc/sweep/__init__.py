"""Robustness studies: many perturbed plants × gains × controllers, local or on Dask.

A `Study` is a robot and N sampled true plants (mass, inertia, payload and friction
drawn from stated distributions) × a grid of gain and observer-bandwidth scale factors ×
(controller, observer) pairs. Each run is one sampled-mode simulation of the robot's
standard scenario (`dobc.scenarios.make_scenario`: reference, external torque step,
control period) on its sampled plant, summarised by its metrics and its
`dobc.Result.verdict` (tracked, lost or diverged): one row of ``runs.csv``.

Determinism. A run's parameters are a pure function of (seed, run_id): run ids enumerate
(sample, grid point, controller) sample-major, and each sampled parameter of sample s
comes from its own generator ``np.random.default_rng([seed, s, k])`` (k the parameter's
place in `PARAMETERS`). So every grid point and controller of a sample meets the same
plant (a fair comparison), changing one parameter's distribution leaves the others'
draws alone, and the same study gives the same rows on one core, on a process pool or
on a Dask cluster: only ``wall_time_s`` differs, given the same software and CPU
architecture (floating point is then bit-identical; across architectures or library
builds the parameters still are, the metrics to rounding).

Nothing dropped. Workers receive only the study (plain values; Pinocchio models do not
pickle) and run ids; each process builds the scenario once (a per-thread cache) and
returns a flat row. The parent appends each row to ``runs.csv`` as it arrives, in
completion order, and flushes it, so a crash, a kill or Ctrl-C loses at most the runs
in flight; ``resume=True`` skips the run ids already recorded, after dropping a last
line a crash cut short. A run that raises is recorded with ``error`` (``Type:
message``) and empty metrics; the study goes on.

Execution: `concurrent.futures.ProcessPoolExecutor` over ``workers`` processes (default
all cores), or with ``scheduler`` a ``dask.distributed`` cluster (``pip install
"dobc[dask]"``), the same row function either way.

The package by responsibility: `dobc.sweep.study` (the study definition, its
``study.toml`` and the scenario its runs share), `dobc.sweep.store` (``runs.csv``,
``study.json`` and the folder's lock), `dobc.sweep.runs` (one run to one row),
`dobc.sweep.backends` (the local process pool and Dask), `dobc.sweep.summary`
(``summary.md`` and the figures); here `run`, which ties them together.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import _io
from ..errors import InvalidParameterError
from .backends import _connect, _dask_rows, _local_rows, _Unreturned, check_scheduler
from .config import load_study
from .runs import _check_robot, run_row, run_rows
from .store import (
    _OUTPUT_FILES,
    _RUNS,
    _STUDY,
    RUN_COLUMNS,
    _check_same_study,
    _exclusive,
    _refuse_links,
    _RunsFile,
    _study_record,
    read_runs,
)
from .study import (
    CONFIG_KEYS,
    DEFAULT_BANDWIDTH_SCALES,
    DEFAULT_CONTROLLERS,
    DEFAULT_OMEGA_SCALES,
    DEFAULT_PERTURBATION,
    PARAMETERS,
    Distribution,
    Study,
    _int,
    scenario,
)
from .study import PAYLOAD_FRACTION as PAYLOAD_FRACTION
from .summary import SweepSummary, summarize

__all__ = [
    "CONFIG_KEYS",
    "DEFAULT_BANDWIDTH_SCALES",
    "DEFAULT_CONTROLLERS",
    "DEFAULT_OMEGA_SCALES",
    "DEFAULT_PERTURBATION",
    "PARAMETERS",
    "RUN_COLUMNS",
    "Distribution",
    "Study",
    "SweepOutcome",
    "SweepProgress",
    "SweepSummary",
    "check_scheduler",
    "cores",
    "load_study",
    "local_workers",
    "read_runs",
    "run",
    "run_row",
    "run_rows",
    "scenario",
    "summarize",
]


@dataclass(frozen=True)
class SweepProgress:
    """Where a sweep stands, passed to the ``progress`` callback after each run (and
    once before the first, with ``row`` None)."""

    total: int  # runs of the study
    done: int  # runs recorded in runs.csv (this session and before)
    failed: int  # recorded with an error, this session
    diverged: int  # recorded with verdict diverged, this session
    lost: int  # recorded with verdict lost (ran to the end off its reference), this session
    unreturned: int  # results that never came back, this session (not recorded)
    row: dict[str, Any] | None


@dataclass(frozen=True)
class SweepOutcome:
    """What a call of `run` did."""

    path: Path  # runs.csv
    total: int
    recorded: int  # rows in runs.csv now
    new: int  # rows recorded by this call
    failed: int  # of them, with an error
    diverged: int  # of them, with verdict diverged
    lost: int  # of them, with verdict lost (Result.verdict)
    unreturned: int  # results that never came back (rerun with resume=True)
    repaired: int  # broken lines dropped from runs.csv on resume
    elapsed: float  # [s]

    @property
    def complete(self) -> bool:
        """Every run of the study is recorded."""
        return self.recorded == self.total


def run(
    study: Study,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Callable[[SweepProgress], None] | None = None,
    lockstep: bool = True,
) -> SweepOutcome:
    """Run ``study``, appending each row to ``out/runs.csv`` as it finishes.

    ``workers`` processes locally (default and at most: one a core, `local_workers`), or
    the Dask cluster at
    ``scheduler`` (tcp://HOST:PORT). ``resume``: continue the study already in ``out``
    (refused if ``out/study.json`` records another one); without it an existing
    ``runs.csv`` is refused. A KeyboardInterrupt (also one raised by ``progress``)
    stops the workers and propagates, with ``runs.csv`` whole.

    ``lockstep``: a task is the runs of one sample, stepped together by
    `dobc.simulate_many` (the default); False runs each run alone (`simulate`, one task a
    run): the same rows but for ``wall_time_s``, which in lockstep is the batch's wall time
    shared among its runs.

    The local workers are 'spawn'ed: a script that calls `run` must do so under
    ``if __name__ == "__main__":`` (each worker imports the script's module).
    """
    if not isinstance(lockstep, bool):
        raise InvalidParameterError(f"lockstep must be True or False, got {lockstep!r}")
    if not isinstance(study, Study):
        raise InvalidParameterError(f"study must be a dobc.sweep.Study, got {type(study).__name__}")
    if scheduler is not None:
        check_scheduler(scheduler)
        if workers is not None:
            raise InvalidParameterError(
                "--workers is for local runs; a cluster has the workers `dask worker` started"
            )
    workers = local_workers(workers)
    out_checked = _io.check_output_path(out, "--out", folder=True)
    _io.check_output_files(out_checked, _OUTPUT_FILES)
    _refuse_links(out_checked)
    _check_robot(study)
    client = _connect(scheduler) if scheduler is not None else None  # before any file
    try:
        return _run(study, out, workers, client, resume, progress, lockstep)
    finally:
        if client is not None:
            client.close()


def cores() -> int:
    """The cores this process may run on (its CPU affinity where the system has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def local_workers(workers: int | None) -> int:
    """The local worker processes `run` starts for ``workers`` (None: one a core): at most
    one a core — the runs are CPU-bound, and more processes would only share the cores
    (and each holds its own interpreter and models) — with a `UserWarning` saying so."""
    n = cores()
    if workers is None:
        return n
    workers = _int(workers, "workers", 1)
    if workers > n:
        import warnings

        warnings.warn(
            f"--workers {workers} is more than the {n} core(s) here: running {n} worker"
            " process(es), as more would only share the cores",
            UserWarning,
            stacklevel=3,
        )
        return n
    return workers


def _run(study, out, workers, client, resume, progress, lockstep) -> SweepOutcome:
    out_dir = _io.output_dir(out)
    with _exclusive(out_dir):
        return _run_locked(study, out_dir, workers, client, resume, progress, lockstep)


def _run_locked(study, out_dir, workers, client, resume, progress, lockstep) -> SweepOutcome:
    runs_path, study_path = out_dir / _RUNS, out_dir / _STUDY
    if resume and study_path.exists():
        _check_same_study(study_path, study)
    elif runs_path.exists() and not resume:
        raise InvalidParameterError(
            f"{runs_path} exists: pass --resume to continue its study, or choose another --out"
        )
    elif resume and runs_path.exists():
        raise InvalidParameterError(
            f"cannot resume {out_dir}: it has {_RUNS} but no {_STUDY} to check the study against"
        )
    if not (resume and study_path.exists()):
        _io.write_json(study_path, _study_record(study))
    start = time.perf_counter()
    runs = _RunsFile(runs_path, study.n_runs, resume)
    todo = [i for i in range(study.n_runs) if i not in runs.recorded]
    new = failed = diverged = lost = unreturned = 0

    def report(row: dict[str, Any] | None) -> None:
        if progress is not None:
            progress(
                SweepProgress(
                    study.n_runs, len(runs.recorded), failed, diverged, lost, unreturned, row
                )
            )

    try:
        report(None)
        if todo:
            rows = (
                _dask_rows(client, study, todo, lockstep)
                if client is not None
                else _local_rows(study, todo, workers, lockstep)
            )
            with contextlib.closing(rows):
                for item in rows:
                    if isinstance(item, _Unreturned):
                        unreturned += 1
                        report(None)
                        continue
                    runs.append(item)
                    new += 1
                    failed += bool(item["error"])
                    diverged += item["verdict"] == "diverged"
                    lost += item["verdict"] == "lost"
                    report(item)
    finally:
        runs.close()
    return SweepOutcome(
        runs_path, study.n_runs, len(runs.recorded), new, failed, diverged, lost, unreturned,
        runs.repaired, time.perf_counter() - start,
    )  # fmt: skip
