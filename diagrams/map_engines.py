"""Where a recovery map's runs are simulated: this process, local worker processes, or
a Dask cluster. Each takes `MapRun`s (plain data) and returns their rows in the runs'
order, whatever order the workers finish in, so the map's files do not depend on the
engine or the number of workers.

Worker processes are started with multiprocessing's "spawn" context: pydrake and fork
do not mix (a forked child inherits the parent's threads' locks), and each worker builds
its own Diagrams (they do not pickle). A Diagram of Python systems is not freed when
dropped (pydrake keeps each system's bound callbacks alive: about 25-30 MB a run), so
the worker processes are replaced after RUNS_PER_WORKER runs each (a new pool for each
chunk of workers x RUNS_PER_WORKER runs: ProcessPoolExecutor's max_tasks_per_child
hangs with the "spawn" context on Python 3.11.7 and 3.12.1), and a map of more runs
than that runs in worker processes even with one worker.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Dict, List, Optional, cast

from balance_mpc.diagrams.map_runs import MapRun, run_one
from balance_mpc.models.errors import ParameterError, require

ENGINES = ("local", "dask")
RUNS_PER_WORKER = 20  # runs a worker process simulates before it is replaced


class LocalEngine:
    """Runs in this process (one worker, at most RUNS_PER_WORKER runs) or in pools of
    spawned worker processes, a new pool every workers x RUNS_PER_WORKER runs."""

    def __init__(self, workers: int):
        self._workers = workers

    def __enter__(self) -> "LocalEngine":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def run(self, runs: List[MapRun], tick: Callable[[int], None]) -> List[Dict]:
        """The rows of `runs`, in their order; tick(done) after each."""
        if self._workers == 1 and len(runs) <= RUNS_PER_WORKER:
            rows = []
            for run in runs:
                rows.append(run_one(run))
                tick(len(rows))
            return rows
        out: List[Optional[Dict]] = [None] * len(runs)
        done = 0
        chunk = self._workers * RUNS_PER_WORKER
        for start in range(0, len(runs), chunk):
            with ProcessPoolExecutor(max_workers=self._workers,
                                     mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(run_one, run): k
                           for k, run in enumerate(runs[start:start + chunk], start)}
                for f in as_completed(futures):
                    out[futures[f]] = f.result()
                    done += 1
                    tick(done)
        return cast(List[Dict], out)  # every index filled


class DaskEngine:
    """Runs on a Dask cluster: a running scheduler at `address`, or a LocalCluster of
    `workers` single-threaded worker processes (the `map-cluster` extra)."""

    def __init__(self, workers: int, address: Optional[str] = None):
        self._workers = workers
        self._address = address
        self._cluster: Any = None
        self._client: Any = None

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
        return cast(List[Dict], out)  # every index filled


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
