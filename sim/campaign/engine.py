"""The sweep on Dask distributed: one task per distinct pair of bodies, then one task per
point that depends on its pair's; a bar over the runs; the table rewritten as rows arrive.

The cluster is an in-process ``LocalCluster`` of cores / (threads x ranks) single-threaded
workers (each runs one point's command at a time), or any running scheduler given by its
address (``--scheduler tcp://HOST:8786``: a ``dask scheduler`` with ``dask worker``s, or a
dask-jobqueue cluster such as ``SLURMCluster``).  Workers must see DIR and the scene files
at the same paths (a shared file system) and run the same Python environment.

Faults: a failed run is a row with its error; a task whose worker is lost is given to
another worker by the scheduler, and resumes the run from its checkpoint; after
``ALLOWED_FAILURES`` lost workers the point is a failed row.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..vocabulary import SceneError
from . import tasks
from .folder import SweepFolder
from .sweepfile import Sweep
from .table import write_table

ALLOWED_FAILURES = 3  # lost workers a task survives (Dask's distributed.scheduler.allowed-failures)


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def require_dask() -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise SceneError(
            'planetsim sweep runs on Dask: install the [cluster] extra (pip install -e ".[cluster]")'
        ) from None


def connect(scheduler: str | None, workers: int | None, threads_per_run: int):
    """A Dask client: to ``scheduler``, or to a new LocalCluster of ``workers`` (default:
    as many as the cores hold runs of ``threads_per_run``)."""
    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES})
    if scheduler:
        try:
            return Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as error:
            raise SceneError(f"--scheduler {scheduler}: cannot connect ({str(error).splitlines()[0]})") from None
    count = workers or max(1, cores() // threads_per_run)
    cluster = LocalCluster(
        n_workers=count,
        threads_per_worker=1,
        processes=True,
        memory_limit=0,
        dashboard_address=":0",
        silence_logs=50,
    )
    return Client(cluster)


def _dashboard(client) -> str:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return "no dashboard (it needs bokeh: pip install bokeh)"
    return f"dashboard at {client.dashboard_link}"


def job_for(sweep: Sweep, folder: SweepFolder, point, retry: bool) -> dict:
    return {
        "directory": str(folder.directory.resolve()),
        "name": point.name,
        "scene_path": str(sweep.scene_path),
        "overrides": sweep.overrides(point),
        "values": point.values,
        "stop": dict(sweep.stop.__dict__),
        "settings": sweep.settings,
        "retry": retry,
    }


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    command: list[str],
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    log=print,
    client=None,
) -> dict:
    """Run the sweep's points that have no row yet (and the failed ones, with
    ``retry_failed``) into ``out``; the counts of complete, failed and interrupted points.
    ``client``: a Dask client to use (else one is made, and closed at the end)."""
    from distributed import as_completed
    from tqdm import tqdm

    own_client = client is None
    if client is None and scheduler:  # before anything is written: a wrong address is one line
        client = connect(scheduler, None, 1)
    try:
        folder = SweepFolder.claim(out, sweep, command)
    except BaseException:
        if own_client and client is not None:
            client.close()
        raise
    summary = {"complete": 0, "failed": 0, "interrupted": 0, "skipped": 0}
    try:
        todo = []
        for point in sweep.points:
            row = folder.row(point.name)
            if row is None or (retry_failed and row.get("status") == "failed"):
                todo.append(point)
            else:
                summary["skipped"] += 1
        log(
            f"{sweep.name}: {len(sweep.points)} point{'s' if len(sweep.points) != 1 else ''}, "
            f"{summary['skipped']} done before, {len(todo)} to run"
            f" ({sweep.settings['threads']} thread(s) x {sweep.settings['ranks']} rank(s) each); table: {out}/results.parquet"
        )
        if not todo:
            write_table(folder.rows(), folder.directory)
            return summary
        if client is None:
            client = connect(scheduler, workers, sweep.settings["threads"] * sweep.settings["ranks"])
        threads = sum(client.nthreads().values())
        log(f"Dask: {len(client.nthreads())} worker(s), {threads} run(s) at a time; {_dashboard(client)}")
        futures = {}
        prepared = {}
        for point in todo:
            job = job_for(sweep, folder, point, retry_failed)
            key = tasks.body_key(point.scene)
            if key is not None and key not in prepared:
                prepared[key] = client.submit(
                    tasks.prepare_bodies, {**job, "body_key": key}, key=f"bodies-{key}-{time.time_ns()}", pure=False
                )
            future = client.submit(
                tasks.run_point,
                job,
                prepared.get(key),
                key=f"run-{point.name}-{time.time_ns()}",
                pure=False,
                retries=1,
            )
            futures[future] = point
        bar = tqdm(
            total=len(todo),
            desc="runs",
            unit="run",
            file=sys.stderr,
            disable=not progress,
            mininterval=1.0,
            bar_format="{desc}: {n}/{total} |{bar}| [{elapsed}<{remaining}{postfix}]",
        )
        finished = 0
        with bar:
            bar.set_postfix_str(f"0 done, {min(threads, len(todo))} running, 0 failed")
            for future in as_completed(futures):
                point = futures[future]
                try:
                    row = future.result()
                except tasks.PointInterrupted:
                    summary["interrupted"] += 1
                    row = None
                except Exception as error:  # noqa: BLE001 - a task lost on too many workers, or one that raised
                    row = tasks_failed_row(folder, point, error)
                if row is not None:
                    summary["complete" if row["status"] == "complete" else "failed"] += 1
                    if row["status"] != "complete":
                        log(f"{point.name} ({point.describe()}): failed: {row['error']}")
                    write_table(folder.rows(), folder.directory)
                finished += 1
                left = len(todo) - finished
                bar.update(1)
                bar.set_postfix_str(
                    f"{summary['complete']} done, {min(threads, left)} running, {summary['failed']} failed"
                )
        write_table(folder.rows(), folder.directory)
        return summary
    finally:
        folder.end_session(dict(summary))
        folder.release()
        if own_client and client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()


def tasks_failed_row(folder: SweepFolder, point, error: Exception) -> dict:
    """The row of a point whose task did not return: lost on too many workers, or an
    unexpected exception (its type and first line)."""
    import json

    from .. import files

    name = type(error).__name__
    reason = (
        f"its task was lost with its worker {ALLOWED_FAILURES + 1} times"
        if name == "KilledWorker"
        else f"{name}: {str(error).splitlines()[0] if str(error) else ''}"
    )
    row = {"point": point.name, "status": "failed", "error": reason, **point.values}
    files.write_text(folder.row_path(point.name), json.dumps(row, indent=1) + "\n")
    return row
