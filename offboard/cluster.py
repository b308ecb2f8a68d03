"""Where batch simulations run: in this process, or in chunks on a Dask distributed cluster (`--scheduler`).

A job is one `mock_autopilot.batch.run_batch` call: a scenario, the law of each run, the runs' parameters and
optionally each run's controller settings. In-process a job is one batch; on a cluster it is cut into chunks of at
most `chunk_runs` runs (and at least two chunks per worker), one task each, and the chunks' per-run metrics are
put back in run order. A run's result depends only on its own parameters and seed (every random process of a run
is seeded per run, nothing is drawn per batch), so the per-run numbers do not depend on the chunking or on where a
chunk ran (tested to 1e-12).

`--scheduler local` starts a LocalCluster on this machine (one single-threaded worker process per core);
`--scheduler tcp://HOST:8786` uses a running `dask-scheduler` whose `dask-worker`s have this package installed
(start them with OFFBOARD_JIT=1 so they compile the kernels; a LocalCluster's workers compile as this process).
Dask is an optional extra: `pip install ".[cluster]"`.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import numpy as np

DEFAULT_CHUNK_RUNS = 256     # most runs per task (fewer when that leaves workers idle)


class ClusterError(Exception):
    """A one-line error of the cluster path (no Dask, no scheduler at that address, a failed task)."""


@dataclass
class Job:
    """One batch: runs i = 0..n-1 fly laws[i] with params row i (and controllers[i] if given)."""
    scenario: Any                           # mock_autopilot.settings.Scenario
    laws: Sequence[str]
    params: Any                             # mock_autopilot.batch.BatchParameters
    controllers: Optional[Sequence] = None  # ControllerSettings per run, or None: the scenario's

    @property
    def n(self) -> int:
        return int(self.params.n)


def fly_chunk(scenario, laws, params, controllers, progress=None) -> dict[str, np.ndarray]:
    """Per-run metrics (`BatchResult.metrics`) of one batch; what a cluster task runs."""
    from mock_autopilot.batch import run_batch   # the bundled vehicle, only where simulating
    return run_batch(scenario, list(laws), params, progress=progress,
                     controllers=None if controllers is None else list(controllers)).metrics()


def chunks(n: int, chunk_runs: int) -> list[tuple[int, int]]:
    """[start, stop) ranges covering 0..n in order, each at most chunk_runs long and of near-equal size."""
    if n <= 0:
        return []
    k = max(1, math.ceil(n / max(1, chunk_runs)))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def merge(parts: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Chunks' per-run metrics, in order, as one dict of arrays."""
    return {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}


class Runner:
    """Runs jobs in this process (scheduler None) or on a Dask cluster ('local' or an address)."""

    def __init__(self, scheduler: str | None = None, chunk_runs: int = DEFAULT_CHUNK_RUNS) -> None:
        self.scheduler, self.chunk_runs = scheduler, int(chunk_runs)
        self._client: Any = None          # a dask.distributed Client and LocalCluster once connected
        self._cluster: Any = None
        if scheduler is not None:
            self._connect(scheduler)

    def _connect(self, scheduler: str) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ClusterError("--scheduler needs Dask distributed: pip install \"offboard-smcdo[cluster]\" "
                               "(or pip install \"dask[distributed]\")") from None
        import logging
        try:
            if scheduler == "local":
                from . import jit   # the workers compile (or not) as this process does
                self._cluster = LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=logging.ERROR,
                                             env={"OFFBOARD_JIT": "1" if jit.COMPILED else "0"})
                self._client = Client(self._cluster)
            else:
                self._client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            self.close()
            raise ClusterError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there "
                               f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); start one "
                               "with dask-scheduler, or use --scheduler local") from None

    @property
    def workers(self) -> int:
        if self._client is None:
            return 1
        return max(1, len(self._client.scheduler_info().get("workers", {})))

    def describe(self) -> str:
        if self._client is None:
            return "in-process"
        where = "LocalCluster" if self._cluster is not None else self.scheduler
        return f"Dask {where}, {self.workers} workers, chunks of <= {self.chunk_runs} runs"

    def run(self, jobs: Sequence[Job], progress: Callable[[float], None] | None = None
            ) -> list[dict[str, np.ndarray]]:
        """Per-run metrics of each job, in job order. progress(fraction done) is called now and then."""
        if self._client is None:
            return self._run_here(jobs, progress)
        return self._run_cluster(jobs, progress)

    def _run_here(self, jobs, progress):
        total = sum(j.n for j in jobs) or 1
        done, out = 0, []
        for job in jobs:
            def tick(d: int, t: int, base: int = done, n: int = job.n) -> None:
                if progress is not None:
                    progress((base + n * d / t) / total)
            out.append(fly_chunk(job.scenario, job.laws, job.params, job.controllers, tick))
            done += job.n
        return out

    def _run_cluster(self, jobs, progress):
        from dask.distributed import as_completed
        client = self._client
        futures, where = [], {}
        # chunks of at most chunk_runs, and at least two per worker when the jobs are small (load balance)
        size = max(1, min(self.chunk_runs, math.ceil(sum(j.n for j in jobs) / (2 * self.workers))))
        for j, job in enumerate(jobs):
            scenario = job.scenario   # a few kB pickled into each task (a scatter per call raced its own release)
            for c, (a, b) in enumerate(chunks(job.n, size)):
                ctrls = None if job.controllers is None else list(job.controllers[a:b])
                fut = client.submit(fly_chunk, scenario, list(job.laws[a:b]), job.params.subset(slice(a, b)), ctrls,
                                    pure=False)
                futures.append(fut)
                where[fut.key] = (j, c, b - a)
        total = sum(j.n for j in jobs) or 1
        parts: dict[int, dict[int, dict]] = {j: {} for j in range(len(jobs))}
        done = 0
        try:
            for fut in as_completed(futures):
                j, c, size = where[fut.key]
                parts[j][c] = fut.result()
                done += size
                if progress is not None:
                    progress(done / total)
        except Exception as exc:   # a task failed on a worker: one line, the worker's exception
            for fut in futures:
                fut.cancel()
            raise ClusterError(f"a cluster task failed: {type(exc).__name__}: {exc}") from None
        return [merge([parts[j][c] for c in sorted(parts[j])]) for j in range(len(jobs))]

    def close(self) -> None:
        for obj in (self._client, self._cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:   # closing a half-started cluster: nothing left to do
                    pass
        self._client = self._cluster = None

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
