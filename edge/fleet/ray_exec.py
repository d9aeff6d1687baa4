"""The executor adapter over Ray: the only module that imports ray (lazily, at start).

One Ray actor per worker, each holding a :class:`~edge.fleet.work.RangeWorker` (so one
pipeline per worker process), ``num_cpus`` = the config's ``stereo.threads``, and as many
Numba threads (``NUMBA_NUM_THREADS`` in the actor's environment). Each actor is
given one range at a time; a finished range is handed to ``on_result`` in the driver as soon
as it arrives. A worker process that dies (SIGKILL, OOM) is restarted by Ray
(``max_restarts``) and its range is retried (``max_task_retries``), so the job finishes
while the cluster has a worker; a range that fails in Python (bad input) is not retried and
ends the job with a FleetError after the running ranges have come back.

``address``: None starts a local Ray instance on loopback (no dashboard) with ``workers``
x ``threads`` CPUs and shuts it down at the end; ``"auto"`` or ``"ray://host:10001"`` joins
an existing cluster, which is left running.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from edge.core.errors import FleetError
from edge.fleet.work import RangeResult, RangeTask, RangeWorker

RETRIES = 3  # restarts of a dead worker and retries of its range


def _ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise FleetError("cluster", "ray is not installed: pip install 'auv-edge[fleet]'") from exc
    return ray


class RayExecutor:
    """``with RayExecutor(workers, threads) as ex: ex.run(tasks, on_result)``."""

    def __init__(
        self,
        workers: int,
        threads: int = 1,
        address: str | None = None,
        *,
        init_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.threads, self.address = workers, threads, address
        self.init_kwargs = dict(init_kwargs or {})
        self.actors: list[Any] = []
        self._own = False

    def __enter__(self) -> RayExecutor:
        ray = _ray()
        if not ray.is_initialized():
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                kw.update(num_cpus=self.workers * self.threads, _node_ip_address="127.0.0.1")
            else:
                kw["address"] = self.address
            kw.update(self.init_kwargs)
            try:
                ray.init(**kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:  # no cluster there
                raise FleetError("cluster", f"{self.address or 'local'}: {exc}") from exc
            self._own = True
        # the Numba kernels take every core by default (stereo.threads sizes only the ONNX
        # sessions): a worker's process gets its own share, or the workers oversubscribe
        env = {"NUMBA_NUM_THREADS": str(self.threads)}
        actor = ray.remote(
            num_cpus=self.threads,
            max_restarts=RETRIES,
            max_task_retries=RETRIES,
            runtime_env={"env_vars": env},
        )(RangeWorker)
        self.actors = [actor.remote() for _ in range(self.workers)]
        return self

    def pids(self) -> list[int]:
        """Each worker's process id (as it is now: a restarted worker has a new one)."""
        ray = _ray()
        return [int(p) for p in ray.get([a.pid.remote() for a in self.actors])]

    def run(self, tasks: Sequence[RangeTask], on_result: Callable[[RangeResult], None]) -> None:
        """Every task once (retried by Ray when its worker dies); FleetError on a failure."""
        ray = _ray()
        todo = list(reversed(tasks))
        running: dict[Any, tuple[Any, RangeTask]] = {}
        idle = list(self.actors)
        failure: tuple[str, Exception] | None = None
        while todo or running:
            while idle and todo and failure is None:
                a, t = idle.pop(), todo.pop()
                running[a.process.remote(t)] = (a, t)
            if not running:
                break
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                a, t = running.pop(ref)
                idle.append(a)
                try:
                    on_result(ray.get(ref))
                except ray.exceptions.RayError as err:
                    failure = failure or (t.range.key, err)
        if failure is not None:
            key, error = failure
            cause = getattr(error, "cause", None) or error
            raise FleetError(key, f"{type(cause).__name__}: {cause}") from error

    def __exit__(self, *exc: object) -> None:
        ray = _ray()
        for a in self.actors:
            try:
                ray.kill(a)
            except Exception:  # already gone: nothing to end
                pass
        self.actors = []
        if self._own:
            ray.shutdown()
            self._own = False


__all__ = ["RETRIES", "RayExecutor"]
