"""Where tasks run: on Ray (``RayExecutor``) or one after another here (``SerialExecutor``).

Both take plain module-level functions and their (picklable) arguments and hand results
back as they finish, so a driver has one code path for a laptop and a cluster. A task that
raises comes back as its error text, never as an exception in the driver: one bad input must
not stop the others.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Finished:
    """A finished task: its id (from ``submit``), its value, or ``error`` (then value None)."""

    task_id: int
    value: Any = None
    error: str | None = None


class SerialExecutor:
    """Run each task in this process when its result is asked for (``next_finished``)."""

    name = "serial"
    workers = 1

    def __init__(self) -> None:
        self._queue: list[tuple[int, Callable[..., Any], tuple[Any, ...]]] = []
        self._next_id = 0

    def submit(self, fn: Callable[..., Any], *args: Any) -> int:
        """Queue ``fn(*args)``; returns its task id."""
        self._next_id += 1
        self._queue.append((self._next_id, fn, args))
        return self._next_id

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet handed back."""
        return len(self._queue)

    def next_finished(self) -> Finished:
        """Run the oldest queued task and return its outcome."""
        task_id, fn, args = self._queue.pop(0)
        try:
            return Finished(task_id, fn(*args))
        except Exception as err:  # a bug in a task: reported with the others' results
            return Finished(task_id, error=_describe(err))

    def cancel_all(self) -> None:
        """Drop every queued task."""
        self._queue.clear()


class RayExecutor:
    """Tasks as Ray tasks: ``cpus_per_task`` CPUs each (so a node runs cores/cpus tasks at
    once), re-run up to ``retries`` times when their worker process dies (killed, out of
    memory, node lost). An exception inside a task is not retried: it is that input's error.
    """

    name = "ray"

    def __init__(self, ray: Any, *, cpus_per_task: float = 1.0, retries: int = 3,
                 owns_session: bool = False) -> None:
        self.ray = ray
        self.owns_session = owns_session
        self.cpus_per_task = cpus_per_task
        self.retries = retries
        self._remote: dict[Callable[..., Any], Any] = {}
        self._pending: dict[Any, int] = {}
        self._next_id = 0

    @property
    def workers(self) -> int:
        """How many tasks the cluster runs at once (its CPUs over ``cpus_per_task``)."""
        cpus = self.ray.cluster_resources().get("CPU", 1.0)
        return max(1, int(cpus // self.cpus_per_task))

    def submit(self, fn: Callable[..., Any], *args: Any) -> int:
        """Start ``fn(*args)`` on the cluster; returns its task id."""
        remote = self._remote.get(fn)
        if remote is None:
            remote = self.ray.remote(fn).options(num_cpus=self.cpus_per_task,
                                                 max_retries=self.retries, retry_exceptions=False)
            self._remote[fn] = remote
        self._next_id += 1
        self._pending[remote.remote(*args)] = self._next_id
        return self._next_id

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet handed back."""
        return len(self._pending)

    def next_finished(self) -> Finished:
        """Wait for any task to finish and return its outcome."""
        ready, _ = self.ray.wait(list(self._pending), num_returns=1)
        ref = ready[0]
        task_id = self._pending.pop(ref)
        try:
            return Finished(task_id, self.ray.get(ref))
        except self.ray.exceptions.RayError as err:  # a task's bug, or its worker died too often
            cause = getattr(err, "cause", None)
            return Finished(task_id, error=_describe(cause) if isinstance(cause, BaseException)
                            else f"{type(err).__name__}: {str(err).strip().splitlines()[-1]}")

    def cancel_all(self) -> None:
        """Stop every pending task (its worker process is killed: a half-written output stays
        in its staging folder and is never taken for a finished one).

        A session this process opened (``owns_session``) is shut down instead: the cluster
        then kills every task of this driver's job. ``ray.cancel`` on a running task races
        its completion inside Ray's core worker (ray-project/ray#54798: a RAY_CHECK that
        aborts the driver with exit 1, seen in CI on Ctrl-C), so it is used only where the
        session is the caller's and must stay open.
        """
        if self.owns_session:
            self._pending.clear()
            self.ray.shutdown()
            return
        for ref in self._pending:
            self.ray.cancel(ref, force=True)
        self._pending.clear()


def _describe(err: BaseException) -> str:
    last = traceback.format_exception_only(type(err), err)[-1].strip()
    return last or type(err).__name__
