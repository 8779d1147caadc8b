"""Where benchmark pairs run: a local process pool, or a Dask distributed cluster.

``--executor local`` (the default) is a pool of spawned worker processes on this
machine. ``--executor tcp://HOST:PORT`` sends every (agent, episode) pair to the
Dask scheduler at that address; ``--executor dask-local`` starts a throw-away
cluster on 127.0.0.1 with ``--workers`` processes (handy to check a sweep before
sending it to a real cluster). Each pair is a pure function of its episode and
the config, so results are the same wherever a pair runs.

Dask distributed rather than Ray: it is pure Python and pip-installs in seconds,
its scheduler and workers start from the command line with no daemon or object
store, and its futures map one to one onto the pool's unordered map.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar

J = TypeVar("J")

Task = Callable[[Any], Any]
Init = Callable[..., None]


class Executor(Protocol):
    def map_unordered(
        self, task: Task, jobs: Sequence[Any], init: Init, init_args: tuple[Any, ...]
    ) -> Iterator[Any]: ...


class LocalExecutor:
    """Spawned worker processes on this machine (one process when ``workers`` is 1)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def map_unordered(
        self, task: Task, jobs: Sequence[Any], init: Init, init_args: tuple[Any, ...]
    ) -> Iterator[Any]:
        if self.workers == 1 or len(jobs) <= 1:
            init(*init_args)
            for job in jobs:
                yield task(job)
            return
        ctx = mp.get_context("spawn")
        with ctx.Pool(self.workers, initializer=init, initargs=init_args) as pool:
            yield from pool.imap_unordered(task, jobs, chunksize=1)


def _dask_task(task: Task, job: Any, init: Init, init_args: tuple[Any, ...]) -> Any:
    init(*init_args)
    return task(job)


class DaskExecutor:
    """Pairs as Dask futures on the scheduler at ``address`` (or a local loopback cluster)."""

    def __init__(self, address: str | None, workers: int = 2) -> None:
        try:
            import distributed
        except ImportError as exc:
            raise ValueError(
                "--executor: the Dask executor needs `pip install 'home-emergency[distributed]'`"
            ) from exc
        self._distributed = distributed
        self.address = address
        self.workers = workers

    def map_unordered(
        self, task: Task, jobs: Sequence[Any], init: Init, init_args: tuple[Any, ...]
    ) -> Iterator[Any]:
        d = self._distributed
        cluster = None
        if self.address is None:
            cluster = d.LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,
            )
            client = d.Client(cluster)
        else:
            try:
                client = d.Client(self.address, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise ValueError(
                    f"--executor: no Dask scheduler at {self.address} ({exc})"
                ) from exc
        try:
            # One pair per task and no retries: a failing pair is an error row, never rerun.
            futures = [
                client.submit(_dask_task, task, job, init, init_args, pure=False, retries=0)
                for job in jobs
            ]
            for fut in d.as_completed(futures):
                yield fut.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def make_executor(spec: str, workers: int) -> Executor:
    """The executor an ``--executor`` value names."""
    if spec == "local":
        return LocalExecutor(workers)
    if spec == "dask-local":
        return DaskExecutor(None, workers)
    if spec.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        return DaskExecutor(spec, workers)
    raise ValueError(
        f"--executor: expected 'local', 'dask-local' or a scheduler address such as "
        f"tcp://127.0.0.1:8786, got {spec!r}"
    )
