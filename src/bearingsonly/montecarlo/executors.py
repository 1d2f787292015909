"""Executors: where the runs of a campaign are computed (here, a process pool, Dask).

Each executor takes the campaign's task and the run indices still to do and yields
``(run, record)`` pairs as runs finish, in any order; the caller stores each at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import multiprocessing
import multiprocessing.forkserver
import os
import select
import threading
import uuid
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from numpy.typing import NDArray

from bearingsonly.config import Scenario
from bearingsonly.montecarlo.errors import CampaignError, RunError
from bearingsonly.montecarlo.runs import run_one

__all__ = [
    "MAX_POOL_FAILURES", "check_address", "connect", "dask", "dask_run", "glibc_heap",
    "new_pool", "pool", "serial",
]

#: Pool breaks (dead worker processes) in a row, without a finished run, before giving up.
MAX_POOL_FAILURES = 3

_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)

#: What every run of a campaign needs besides its index: scenario, cases, seed.
Task = tuple[Scenario, tuple[tuple[str, str], ...], int]


def serial(task: Task, todo: Sequence[int]) -> Iterator[tuple[int, dict[str, NDArray[Any]]]]:
    for r in todo:
        yield r, run_one(*task, r)


@contextlib.contextmanager
def _one_thread_per_process() -> Iterator[None]:
    """Child processes start with one BLAS/OpenMP thread (two workers on two cores)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k, v in saved.items():
        if v is None:
            os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def _terminate(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor has no public way to stop running tasks before Python 3.14;
    # without this a Ctrl-C would wait for every in-flight run to finish.
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _exit_with(parent: int) -> None:
    """Pool initializer: end this worker when ``parent``, the process that made the pool, ends.

    The workers are the forkserver's children, not the campaign's: a SIGKILL of the
    campaign, which has no chance to stop them, left them to finish their run and then
    wait for ever. A pidfd (Linux 5.3 and later) becomes readable when ``parent`` exits
    and cannot be confused with a process that reuses its pid; without one (another
    system), the worker keeps the old behaviour.
    """
    try:
        fd = os.pidfd_open(parent)
    except ProcessLookupError:
        os._exit(1)
    except (AttributeError, OSError):
        return

    def watch() -> None:
        select.select([fd], [], [])
        os._exit(1)

    threading.Thread(target=watch, name="bearingsonly-exit-with-parent", daemon=True).start()


def new_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes forked from a warm forkserver, one BLAS thread each.

    The server imports the package and loads its compiled kernels once
    (:mod:`.warmup`); every worker of every pool of this process is forked from it. It
    is started inside the one-thread environment: the pool spawns its workers only at
    its first submit, and a server started then gave every worker two OpenBLAS threads
    on two cores.
    """
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["bearingsonly.montecarlo", "bearingsonly.montecarlo.warmup"])
    with _one_thread_per_process():
        multiprocessing.forkserver.ensure_running()
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=_exit_with, initargs=(os.getpid(),))


def pool(
    task: Task, todo: Sequence[int], workers: int
) -> Iterator[tuple[int, dict[str, NDArray[Any]]]]:
    pending = deque(todo)
    window = 2 * workers
    breaks = 0
    while pending:
        pool = new_pool(workers)
        inflight: dict[Any, int] = {}
        lost: list[int] = []
        try:
            while (pending or inflight) and not lost:
                while pending and len(inflight) < window:
                    try:
                        fut = pool.submit(run_one, *task, pending[0])
                    except BrokenProcessPool:
                        lost.append(pending.popleft())
                        break
                    inflight[fut] = pending.popleft()
                if lost or not inflight:
                    break
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=inflight.__getitem__):
                    r = inflight.pop(fut)
                    try:
                        record = fut.result()
                    except BrokenProcessPool:
                        lost.append(r)
                        continue
                    breaks = 0
                    yield r, record
            if lost:
                # A worker died: every run not yet returned goes back to the queue, and a
                # new pool takes over.
                back = sorted([*lost, *inflight.values()])
                inflight.clear()
                pending.extendleft(reversed(back))
                breaks += 1
                if breaks >= MAX_POOL_FAILURES:
                    raise RunError(
                        f"worker processes died {breaks} times in a row without finishing a "
                        f"run (runs {back[:5]} unfinished; a script that calls run_campaign "
                        "must guard its top level with `if __name__ == '__main__':`)"
                    )
        finally:
            if inflight or lost:
                _terminate(pool)
            else:
                pool.shutdown(wait=True)


#: Dask transports whose address is ``scheme://host:port``.
_HOST_PORT_SCHEMES = frozenset({"tcp", "tls", "ws", "wss"})


def check_address(address: str) -> None:
    """Refuse a malformed Dask scheduler address before a ``Client`` exists.

    A client built on one (``garbage``: no port) fails in its destructor, which prints a
    traceback after the error and holds the process 20 s. The scheme must be an installed
    transport; the host:port ones (tcp, tls, ws, wss) must give both, the others
    (``inproc``, ``ucx``, plugins) parse the rest themselves.

    Raises
    ------
    CampaignError
        ``key = "scheduler"``.
    """
    from distributed.comm.addressing import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme = parse_address(address)[0]
        get_backend(scheme)  # an unknown scheme (the installed transports are known)
        if scheme in _HOST_PORT_SCHEMES:
            get_address_host_port(address)
    except ValueError as exc:
        raise CampaignError("scheduler", f"malformed address {address!r}: {exc}") from None


def connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address`` (``tcp://host:port`` or ``host:port``)."""
    try:
        from distributed import Client
    except ImportError:
        raise CampaignError(
            "scheduler", "needs the dask extra: pip install 'bearingsonly[dask]'"
        ) from None
    check_address(address)
    try:
        return Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise CampaignError(
            "scheduler", f"cannot connect to {address!r}: {type(exc).__name__}: {exc}"
        ) from None


# glibc's mallopt parameters, and the ceilings its dynamic thresholds reach on 64-bit.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 << 20


def glibc_heap() -> bool:
    """Give this process's heap the thresholds glibc's own dynamic rule settles at.

    distributed starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also
    switches off glibc's dynamic mmap threshold: every temporary array above 128 KiB is
    then mapped and unmapped, page faults included, and a scenario-4 run's planning took
    1.7× as long on a ``LocalCluster`` worker as in the local pool (1.32 against 0.78 s).
    Run by every Dask task (:func:`dask_run`); the pool's workers need nothing.

    Returns
    -------
    bool
        False where there is no glibc ``mallopt`` (the heap is left as it is).
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(
        mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD_MAX))


def dask_run(
    scenario: Scenario, cases: Sequence[tuple[str, str]], seed: int, run: int
) -> dict[str, NDArray[Any]]:
    """:func:`~bearingsonly.montecarlo.runs.run_one` as a Dask task: :func:`glibc_heap` first.

    In every task, not once per campaign: a worker that joins during the campaign (one
    the nanny restarts after a crash or a memory limit, one the cluster adds) would
    otherwise keep distributed's heap settings. ``mallopt`` costs microseconds against
    a run's seconds, and it changes how memory is obtained, not a single value.
    """
    glibc_heap()
    return run_one(scenario, cases, seed, run)


def dask(
    task: Task, todo: Sequence[int], client: Any
) -> Iterator[tuple[int, dict[str, NDArray[Any]]]]:
    from distributed import as_completed

    threads = sum(client.nthreads().values())
    window = max(2 * threads, 2)
    token = uuid.uuid4().hex[:12]
    todo_iter = iter(todo)
    live: dict[str, tuple[int, Any]] = {}

    def submit(r: int) -> Any:
        # One key per run and campaign: readable on the dashboard, never shared with
        # another campaign's task. A lost worker's task is re-run by the scheduler.
        fut = client.submit(dask_run, *task, r, key=f"bearingsonly-run-{r:06d}-{token}")
        live[fut.key] = (r, fut)
        return fut

    queue = as_completed(
        [submit(r) for r in itertools.islice(todo_iter, window)], loop=client.loop
    )
    try:
        for fut in queue:
            r, _ = live.pop(fut.key)
            record = fut.result()
            fut.release()
            yield r, record
            nxt = next(todo_iter, None)
            if nxt is not None:
                queue.add(submit(nxt))
    finally:
        if live:
            with contextlib.suppress(Exception):
                client.cancel([f for _, f in live.values()])
