"""Where the study's worlds run: this process, a local process pool, or a Dask cluster.

A task is one world under every condition (`app.study.runner.run_world`); its result depends on
the task and the shared payload (config, conditions, classifier and recordings) only, never on
the process, the order or the executor, so a study gives the same numbers on one core, on K,
and on a cluster. Results come back in task order.

- `local`, jobs = 1: in this process.
- `local`, jobs > 1: a process pool (spawn: nothing of this process leaks into a worker); the
  payload travels once to each worker, a task is only its StudyTask. Ctrl-C terminates the
  workers at once (they ignore SIGINT themselves, so none prints a traceback).
- `dask:ADDRESS`: an existing `dask.distributed` scheduler (tcp://host:port, or a Client's
  address); the payload is scattered to every worker once. Needs the optional extra `study`.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from app.config import Config
from app.errors import UserError
from app.study.conditions import Condition
from app.study.runner import StudyAssets, StudyTask, WorldRuns, run_world


@dataclass(frozen=True, eq=False)
class Payload:
    """What every task shares."""

    config: Config
    conditions: tuple[Condition, ...]
    assets: StudyAssets


def run_task(task: StudyTask, payload: Payload) -> WorldRuns:
    """One world (module-level, so pools and clusters can import it)."""
    return run_world(
        task, config=payload.config, conditions=payload.conditions, assets=payload.assets
    )


@dataclass(frozen=True, slots=True)
class Executor:
    """kind "local" (jobs workers; 1 = in process) or "dask" (address)."""

    kind: str
    jobs: int = 1
    address: str = ""

    @staticmethod
    def parse(text: str, jobs: int | None) -> Executor:
        if jobs is not None and jobs < 1:
            raise UserError(f"study: --jobs expects 1 or more, got {jobs}")
        if text == "local":
            return Executor("local", jobs=jobs if jobs is not None else _cores())
        if text.startswith("dask:"):
            address = text[len("dask:") :]
            if not address:
                raise UserError("study: --executor dask:ADDRESS needs the scheduler's address")
            return Executor("dask", jobs=jobs or 0, address=address)
        raise UserError(f"study: --executor: expected local or dask:ADDRESS, got {text!r}")

    def describe(self) -> str:
        if self.kind == "dask":
            return f"dask scheduler {self.address}"
        return "this process" if self.jobs == 1 else f"{self.jobs} local processes"


def _cores() -> int:
    return max(1, min(multiprocessing.cpu_count(), 8))


def run_all(
    tasks: Sequence[StudyTask],
    payload: Payload,
    executor: Executor,
    *,
    on_done: Callable[[StudyTask, WorldRuns], None],
) -> list[WorldRuns]:
    """Every task; on_done(task, result) as each finishes (any order); returns the results in
    task order. An interrupt (KeyboardInterrupt) stops the workers at once; the tasks that
    on_done saw are the ones finished."""
    if executor.kind == "dask":
        return _run_dask(tasks, payload, executor.address, on_done)
    if executor.jobs == 1 or len(tasks) <= 1:
        results = []
        for task in tasks:
            result = run_task(task, payload)
            on_done(task, result)
            results.append(result)
        return results
    return _run_pool(tasks, payload, executor.jobs, on_done)


_worker_payload: Payload | None = None


def _start_worker(payload: Payload) -> None:
    """A pool worker's start: the payload once (not with every task); Ctrl-C is the parent's
    to handle (it terminates the pool), so a worker ignores it."""
    global _worker_payload
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_payload = payload


def _run_in_worker(item: tuple[int, StudyTask]) -> tuple[int, WorldRuns]:
    k, task = item
    assert _worker_payload is not None
    return k, run_task(task, _worker_payload)


def _run_pool(
    tasks: Sequence[StudyTask],
    payload: Payload,
    jobs: int,
    on_done: Callable[[StudyTask, WorldRuns], None],
) -> list[WorldRuns]:
    ctx = multiprocessing.get_context("spawn")
    out: dict[int, WorldRuns] = {}
    pool = ctx.Pool(min(jobs, len(tasks)), initializer=_start_worker, initargs=(payload,))
    try:
        for k, result in pool.imap_unordered(_run_in_worker, enumerate(tasks)):
            out[k] = result
            on_done(tasks[k], result)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    return [out[k] for k in range(len(tasks))]


def _run_dask(
    tasks: Sequence[StudyTask],
    payload: Payload,
    address: str,
    on_done: Callable[[StudyTask, WorldRuns], None],
) -> list[WorldRuns]:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise UserError(
            "study: --executor dask needs dask.distributed (pip install 'semg[study]')"
        ) from None
    try:
        client = Client(address, timeout=10, set_as_default=False)
    except (OSError, TimeoutError) as err:
        raise UserError(f"study: cannot reach the dask scheduler at {address}: {err}") from None
    try:
        shared: Any = client.scatter(payload, broadcast=True, hash=False)
        futures = client.map(run_task, list(tasks), payload=shared, pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        out: dict[int, WorldRuns] = {}
        for future in as_completed(futures, loop=client.loop):
            result = future.result()
            k = index[future.key]
            out[k] = result
            on_done(tasks[k], result)
        return [out[k] for k in range(len(tasks))]
    finally:
        client.close()
