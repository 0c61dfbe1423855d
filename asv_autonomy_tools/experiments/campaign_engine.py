"""Campaign tasks on Dask distributed: one task per seeded encounter run.

Locally (no address) a ``LocalCluster`` on 127.0.0.1 with one single-threaded worker process per
core (``jobs``); with ``address`` (``tcp://HOST:8786``) the scheduler of a cluster someone started
(``dask scheduler`` on one machine, ``dask worker tcp://HOST:8786 --nthreads 1 --nworkers N`` on
each).  The engine does the scheduling: a worker that dies has its task run again on another
(``distributed.scheduler.allowed-failures``), and the client hands each record to ``on_result``
as it completes, so the caller's results file holds every finished task whatever happens next.

Why Dask and not Ray: pure-Python wheels of a few MB (dask + distributed, about 30 MB installed
with their dependencies) against Ray's 60-70 MB binary wheel and its raylet / GCS daemons;
`pip install` takes seconds, so CI runs this path in a test; and a cluster is two commands on any
machine with the package.  A task here is seconds of CPU, so Ray's faster scheduling of
millisecond tasks buys nothing.
"""

from __future__ import annotations

import logging
import os
from typing import Callable, Iterable

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'asv-autonomy[campaign]' (Dask distributed)"


def available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def default_jobs() -> int:
    """All cores of this machine (those this process may run on)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:       # not Linux
        return max(1, os.cpu_count() or 1)


def worker_index() -> int | None:
    """The index of the Dask worker this runs on, when it has an integer name (a LocalCluster's
    workers are named 0, 1, ...; ``dask worker --name``), else None (not on a worker, or a name
    that is no number): what gives each worker its own SITL instance (ports)."""
    try:
        from distributed import get_worker
        name = get_worker().name
    except (ImportError, ValueError):
        return None
    try:
        return int(str(name).rsplit("-", 1)[-1])
    except ValueError:
        return None


def run_tasks(tasks: list[dict], runner: Callable[[dict], dict], on_result: Callable[[dict], None], *,
              jobs: int | None = None, address: str | None = None, on_lost: Callable[[dict, BaseException], None]
              | None = None) -> int:
    """Run ``runner(task)`` for every task on the engine; ``on_result(record)`` in this process as
    each completes (in completion order).  A task the engine could not complete (its workers kept
    dying) goes to ``on_lost(task, exc)`` and is not recorded: a resumed campaign runs it again.
    Returns the number of tasks lost.  ``jobs`` = 1 without an address runs in this process."""
    jobs = default_jobs() if jobs is None else int(jobs)
    if not tasks:
        return 0
    if address is None and jobs <= 1:
        for t in tasks:
            on_result(runner(t))
        return 0
    if not available():
        raise RuntimeError(f"campaigns on more than one core run on Dask distributed: {INSTALL_HINT} "
                           "(or --jobs 1 to run them one after the other in this process)")
    import dask
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    for name in ("distributed", "tornado"):     # the engine's INFO lines would drown the progress bar
        if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
            logging.getLogger(name).setLevel(logging.WARNING)
    with dask.config.set({"distributed.worker.daemon": False,         # a run may start processes (the demo's simulator)
                          "distributed.scheduler.allowed-failures": 3,
                          "distributed.admin.tick.limit": "60s"}):    # a task is seconds of CPU: no GIL-hold warnings
        if address is None:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)   # any free port, loopback
            client = Client(cluster)
        else:
            client = Client(address)
        lost = 0
        try:
            futs = client.map(runner, tasks, key=[f"asv-task-{t['key']}-{i}" for i, t in enumerate(tasks)], pure=False)
            by_key = {f.key: t for f, t in zip(futs, tasks)}
            for fut in as_completed(futs):
                try:
                    rec = fut.result()
                except Exception as exc:           # KilledWorker, a scheduler lost: not a result
                    lost += 1
                    if on_lost is not None:
                        on_lost(by_key[fut.key], exc)
                    else:
                        log.error("task %s lost: %s", by_key[fut.key]["key"], exc)
                    continue
                finally:
                    fut.release()
                on_result(rec)
        except BaseException:
            # Ctrl-C / SIGTERM: the tasks not started are dropped with the client's futures
            client.cancel(futs) if "futs" in locals() else None
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return lost


def describe(address: str | None, jobs: int | None) -> str:
    return f"Dask cluster at {address}" if address else \
        f"{default_jobs() if jobs is None else jobs} local worker process(es) (Dask LocalCluster on 127.0.0.1)"


def tasks_of_shard(tasks: Iterable[dict], shard: tuple[int, int] | None) -> list[dict]:
    """The tasks of shard ``(i, n)``: every n-th from the i-th (machines splitting a campaign
    without a shared scheduler; ``bench safety --merge`` joins their results)."""
    tasks = list(tasks)
    if shard is None:
        return tasks
    i, n = shard
    return [t for k, t in enumerate(tasks) if k % n == i]


def parse_shard(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        i, n = (int(x) for x in str(text).split("/"))
    except ValueError:
        raise ValueError(f"--shard {text!r}: expected I/N, e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard {text!r}: expected 0 <= I < N")
    return i, n
