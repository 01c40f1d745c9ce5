"""Where a campaign's cases are flown: a local process pool (the default, nothing to start) or a Dask cluster.

Both run `fcsim.campaign.flight.fly_case` on each case and hand every finished row to `on_row` as it comes, in
whatever order cases finish. A case is a pure function of its parameters, so the rows do not depend on the backend
or the number of workers (only `wall_s` does).

A worker that dies (SIGKILL, out of memory) costs only its case: the local pool replaces its processes and flies
the cases that were in flight again, one at a time, so the one that kills its worker twice is found and recorded
with outcome ERROR; Dask's scheduler reschedules a dead worker's task once (`allowed-failures` = 1 on a
LocalCluster fcsim starts; an existing cluster's own setting applies) and then fcsim records it as ERROR.
"""

from __future__ import annotations

import contextlib
import fcntl
import multiprocessing
import os
import signal
import tempfile
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from fcsim.campaign.cases import Case
from fcsim.campaign.flight import error_scores, fly_case, warm_up

OnRow = Callable[[dict], None]
WORKER_DIED = "the worker process flying this case died twice (killed, or out of memory)"
FIRST_PROCESS_INSTANCE = 100  # --processes: worker SITL instances from here up (clear of fcsim sitl's usual 0-39)


def error_row(case: Case, reason: str) -> dict:
    from fcsim import __version__

    return {"case_id": case.case_id, **case.as_dict(), **error_scores(reason), "wall_s": 0.0,
            "fcsim_version": __version__}


# --- worker-side set-up ---------------------------------------------------------------------------------------

_worker: dict = {}


def _claim_instance() -> int:
    """A SITL instance number for this worker process's --processes flights, held with a lock file for the
    process's life, so workers of every backend on one host never share ports."""
    lock_dir = Path(tempfile.gettempdir()) / f"fcsim-campaign-{os.getuid()}"
    lock_dir.mkdir(mode=0o700, exist_ok=True)
    for n in range(FIRST_PROCESS_INSTANCE, 500):
        fh = open(lock_dir / f"instance-{n}.lock", "w")  # noqa: SIM115 (held for the process's life)
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _worker["lock"] = fh
        return n
    raise RuntimeError("no free SITL instance number for a campaign worker (100..499 all taken)")


def fly_in_worker(case: Case, processes: bool) -> dict:
    """fly_case in a worker process (local pool or Dask): with --processes, on this worker's own instance."""
    instance = None
    if processes:
        instance = _worker.get("instance")
        if instance is None:
            instance = _worker["instance"] = _claim_instance()
    return fly_case(case, processes=processes, instance=instance)


def _init_local_worker() -> None:
    """A local pool worker: dies with the campaign (even a SIGKILLed one) and leaves Ctrl-C to it."""
    from firmware_py.forking import die_with_parent

    die_with_parent(signal.SIGKILL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# --- the local pool -------------------------------------------------------------------------------------------


@dataclass
class LocalPool:
    """A pool of `workers` processes on this machine (forked: they start with what the campaign has imported)."""

    workers: int
    processes: bool = False  # fly each case through the two SITL processes

    @property
    def description(self) -> str:
        return f"local pool of {self.workers} worker{'s' * (self.workers != 1)}"

    def run(self, cases: list[Case], on_row: OnRow) -> None:
        if not self.processes:
            warm_up(cases)  # once here: the forked workers inherit the designed controllers and compiled code
        queue = list(reversed(cases))
        while queue:
            suspects = self._run_pool(queue, on_row, self.workers)
            for case in suspects:  # again, alone: the case that kills its worker again is recorded as ERROR
                if not self._run_pool([case], on_row, 1):
                    continue
                on_row(error_row(case, WORKER_DIED))

    def _run_pool(self, queue: list[Case], on_row: OnRow, workers: int) -> list[Case]:
        """Fly cases from the end of `queue` (taking them off it) with a pool of `workers`; returns the cases in
        flight when a worker died (the pool is then broken), else []."""
        context = multiprocessing.get_context("fork")
        pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_local_worker)
        running: dict[Future, Case] = {}
        try:
            while queue or running:
                while queue and len(running) < 2 * workers:
                    case = queue.pop()
                    try:
                        running[pool.submit(fly_in_worker, case, self.processes)] = case
                    except BrokenProcessPool:  # a worker died since the last results: as if a result said so
                        queue.append(case)
                        return list(running.values())
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    case = running.pop(future)
                    try:
                        row = future.result()
                    except BrokenProcessPool:
                        running[future] = case
                        return list(running.values())
                    on_row(row)
            return []
        finally:
            _shutdown(pool)


def _shutdown(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: pending cases dropped, workers killed (a case in flight is not waited for)."""
    processes = list(getattr(pool, "_processes", {}).values())  # the executor has no public kill
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            proc.kill()
    for proc in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            proc.join(timeout=5)


# --- Dask --------------------------------------------------------------------------------------------------------


@dataclass
class DaskCluster:
    """An existing Dask distributed scheduler (`address`, e.g. tcp://host:8786) or, with local_workers, a
    LocalCluster of that many single-threaded worker processes started (and stopped) here."""

    address: str | None = None
    local_workers: int | None = None
    processes: bool = False

    @property
    def description(self) -> str:
        if self.local_workers is not None:
            return f"Dask LocalCluster of {self.local_workers} worker{'s' * (self.local_workers != 1)}"
        return f"Dask cluster at {self.address}"

    @contextlib.contextmanager
    def client(self):
        import dask
        from distributed import Client, LocalCluster

        if self.local_workers is None:
            with Client(self.address, timeout="20s") as client:
                yield client
            return
        # A dead worker's task is rescheduled once, then reported (KilledWorker): a case costs one retry at most.
        with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
                LocalCluster(n_workers=self.local_workers, threads_per_worker=1, processes=True,
                             dashboard_address=None, host="127.0.0.1") as cluster, Client(cluster) as client:
            yield client

    def run(self, cases: list[Case], on_row: OnRow) -> None:
        from distributed import as_completed

        with self.client() as client:
            futures = client.map(fly_in_worker, cases, processes=self.processes, pure=False)
            by_key = {f.key: case for f, case in zip(futures, cases, strict=True)}
            try:
                for future in as_completed(futures):
                    try:
                        row = future.result()
                    except Exception as exc:  # KilledWorker after the retry, or a worker-side crash
                        row = error_row(by_key[future.key], f"{WORKER_DIED}: {type(exc).__name__}: {exc}")
                    on_row(row)
            finally:
                client.cancel(futures)


def backend_for(workers: int | None, dask: str | None, processes: bool) -> LocalPool | DaskCluster:
    """The backend the command line names: --dask local:N, --dask ADDRESS, else a local pool of --workers
    (default: this machine's cores). ValueError on a bad value."""
    if dask is not None:
        if dask.startswith("local:"):
            count = dask.removeprefix("local:")
            if not count.isdigit() or int(count) < 1:
                raise ValueError(f"--dask local:N needs a worker count N >= 1, got {dask!r}")
            return DaskCluster(local_workers=int(count), processes=processes)
        if not dask.strip():
            raise ValueError("--dask needs a scheduler address (tcp://HOST:8786) or local:N")
        return DaskCluster(address=dask, processes=processes)
    count = workers if workers is not None else (len(os.sched_getaffinity(0)) or 1)
    if count < 1:
        raise ValueError(f"--workers must be at least 1, got {count}")
    return LocalPool(count, processes)

