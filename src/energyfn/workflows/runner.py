"""Where the screen's tasks run: in-process, or on Dask (a LocalCluster of K workers, or an
existing scheduler), chunked so that each Dask task holds about ``CHUNK_SECONDS`` of work.
Results arrive in the calling process as they complete; they do not depend on the number
of workers or the order of completion."""

from __future__ import annotations

from ..errors import ParameterError



# measured on this 2-core machine: a 2-worker LocalCluster starts in 0.7 s and each worker's
# first task pays 0.7 s more (imports, model build); benchmarks/bench_screen.py
DASK_OVERHEAD = 1.4         # s
CHUNK_SECONDS = 2.0         # work per Dask task, at least one contingency


def run(fn, tasks, workers: int, scheduler: str | None, on_result, chunk: int = 4):
    """Run ``fn(*task)`` for every task; ``on_result(task, result)`` in the calling process,
    as results arrive. On a given ``scheduler`` always on Dask; with ``workers > 1`` the
    first two tasks run in-process and the rest go to a LocalCluster only if their
    estimated in-process time (the second task's) exceeds what the cluster would save:
    remaining x t > DASK_OVERHEAD x workers / (workers - 1)."""
    import time

    if not tasks:
        return
    tasks = list(tasks)
    if scheduler is None:
        k = 0
        while k < len(tasks):
            t0 = time.perf_counter()
            on_result(tasks[k], fn(*tasks[k]))
            k += 1
            rest, dt = len(tasks) - k, time.perf_counter() - t0
            if workers > 1 and k >= 2 and rest * dt > DASK_OVERHEAD * workers / (workers - 1):
                break
        tasks = tasks[k:]
        if not tasks:
            return
        # a chunk amortises Dask's per-task cost over about CHUNK_SECONDS of work; slow tasks
        # go one by one, so results (and the resumable store) do not wait for a whole chunk
        # (four ACTIVSg2000 contingencies were 10 minutes)
        chunk = max(1, min(chunk, int(CHUNK_SECONDS / max(dt, 1e-9))))
    run_dask(fn, tasks, workers, scheduler, on_result, chunk)


def run_dask(fn, tasks, workers, scheduler, on_result, chunk):
    import logging
    import warnings

    from dask.distributed import LocalCluster, as_completed

    cluster = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # Dask's start-up notes are not ours
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
        client = connect(scheduler if scheduler is not None else cluster)
    try:
        groups = [tasks[i:i + chunk] for i in range(0, len(tasks), chunk)]
        futs = {client.submit(run_chunk, fn, g, pure=False, retries=2): g for g in groups}
        for fut in as_completed(futs):
            for t, res in zip(futs[fut], fut.result()):
                on_result(t, res)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


SCHEDULER_TIMEOUT = "10s"


def connect(address):
    """A Dask client; an unreachable scheduler is a ParameterError naming it, after
    SCHEDULER_TIMEOUT rather than Dask's default."""
    from dask.distributed import Client

    if not isinstance(address, str):
        return Client(address)
    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise ParameterError(f"--scheduler {address}: cannot connect within "
                             f"{SCHEDULER_TIMEOUT} ({type(exc).__name__})") from None


def run_chunk(fn, group):
    return [fn(*t) for t in group]
