"""Where the stages' independent work runs: in this process, on a local process pool, or as Ray tasks.

Every engine takes a top-level function and its (picklable) arguments and gives back a
:class:`concurrent.futures.Future`; ``width`` is how many tasks it runs at once, which is how
many the stages keep in flight. The stages never depend on which engine ran a task: each task's
randomness comes from its own keys (:func:`artiaug.stages.seeded_rng`), and a sample attempt runs
its linear algebra on one thread wherever it runs (a BLAS sums in another order on another number
of threads, and the last bits of a vertex differ), so the same seed gives the same assets, bit for
bit, on any engine and any number of workers.

Ray is an optional extra (``pip install 'artiaug[ray]'``). Its tasks write into the output and
work folders themselves, so on a cluster those folders must be on a filesystem every node sees.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Protocol

from artiaug.errors import ArtiaugError


class Engine(Protocol):
    """Runs tasks; see the module docstring."""

    width: int

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future: ...

    def close(self, abort: bool = False) -> None:
        """Let the workers go once their tasks are done; with ``abort`` (an interrupt), stop them now."""


class Inline:
    """Each task runs in this process when it is submitted (one at a time)."""

    width = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:  # handed to whoever reads the future, as a pool would
            future.set_exception(exc)
        return future

    def close(self, abort: bool = False) -> None:
        pass


class Pool:
    """A local pool of ``jobs`` worker processes (spawned)."""

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ArtiaugError(f"{jobs} jobs", element="--jobs", fix="use --jobs 1 or more")
        self.width = jobs
        self._pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self._pool.submit(fn, *args)

    def close(self, abort: bool = False) -> None:
        if abort:  # an interrupt: the running attempts are redone by the next run
            for worker in multiprocessing.active_children():
                worker.terminate()
        self._pool.shutdown(wait=not abort, cancel_futures=True)


class RayEngine:
    """Ray tasks, one CPU each: a local Ray runtime of ``cpus`` CPUs (every core when None) where
    ``address`` is None, else the cluster at ``address`` (``auto``: the one this machine belongs to)."""

    def __init__(self, address: str | None = None, cpus: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ArtiaugError("Ray is not installed", element="--ray",
                               fix="pip install 'artiaug[ray]', or use --jobs for a local process pool") from None
        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            if address is None:
                ray.init(num_cpus=cpus or os.cpu_count(), include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        self.width = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(num_cpus=1, max_retries=0)(fn)
        return remote.remote(*args).future()

    def close(self, abort: bool = False) -> None:
        if self._owned:  # stops this runtime's workers, running or not
            self._ray.shutdown()


def engine(jobs: int = 1, ray: bool = False, address: str | None = None) -> Engine:
    """The engine the options ask for: with ``ray``, Ray tasks on the cluster at ``address``, or without
    one on a local runtime of ``jobs`` CPUs where ``jobs`` > 1, else of every core; else a pool of
    ``jobs`` workers, else this process."""
    if address is not None and not ray:
        raise ArtiaugError(f"--ray-address {address} without --ray", element="--ray-address",
                           fix="add --ray, or leave the address out")
    if ray:
        return RayEngine(address, jobs if jobs > 1 else None)
    return Pool(jobs) if jobs > 1 else Inline()
