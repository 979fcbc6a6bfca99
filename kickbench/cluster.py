"""CPU trials on a Dask cluster (`kickbench run --scheduler tcp://HOST:PORT` or
`--cluster local[:N]`): the optional extra kickbench[dask]. Imported only when one of
those flags is given, so a default run never imports dask.

The client process (the one running `kickbench run`) alone writes trials.csv and
run.json, exactly as with the local process pool: the workers only compute rows
(kickbench.runner.run_cell) and send them back. At most WINDOW_PER_JOB trials per
worker thread are in flight; more are submitted as they finish. Every trial is
submitted with retries=1 (an exception in the task runs it once more); a worker that
dies mid-trial gets its trial rescheduled by the scheduler, and a trial whose workers
die `distributed.scheduler.allowed-failures` + 1 times (default 4) comes back as
KilledWorker and becomes a failed row (WorkerDied). A run refuses workers whose
kickbench or engine versions differ from the client's (ClusterError: one line, exit 2).
"""
from __future__ import annotations

import time
import uuid
from contextlib import contextmanager
from typing import Iterator

from .results import ResultsError

WAIT_FOR_WORKERS_S = 60.0  # --scheduler: how long to wait for the first worker
POLL_S = 0.01  # the client's wait for finished trials (also how often it looks at a stop request)


class ClusterError(ResultsError):
    """The cluster cannot run this benchmark (no dask, no workers, versions differ, lost scheduler)."""


def parse_cluster(spec: str) -> int:
    """`local` -> os.cpu_count(), `local:N` -> N (N >= 1)."""
    import os
    head, _, n = spec.partition(":")
    if head != "local" or (n and not n.isdigit()) or (n and int(n) < 1):
        raise ClusterError(f"--cluster {spec!r}: expected local or local:N (N worker processes, N >= 1)")
    return int(n) if n else (os.cpu_count() or 1)


def worker_versions(backends: list[str], engine_versions) -> dict:
    """What a worker reports (run on each worker by client.run): its kickbench and engine
    versions (`engine_versions`: kickbench.runner's, passed in: this module imports no
    runner), which must equal the client's, and where it runs."""
    import os
    import platform
    from .results import kickbench_version
    return dict(kickbench=kickbench_version(), engines=engine_versions(backends), python=platform.python_version(),
                node=platform.node(), pid=os.getpid())


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterError("--scheduler / --cluster need Dask: pip install 'kickbench[dask]'") from None
    return distributed


@contextmanager
def connect(scheduler: str | None, local_workers: int | None) -> Iterator:
    """A distributed.Client on `scheduler` (an address) or on a LocalCluster of
    `local_workers` worker processes of one thread each; closed (and the local cluster
    shut down) on exit."""
    distributed = _import_distributed()
    import logging
    cluster = None
    try:
        if scheduler is None:
            import dask
            # a trial is one busy Python thread: the workers' statistical profiler (a stack sample
            # every 10 ms) only takes CPU from it (workers started by hand: docs/cluster.md)
            dask.config.set({"distributed.worker.profile.enabled": False})
            # The worker processes start with SIGINT ignored (inherited): a terminal's Ctrl-C reaches
            # the whole process group, and the client decides (as the local pool's workers do).
            import signal
            import threading
            main = threading.current_thread() is threading.main_thread()
            old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
            try:
                cluster = distributed.LocalCluster(n_workers=local_workers, threads_per_worker=1, processes=True,
                                                   dashboard_address=None, silence_logs=logging.ERROR)
            finally:
                if main:
                    signal.signal(signal.SIGINT, old)
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as e:
                raise ClusterError(f"--scheduler {scheduler}: cannot connect: {e}") from None
        try:
            if scheduler is not None:
                try:
                    client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
                except TimeoutError:
                    raise ClusterError(f"--scheduler {scheduler}: no worker joined in {WAIT_FOR_WORKERS_S:.0f} s "
                                       "(start some: docs/cluster.md)") from None
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def check_workers(client, backends: list[str], kickbench: str, engines: dict[str, str], engine_versions) -> dict:
    """The versions every worker reports, {address: worker_versions()}; ClusterError when
    one differs from the client's kickbench or engine versions."""
    reported = client.run(worker_versions, backends, engine_versions)
    for addr, v in sorted(reported.items()):
        if v["kickbench"] != kickbench:
            raise ClusterError(f"worker {addr} ({v['node']}) runs kickbench {v['kickbench']}, this client "
                               f"{kickbench}: install the same kickbench on every worker")
        for b in backends:
            if v["engines"].get(b) != engines.get(b):
                raise ClusterError(f"worker {addr} ({v['node']}) has {b} {v['engines'].get(b)!r}, this client "
                                   f"{engines.get(b)!r}: install the same engine version on every worker")
    return reported


def _trial(run_cell, engine_versions, sc, cell, stamp, expect: dict, stop_name: str):
    """One trial on a worker: None when the run is stopping (start nothing), a
    ('mismatch', versions) pair when this worker's versions differ from the client's
    (a worker that joined after the check), else the row."""
    mine = _MINE.get(tuple(sorted(expect["engines"])))
    if mine is None:
        mine = _MINE[tuple(sorted(expect["engines"]))] = worker_versions(sorted(expect["engines"]), engine_versions)
    if mine["kickbench"] != expect["kickbench"] or any(mine["engines"].get(b) != v for b, v in expect["engines"].items()):
        return ("mismatch", mine)
    if stop_name in _STOPPED:
        return None
    return run_cell(sc, cell, stamp)


_MINE: dict = {}  # in a worker: its versions, once per set of backends
_STOPPED: set = set()  # in a worker: the runs that asked to stop (client.run(_stop_run, name) on each worker)


def _stop_run(name: str) -> None:
    _STOPPED.add(name)


def run_on_cluster(client, sc, todo: list, stamp: dict, finish, stop, expect: dict, window_per_thread: int,
                   run_cell, engine_versions, failed_row) -> None:
    """Run `todo` (runner.Cell) on the cluster, at most `window_per_thread` x (worker
    threads) in flight; `finish(row)` in this process for each row, in the order
    they finish. A stop request starts nothing more (client.run tells each worker)
    and waits for the running trials; a second one cancels them. Each cell gives one
    row, whatever the retries. `run_cell`, `engine_versions`, `failed_row(sc, cell, stamp,
    error)`: kickbench.runner's, passed in (this module imports no runner)."""
    distributed = _import_distributed()
    stop_name = f"kickbench-stop-{uuid.uuid4().hex}"
    queue = list(enumerate(todo))[::-1]  # popped from the end: todo's order
    pending: dict = {}
    seen: set[int] = set()
    ac = distributed.as_completed()
    stopping = False

    no_workers_since = [None]

    def window() -> int:
        threads = sum(client.nthreads().values())
        if threads:
            no_workers_since[0] = None
        elif no_workers_since[0] is None:
            no_workers_since[0] = time.monotonic()
        elif time.monotonic() - no_workers_since[0] > WAIT_FOR_WORKERS_S:  # never a hang
            raise ClusterError(f"the cluster has had no worker for {WAIT_FOR_WORKERS_S:.0f} s: the rows so far are "
                               "kept; run the same command again (with workers) to resume")
        return window_per_thread * max(threads, 1)

    def submit(i, c):
        f = client.submit(_trial, run_cell, engine_versions, sc, c, stamp, expect, stop_name, pure=False, retries=1,
                          key=f"kickbench-trial-{c.backend}-{c.case}-{c.placement}-{c.trial}-{uuid.uuid4().hex[:8]}")
        pending[f] = (i, c)
        ac.add(f)

    try:
        limit, checked = window(), time.monotonic()
        while queue or pending:
            if stop.requested and not stopping:
                stopping = True
                try:  # every worker: start nothing more of this run (no round trip per trial)
                    client.run(_stop_run, stop_name)
                except Exception:  # noqa: BLE001 - a worker gone meanwhile: its trials are cancelled below
                    pass
                if stop.count > 1:
                    break
            if stop.count > 1:
                break
            if time.monotonic() - checked > 5.0:  # workers join and leave (dask-jobqueue, a killed worker)
                limit, checked = window(), time.monotonic()
            while queue and len(pending) < limit and not stopping:
                submit(*queue.pop())
            if not ac.has_ready():
                time.sleep(POLL_S)
                continue
            for f in ac.next_batch(block=False):
                if f not in pending:
                    continue
                i, c = pending.pop(f)
                if i in seen:
                    continue
                if f.status == "cancelled":
                    if stopping:
                        continue
                    raise ClusterError(f"the scheduler cancelled trial {c.key()} (scheduler lost or restarted?)")
                exc = f.exception() if f.status == "error" else None
                if exc is not None:
                    seen.add(i)
                    name = type(exc).__name__
                    if name == "KilledWorker":  # its workers died allowed-failures + 1 times
                        finish(failed_row(sc, c, stamp, f"WorkerDied: {name}: {exc}"))
                    else:
                        finish(failed_row(sc, c, stamp, f"{name}: {exc} (on a Dask worker, after one retry)"))
                    continue
                result = f.result()
                if isinstance(result, tuple) and result and result[0] == "mismatch":
                    v = result[1]
                    raise ClusterError(f"worker on {v['node']} (pid {v['pid']}) runs kickbench {v['kickbench']} "
                                       f"with {v['engines']}, this client {expect['kickbench']} with "
                                       f"{expect['engines']}: install the same versions on every worker")
                if result is None:
                    if not stopping:  # cannot happen: the event is this run's
                        queue.append((i, c))
                    continue
                seen.add(i)
                finish(result)
    finally:
        left = list(pending)
        if left:
            try:
                client.cancel(left, force=True)
            except Exception:  # noqa: BLE001 - the scheduler may be gone
                pass

