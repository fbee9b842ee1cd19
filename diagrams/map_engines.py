"""Where a recovery map's runs are simulated: this process, local worker processes, or
a Dask cluster. Each takes `MapRun`s (plain data) and returns their rows in the runs'
order, whatever order the workers finish in, so the map's files do not depend on the
engine or the number of workers.

Worker processes are started with multiprocessing's "spawn" context: pydrake and fork
do not mix (a forked child inherits the parent's threads' locks), and each worker builds
its own Diagrams (they do not pickle). A Diagram of Python systems is not freed when
dropped (pydrake keeps each system's bound callbacks alive: about 25-30 MB a run), so a
worker process is replaced after RUNS_PER_WORKER runs, and a map of more runs than that
runs in a worker process even with one worker.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Dict, List, Optional

from balance_mpc.diagrams.map_runs import MapRun, run_one
from balance_mpc.models.errors import ParameterError, require

ENGINES = ("local", "dask")
RUNS_PER_WORKER = 20  # runs a worker process simulates before it is replaced


class LocalEngine:
    """Runs in this process (one worker, at most RUNS_PER_WORKER runs) or in a pool of
    spawned worker processes, each replaced after RUNS_PER_WORKER runs."""

    def __init__(self, workers: int):
        self._workers = workers
        self._pool: Optional[ProcessPoolExecutor] = None

    def __enter__(self) -> "LocalEngine":
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, runs: List[MapRun], tick: Callable[[int], None]) -> List[Dict]:
        """The rows of `runs`, in their order; tick(done) after each."""
        if self._pool is None and self._workers == 1 and len(runs) <= RUNS_PER_WORKER:
            rows = []
            for run in runs:
                rows.append(run_one(run))
                tick(len(rows))
            return rows
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self._workers, mp_context=multiprocessing.get_context("spawn"),
                max_tasks_per_child=RUNS_PER_WORKER)
        futures = {self._pool.submit(run_one, run): k for k, run in enumerate(runs)}
        out: List[Optional[Dict]] = [None] * len(runs)
        for done, f in enumerate(as_completed(futures), 1):
            out[futures[f]] = f.result()
            tick(done)
        return out


class DaskEngine:
    """Runs on a Dask cluster: a running scheduler at `address`, or a LocalCluster of
    `workers` single-threaded worker processes (the `map-cluster` extra)."""

    def __init__(self, workers: int, address: Optional[str] = None):
        self._workers = workers
        self._address = address
        self._cluster = self._client = None

    def __enter__(self) -> "DaskEngine":
        from dask.distributed import Client, LocalCluster
        if self._address is None:
            self._cluster = LocalCluster(n_workers=self._workers, threads_per_worker=1,
                                         processes=True, dashboard_address=None)
            self._client = Client(self._cluster)
        else:
            self._client = Client(self._address)
        return self

    def __exit__(self, *exc) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def run(self, runs: List[MapRun], tick: Callable[[int], None]) -> List[Dict]:
        """The rows of `runs`, in their order; tick(done) after each."""
        from dask.distributed import as_completed as dask_completed
        futures = [self._client.submit(run_one, run, pure=False) for run in runs]
        index = {f.key: k for k, f in enumerate(futures)}
        out: List[Optional[Dict]] = [None] * len(runs)
        for done, f in enumerate(dask_completed(futures), 1):
            out[index[f.key]] = f.result()
            tick(done)
        return out


def make_engine(name: str, workers: int, **options):
    """The engine called `name` (one of ENGINES) with `workers` workers."""
    require(name in ENGINES, "engine", name, f"one of {ENGINES}")
    if name == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError as e:
            raise ParameterError(
                f"engine = 'dask' is not allowed here: it needs the map-cluster extra "
                f"(pip install 'balance-mpc[map-cluster]'): {e}") from None
        return DaskEngine(workers, **options)
    require(not options, "engine_options", options, "empty for the local engine")
    return LocalEngine(workers)
