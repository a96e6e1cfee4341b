"""Where a campaign's runs fly (composition: processes, a Dask cluster): a local process pool (all cores
by default), a Dask LocalCluster (``--dask local``) or an existing Dask cluster (``--dask tcp://...``).
docs/campaigns.md ("Running").

Every backend runs ``run_task`` on one task dict at a time and yields ``(task, row or None, error)`` as
runs finish, in any order; the caller appends the rows. Workers ignore SIGINT. Ctrl-C is the parent's,
counted by the caller and read through ``interrupts()``: at 1 no new runs start, the running ones finish
and are yielded, and the backend returns; on KeyboardInterrupt (the caller raises it at the second) the
workers are ended at once. PX4 runs get one PX4 instance number per worker (``--vehicle px4``, local pool
only).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from offboard.errors import OffboardError

Outcome = tuple[Mapping[str, Any], dict[str, Any] | None, str | None]
POLL_S = 0.2  # how often a waiting backend looks at ``interrupts()`` (a signal handler cannot wake it)


def _never() -> int:
    return 0


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One run, in whatever process it lands: the task's keys + conditions + the measured row."""
    if task["vehicle"] == "px4":
        from offboard.campaign.px4run import fly_px4

        measured = fly_px4(task)
    else:
        from offboard.campaign.flight import fly_sim

        measured = fly_sim(task)
    row: dict[str, Any] = {k: task[k] for k in ("plan_name", "plan", "variant", "run", "vehicle")}
    row.update({f"c.{k}": v for k, v in task["conditions"].items()})
    row.update(measured)
    row.update(feasibility_columns(task))  # the check's verdict for this run's conditions
    return row


def feasibility_columns(task: Mapping[str, Any]) -> dict[str, Any]:
    """``offboard check``'s verdict for the run's plan and sampled conditions (flight/check.py)."""
    from offboard.campaign.flight import build_plan
    from offboard.flight.check import conditions_verdict, verdict_row

    plan = build_plan(task["plan"], task["variant"], task.get("profile"))
    airframe = task.get("airframe") if task["vehicle"] == "sim" else None
    return verdict_row(conditions_verdict(plan, task["conditions"], airframe))


def _safe(task: Mapping[str, Any]) -> tuple[dict[str, Any] | None, str | None]:
    try:
        return run_task(task), None
    except OffboardError as exc:
        return None, str(exc)
    except Exception as exc:  # one broken run must not end the campaign; it flies again on resume
        return None, f"internal error: {type(exc).__name__}: {exc}"


def _warm() -> None:
    """Load the compiled kernels (numba cache) once per worker, before its first run."""
    import offboard.flight.runner  # noqa: F401
    import sim_bridge.simulation  # noqa: F401


def _init_worker(instances: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if instances is not None:
        from offboard.campaign.px4run import set_instance

        set_instance(instances.get_nowait())
    _warm()


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_local(
    tasks: Sequence[Mapping[str, Any]],
    workers: int,
    px4_instances: Sequence[int] = (),
    interrupts: Callable[[], int] = _never,
) -> Iterator[Outcome]:
    """The process pool; at most ``2 * workers`` runs are queued at a time (Ctrl-C loses little)."""
    ctx = mp.get_context("fork")  # workers start with the parent's compiled kernels loaded
    queue, manager = None, None
    if px4_instances:
        manager = ctx.Manager()
        queue = manager.Queue()
        for i in px4_instances[:workers]:
            queue.put(i)
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(queue,)
    )
    pending: dict[Future[tuple[dict[str, Any] | None, str | None]], Mapping[str, Any]] = {}
    it = iter(tasks)
    stopping = False
    try:
        while True:
            while not stopping and len(pending) < 2 * workers:
                task = next(it, None)
                if task is None:
                    break
                pending[pool.submit(_safe, task)] = task
            if not pending:
                break
            done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            if interrupts() and not stopping:
                stopping = True  # no new runs; the running ones finish and their rows are kept
                _cancel_queued(pending)
            for fut in done:
                yield (pending.pop(fut), *_result(fut, "worker"))
    except BaseException:  # a second Ctrl-C (KeyboardInterrupt), or the caller gave up (GeneratorExit)
        _terminate(pool)  # PX4 children die with their worker
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if manager is not None:  # now, not at interpreter exit (where a Ctrl-C could interrupt it)
            manager.shutdown()


def _result(fut: Any, where: str) -> tuple[dict[str, Any] | None, str | None]:
    try:
        row, err = fut.result()
    except Exception as exc:  # a worker died (killed, out of memory)
        return None, f"{where} failed: {type(exc).__name__}: {exc}"
    return row, err


def _cancel_queued(pending: dict[Future[Any], Mapping[str, Any]]) -> None:
    for fut in list(pending):
        if fut.cancel():
            del pending[fut]
    print(
        f"offboard campaign: interrupted: waiting for {len(pending)} running flight(s) "
        "(Ctrl-C again to stop at once)",
        file=sys.stderr,
    )


def _terminate(pool: ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (concurrent.futures offers no public way)."""
    for proc in list(getattr(pool, "_processes", {}).values()):
        proc.terminate()


def run_dask(
    tasks: Sequence[Mapping[str, Any]],
    address: str,
    workers: int,
    interrupts: Callable[[], int] = _never,
) -> Iterator[Outcome]:
    """``address`` "local": a LocalCluster of ``workers`` single-threaded processes, closed at the end;
    otherwise the scheduler at ``address`` (its workers need this package installed). As the local pool,
    at most ``2 * workers`` runs are submitted at a time; after a Ctrl-C the queued ones are cancelled
    and the ones being flown are waited for."""
    client, cluster = _dask_client(address, workers)
    pending: dict[Any, Mapping[str, Any]] = {}
    try:
        client.run(_warm)
        yield from _dask_loop(client, tasks, workers, pending, interrupts)
    finally:
        for fut in pending:
            fut.cancel()
        client.close()
        if cluster is not None:
            cluster.close()


def _dask_client(address: str, workers: int) -> tuple[Any, Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise OffboardError(
            "--dask: Dask is not installed (pip install 'offboard[campaign]', or dask[distributed])"
        ) from None
    cluster = None
    try:
        if address == "local":
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=40,
            )
            return Client(cluster), cluster
        return Client(address, timeout="10s"), None
    except Exception as exc:  # OSError, TimeoutError, distributed's RuntimeError("... failed to start")
        if cluster is not None:
            cluster.close()
        what = "cannot start a LocalCluster" if address == "local" else "cannot connect to the scheduler"
        raise OffboardError(f"--dask {address}: {what} ({type(exc).__name__}: {exc})") from None


def _dask_loop(
    client: Any,
    tasks: Sequence[Mapping[str, Any]],
    workers: int,
    pending: dict[Any, Mapping[str, Any]],
    interrupts: Callable[[], int],
) -> Iterator[Outcome]:
    from dask.distributed import wait as dask_wait

    it = iter(tasks)
    stopping = False
    while True:
        while not stopping and len(pending) < 2 * workers:
            task = next(it, None)
            if task is None:
                break
            pending[client.submit(_safe, task, pure=False)] = task
        if not pending:
            return
        try:
            done = dask_wait(list(pending), timeout=POLL_S, return_when="FIRST_COMPLETED").done
        except TimeoutError:
            done = set()
        if interrupts() and not stopping:
            stopping = True
            _cancel_unstarted(client, pending)
        for fut in done:
            yield (pending.pop(fut), *_result(fut, "dask worker"))


def _cancel_unstarted(client: Any, pending: dict[Any, Mapping[str, Any]]) -> None:
    try:
        running = {k for keys in client.processing().values() for k in keys}
    except Exception:  # the scheduler went away: nothing is running any more
        running = set()
    for fut in [f for f in pending if f.key not in running and not f.done()]:
        fut.cancel()
        del pending[fut]
    print(
        f"offboard campaign: interrupted: waiting for {len(pending)} running flight(s) "
        "(Ctrl-C again to stop at once)",
        file=sys.stderr,
    )
