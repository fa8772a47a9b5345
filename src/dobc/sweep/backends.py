"""Where a sweep's runs execute: a local process pool or a ``dask.distributed`` cluster.

Both run the tasks of `dobc.sweep.runs.tasks` — a sample's runs in lockstep
(`run_rows`), or one run each (``lockstep=False``: `run_row`) — and give their rows as
they finish, in completion order, and each run whose result never came back (its worker
died) as `_Unreturned`. Local (`_local_rows`): 'spawn'ed worker processes that ignore
Ctrl-C (the parent stops them) and end when their parent dies (`_worker_init`:
``PR_SET_PDEATHSIG`` on Linux, an orphan watchdog everywhere). Dask (`_dask_rows`): one
Dask task a sweep task on the scheduler `_connect` reached, whose address
`check_scheduler` checked first.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from ..errors import InvalidParameterError
from ..members.law import user_registry
from .runs import run_task, tasks
from .study import Study

_CONNECT_TIMEOUT_S = 5.0  # [s]
_DASK_WINDOW = 10_000  # tasks on the scheduler at a time
_SCHEDULER = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")


# ------------------------------------------------------------------ the scheduler's address
def check_scheduler(address: str) -> str:
    """``address`` if it has the form tcp://HOST:PORT, else a clear error. ``tls://`` is
    refused: it needs certificates (``distributed.security.Security``), which this
    command does not take; reach a TLS cluster through an SSH tunnel to a tcp:// port."""
    m = _SCHEDULER.match(address) if isinstance(address, str) else None
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise InvalidParameterError(
            "--scheduler must look like tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786),"
            f" got {address!r}"
        )
    if m.group(1) == "tls":
        raise InvalidParameterError(
            f"--scheduler {address}: tls:// needs certificates, which dobc sweep does not"
            " take; use a tcp:// address (e.g. through an SSH tunnel to the scheduler)"
        )
    return address


@dataclass(frozen=True)
class _Unreturned:
    """A run whose result never came back (its worker died); not recorded."""

    run_id: int
    reason: str


# ------------------------------------------------------------------ local: a process pool
#: How often a local worker checks that its parent is alive [s].
_ORPHAN_POLL = 0.5


def _worker_init(parent: int | None = None) -> None:
    """A local worker's initializer: Ctrl-C is the parent's to handle (it reaches the
    whole process group, and the parent stops the workers), and the worker ends when
    its parent dies however it dies (``kill -9`` too): on Linux the kernel sends it
    SIGKILL (``prctl(PR_SET_PDEATHSIG)``), and everywhere a daemon thread that sees its
    parent gone (``os.getppid()`` changed) ends the process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is None:
        return
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:  # died before the line above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(_ORPHAN_POLL)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="dobc-orphan-watch", daemon=True).start()


def _local_rows(
    study: Study, ids: Sequence[int], workers: int, lockstep: bool = True
) -> Iterator[dict | _Unreturned]:
    """Rows from a process pool of ``workers`` processes (no more than tasks), as their
    tasks finish.

    'spawn' workers start from a fresh interpreter, never a fork of this one (which
    may hold Pinocchio objects, a progress-bar thread or a BLAS thread pool), the same
    on Linux, macOS and Windows. At most 2 × workers tasks in flight: the per-task cost
    of the pool (≈ 0.2 ms, a pickled study and rows) is far below a task's (a run,
    ≈ 0.1–1 s, or a sample's batch), and a crash loses the rows of its task only.
    """
    cut = tasks(study, ids, lockstep)
    workers = min(workers, len(cut))
    members = user_registry()
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
    )
    pending: dict[Future, list[int]] = {}
    todo = iter(cut)
    finished = False
    try:
        while True:
            while len(pending) < 2 * workers:
                batch = next(todo, None)
                if batch is None:
                    break
                pending[pool.submit(run_task, study, batch, lockstep, members)] = batch
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                batch = pending.pop(fut)
                try:
                    rows = fut.result()
                except BrokenProcessPool as exc:
                    raise RuntimeError(
                        f"a worker process died while running (runs {batch[0]}–{batch[-1]}"
                        f" or ones beside them): {exc}; the rows recorded so far are kept,"
                        " --resume continues"
                    ) from exc
                yield from rows
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # interrupted: drop what is queued, stop what runs (those runs go unrecorded)
            for fut in pending:
                fut.cancel()
            for proc in list(getattr(pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)


# ------------------------------------------------------------------ a dask.distributed cluster
def _connect(scheduler: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``scheduler``, or a clear error."""
    try:
        from distributed import Client
    except ImportError:
        raise InvalidParameterError(
            "--scheduler needs dask.distributed: pip install 'dobc[dask]'"
        ) from None
    import socket

    m = _SCHEDULER.match(scheduler)
    host, port = (m.group(2).strip("[]"), int(m.group(3))) if m else ("", 0)
    try:  # a closed port or an unknown host, said at once and without a Client to clean up
        with socket.create_connection((host, port), timeout=_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        if isinstance(exc, TimeoutError):
            reason = f"no answer within {_CONNECT_TIMEOUT_S:g} s"
        raise InvalidParameterError(
            f"cannot reach the Dask scheduler at {scheduler}: {reason}"
        ) from None
    # the Client's own timeout does not bound a handshake a silent peer never answers:
    # connect in a thread, and give up on it after a deadline
    box: list[Any] = []

    def connect() -> None:
        try:
            box.append(Client(scheduler, timeout=f"{_CONNECT_TIMEOUT_S:g}s", set_as_default=False))
        except BaseException as exc:
            box.append(exc)

    thread = threading.Thread(target=connect, name="dobc-connect", daemon=True)
    thread.start()
    thread.join(_CONNECT_TIMEOUT_S + 1.0)
    if not box:
        raise InvalidParameterError(
            f"cannot reach the Dask scheduler at {scheduler}: something listens there but"
            f" did not answer as a scheduler within {_CONNECT_TIMEOUT_S + 1.0:g} s"
        )
    if isinstance(box[0], BaseException):  # something listens there, but not a scheduler
        exc = box[0]
        raise InvalidParameterError(
            f"cannot reach the Dask scheduler at {scheduler}: {type(exc).__name__}:"
            f" {' '.join(str(exc).split())}"
        ) from None
    return box[0]


def _dask_rows(
    client: Any, study: Study, ids: Sequence[int], lockstep: bool = True
) -> Iterator[dict | _Unreturned]:
    """Rows from a ``dask.distributed`` cluster, as their tasks finish: one Dask task a
    sweep task (`tasks`: a sample's runs, or one run), keyed
    ``dobc-sweep-<study digest>-<call token>-<first run id>`` (the token: a resumed
    sweep's tasks must not meet the cancelled ones of the run it resumes, which the
    scheduler may still hold under the same key); the study is scattered once, not sent
    with every task. At most `_DASK_WINDOW` tasks wait on the scheduler at a time (its
    cost grows with the tasks it holds; 10⁴ keep a thousand workers busy). A task that
    fails (its worker died: run_rows itself never raises) gives its runs as
    `_Unreturned`: not recorded, so that ``--resume`` runs them again."""
    from distributed import as_completed

    pending: dict[str, tuple[Any, list[int]]] = {}
    todo = iter(tasks(study, ids, lockstep))
    token = uuid.uuid4().hex[:8]
    members = user_registry()
    try:
        [study_f] = client.scatter([study])
        queue = as_completed(loop=client.loop)

        def top_up() -> None:
            batch = list(itertools.islice(todo, _DASK_WINDOW - len(pending)))
            if batch:
                keys = [f"dobc-sweep-{study.digest}-{token}-{b[0]}" for b in batch]
                n = len(batch)
                futures = client.map(
                    run_task, [study_f] * n, batch, [lockstep] * n, [members] * n, key=keys
                )
                pending.update((f.key, (f, b)) for f, b in zip(futures, batch, strict=True))
                queue.update(futures)

        top_up()
        for fut in queue:
            _, runs = pending.pop(fut.key)
            try:
                rows: list[dict | _Unreturned] = list(fut.result())
            except (Exception, asyncio.CancelledError) as exc:  # a dead worker: not the runs'
                rows = [_Unreturned(rid, f"{type(exc).__name__}: {exc}") for rid in runs]
            fut.release()
            yield from rows
            if len(pending) < _DASK_WINDOW // 2:
                top_up()
    finally:
        if pending:  # interrupted: the cluster need not finish them
            with contextlib.suppress(Exception):
                client.cancel([f for f, _ in pending.values()])
