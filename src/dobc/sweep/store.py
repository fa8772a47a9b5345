"""The run store of a sweep's folder: ``runs.csv``, ``study.json`` and the lock.

``runs.csv`` holds one row a run, columns `RUN_COLUMNS`, each appended and flushed as
it arrives (`_RunsFile`), so a crash loses at most the runs in flight; `read_runs`
reads it back typed, and a resumed sweep skips the run ids recorded there after
dropping the lines a crash cut short (`_scan`). ``study.json`` records the study and
the format (``dobc-sweep/3``) a resumed sweep must match (`_check_same_study`);
``.sweep.lock`` keeps a second sweep from writing to the same folder (`_exclusive`).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _io
from ..errors import InvalidParameterError, OutputError, RobotFileNotFoundError
from ..results import VERDICTS as _VERDICTS
from .study import PARAMETERS, Study

#: The columns of ``runs.csv``, in order.
RUN_COLUMNS = (
    "run_id",
    "seed",
    "sample",
    "controller",
    "observer",
    "omega_scale",
    "bandwidth_scale",
    "sensing",
    *PARAMETERS,
    "rms_error",
    "torque_chatter",
    "max_error",
    "rms_torque",
    "max_error_last_second",
    "diverged",
    "verdict",
    "error",
    "wall_time_s",
)

#: The format ``study.json`` records; a resume needs the same. 2: runs.csv has the
#: verdict column; 3: the sensing and torque_chatter columns.
_FORMAT_VERSION = 3
_FORMAT = f"dobc-sweep/{_FORMAT_VERSION}"
_RUNS = "runs.csv"
_STUDY = "study.json"
_FSYNC_PERIOD = 1.0  # [s]
#: Every file a sweep writes into its folder (checked before it starts: none may be a
#: FIFO, a device or a socket).
_OUTPUT_FILES = (
    _RUNS, _STUDY, "summary.md", "sweep_rms_error.png", "sweep_diverged.png", ".sweep.lock",
)  # fmt: skip

#: The files a sweep opens in place (appends to, reads back, locks) rather than replaces:
#: a symlink among them would lead its writes outside ``--out``.
_OPENED_FILES = (_RUNS, _STUDY, ".sweep.lock")


def _refuse_links(out_dir: Path) -> None:
    """`OutputError`, before any work, if a file of `_OPENED_FILES` in ``out_dir`` is a
    symlink (left as it is, like the special files `_io.refuse_special` refuses)."""
    for name in _OPENED_FILES:
        p = out_dir / name
        if p.is_symlink():
            raise OutputError(
                f"cannot use {p}: it is a symlink (to {os.readlink(p)}), not a regular file;"
                " a sweep appends to and reads back only the files it wrote in --out (and"
                " leaves this one alone)",
                errno=errno.EINVAL,
                filename=str(p),
            )


# ------------------------------------------------------------------ runs.csv
def _cell(v: object) -> str:
    """Fixed text of a value: repr of floats (shortest round trip), '' for None/NaN."""
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def _line(values: Sequence[object]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
    return buf.getvalue()


_HEADER = _line(RUN_COLUMNS)
_INTS = {"run_id", "seed", "sample"}
_TEXT = {"controller", "observer", "sensing", "error"}


def _parse(cells: Sequence[str]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for k, v in zip(RUN_COLUMNS, cells, strict=True):
        if k in _TEXT:
            row[k] = v
        elif k in _INTS:
            row[k] = int(v)
        elif k == "diverged":
            row[k] = {"true": True, "false": False, "": None}[v]
        elif k == "verdict":  # empty for a run that failed (raised)
            if v and v not in _VERDICTS:
                raise ValueError(f"verdict {v!r} is none of {', '.join(_VERDICTS)}")
            row[k] = v
        else:
            row[k] = float(v) if v else math.nan
    return row


def read_runs(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a ``runs.csv`` (or of the one in a folder), typed: ints, floats (NaN
    where empty), ``diverged`` True/False/None, ``verdict`` tracked/lost/diverged ("" for
    a run that failed); a line cut short by a crash is skipped."""
    p = Path(path)
    p = p / _RUNS if p.is_dir() else p
    if not p.is_file():
        raise RobotFileNotFoundError(f"no sweep results at {p}")
    rows, _ = _scan(p, None)
    return [_parse(cells) for _, cells in rows]


def _scan(path: Path, n_runs: int | None) -> tuple[list[tuple[str, list[str]]], int]:
    """(line, cells) of the valid rows of ``path``, and how many lines were not valid: a
    last line without its newline (cut by a crash), a wrong field count, a run id out of
    range or already seen."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    lines = text.split("\n")
    head = lines[0] + "\n"
    if head != _HEADER:
        raise InvalidParameterError(
            f"{path} is not a dobc sweep file with the columns {', '.join(RUN_COLUMNS)}"
            f" (its first line is {lines[0][:200]!r})"
        )
    body, tail = lines[1:-1], lines[-1]  # tail is '' when the file ends with a newline
    bad = 1 if tail else 0
    seen: set[int] = set()
    rows = []
    for line in body:
        try:
            (cells,) = list(csv.reader([line]))
            rid = int(cells[0])
            ok = len(cells) == len(RUN_COLUMNS) and rid >= 0 and rid not in seen
            ok = ok and (n_runs is None or rid < n_runs)
            if ok:
                _parse(cells)
        except (ValueError, KeyError, IndexError):
            ok = False
        if ok:
            seen.add(rid)
            rows.append((line + "\n", cells))
        else:
            bad += 1
    return rows, bad


class _RunsFile:
    """``runs.csv`` open for appending: one write and one flush a row.

    A flushed row is in the operating system's hands, so it survives the process (a
    crash, ``kill -9``, Ctrl-C). ``os.fsync`` — which also survives a power cut — costs
    a disk round trip, so it runs at most once a second and at close: a power cut loses
    at most the last second of rows, which ``--resume`` runs again.
    """

    def __init__(self, path: Path, n_runs: int, resume: bool) -> None:
        self.path = path
        self.repaired = 0
        self.recorded: set[int] = set()
        if path.exists() and resume:
            rows, bad = _scan(path, n_runs)
            self.recorded = {int(cells[0]) for _, cells in rows}
            if bad:  # rewrite whole, without the broken lines
                _io.write_text(path, _HEADER + "".join(line for line, _ in rows))
                self.repaired = bad
        elif not path.exists():
            _io.write_text(path, _HEADER)
        self._fh = path.open("a", encoding="utf-8", newline="")
        self._synced = time.monotonic()

    def append(self, row: Mapping[str, Any]) -> None:
        self._fh.write(_line([row[k] for k in RUN_COLUMNS]))
        self._fh.flush()
        self.recorded.add(int(row["run_id"]))
        now = time.monotonic()
        if now - self._synced >= _FSYNC_PERIOD:
            os.fsync(self._fh.fileno())
            self._synced = now

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            with contextlib.suppress(OSError):
                os.fsync(self._fh.fileno())
            self._fh.close()


# ------------------------------------------------------------------ study.json
def _study_record(study: Study) -> dict[str, Any]:
    from .. import __version__

    return {
        "format": _FORMAT,
        "study": study.to_json(),
        "runs": study.n_runs,
        "runs_per_sample": study.runs_per_sample,
        "columns": list(RUN_COLUMNS),
        "dobc_version": __version__,
    }


def _check_same_study(path: Path, study: Study) -> None:
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        old_def = old["study"]
        fmt = old["format"]
        if not isinstance(old_def, dict):
            raise TypeError(f"its study is a {type(old_def).__name__}, not a table")
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
        raise InvalidParameterError(
            f"cannot resume: {path} is not a dobc study record"
            f" ({'nested too deep to read' if isinstance(exc, RecursionError) else exc})"
        ) from None
    new_def = json.loads(json.dumps(study.to_json()))
    columns = old.get("columns")
    if fmt != _FORMAT or columns != list(RUN_COLUMNS):
        missing = [c for c in RUN_COLUMNS if not isinstance(columns, list) or c not in columns]
        lacks = f"; its {_RUNS} lacks the column(s) {', '.join(missing)}" if missing else ""
        version = _format_version(fmt)
        if version is not None and version < _FORMAT_VERSION:
            who = "an older dobc"
        elif version is not None and version > _FORMAT_VERSION:
            who = "a newer dobc"
        else:
            who = "something other than this dobc"
        raise InvalidParameterError(
            f"cannot resume: {path} was written by {who} (format {fmt!r}, this dobc writes"
            f" {_FORMAT!r}{lacks}); run the study again into a new --out folder"
        )
    diff = [k for k in sorted(set(old_def) | set(new_def)) if old_def.get(k) != new_def.get(k)]
    if diff:
        what = "; ".join(
            f"{k}: recorded {old_def.get(k)!r}, requested {new_def.get(k)!r}" for k in diff
        )
        raise InvalidParameterError(
            f"cannot resume {path.parent}: it holds another study ({what});"
            " use another --out, or the recorded definition"
        )


def _format_version(fmt: object) -> int | None:
    """N of a ``"dobc-sweep/N"`` format, or None for anything else."""
    head, _, number = fmt.partition("/") if isinstance(fmt, str) else ("", "", "")
    return int(number) if head == "dobc-sweep" and number.isdigit() else None


# ------------------------------------------------------------------ the folder's lock
@contextlib.contextmanager
def _exclusive(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir/.sweep.lock`` (an advisory ``flock``) while a sweep writes there:
    two sweeps appending to one ``runs.csv`` would record runs twice. Where ``fcntl``
    is missing (Windows) there is no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with (out_dir / ".sweep.lock").open("a") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InvalidParameterError(
                f"another dobc sweep is writing to {out_dir}; wait for it or stop it first"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
