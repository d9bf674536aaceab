"""``planetsim sweep`` and ``planetsim sweep-report``: their arguments and what they do."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from .. import interrupts
from ..files import StorageError
from ..vocabulary import SceneError


def add_parsers(commands) -> None:
    sweep = commands.add_parser(
        "sweep", help="run every point of a sweep file on Dask, one run folder each, into one results table"
    )
    sweep.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file")
    sweep.add_argument("--out", required=True, metavar="DIR", help="the sweep's folder")
    sweep.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scene key for every run, e.g. initial_conditions.particles=2000 (repeatable)",
    )
    sweep.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="join a running Dask scheduler (tcp://HOST:8786) instead of starting a local cluster",
    )
    sweep.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local cluster: N workers, one run each (default: cores / (threads x ranks) of a run)",
    )
    sweep.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in DIR (the default when DIR holds it: done points are skipped)",
    )
    sweep.add_argument("--retry-failed", action="store_true", help="run the points that failed before again")
    sweep.add_argument("--no-report", action="store_true", help="do not write DIR/report/ at the end")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    report = commands.add_parser("sweep-report", help="plots and the LS12 fit of a sweep's results table")
    report.add_argument("dir", metavar="DIR", help="the sweep's folder")


def sweep_command(args, argv: list[str]) -> int:
    from ..parallel import fail
    from ..rundir import command_line
    from . import engine
    from .sweepfile import load_sweep

    def log(line: str) -> None:
        print(f"planetsim: {line}", file=sys.stderr)

    out = Path(args.out)
    try:
        engine.require_dask()
        if args.workers is not None and args.workers < 1:
            raise SceneError(f"--workers = {args.workers}: must be >= 1")
        if args.scheduler and args.workers:
            raise SceneError("--workers: only for the local cluster, not with --scheduler")
        sweep = load_sweep(args.sweep, args.set)
        if args.resume and not (out / "sweep.json").exists():
            raise SceneError(f"--resume: {out} holds no sweep to continue")
        summary = engine.run_sweep(
            sweep,
            out,
            command=command_line(argv),
            scheduler=args.scheduler,
            workers=args.workers,
            retry_failed=args.retry_failed,
            progress=not args.quiet,
            log=log,
        )
    except SceneError as error:
        return fail(str(error), 2)
    except StorageError as error:
        return fail(str(error), 1)
    except interrupts.Interrupted as stop:  # its message speaks of a run's set-up; the sweep's runs checkpoint
        name = signal.Signals(stop.signum).name
        print(
            f"planetsim: sweep stopped by {name}; its runs checkpoint as they stop. Continue with the same command.",
            file=sys.stderr,
        )
        return stop.exit_code
    written = ""
    if not args.no_report:
        try:
            from .report import write_report

            paths = write_report(out, log=log)
            written = f"; report in {paths[-1]}"
        except ImportError:
            written = '; no report (it needs matplotlib: pip install -e ".[cluster]")'
    log(
        f"sweep: {summary['complete']} complete, {summary['failed']} failed, {summary['skipped']} done before"
        f"{', ' + str(summary['interrupted']) + ' interrupted' if summary['interrupted'] else ''}; "
        f"table {out / 'results.parquet'}{written}"
    )
    return 0 if summary["failed"] == 0 and summary["interrupted"] == 0 else 1


def sweep_report_command(args) -> int:
    from ..parallel import fail

    directory = Path(args.dir)
    if not (directory / "results.parquet").exists():
        return fail(f"sweep-report {directory}: no results.parquet (run planetsim sweep ... --out {directory})", 2)
    try:
        from .report import write_report
    except ImportError as error:
        return fail(f'sweep-report needs the [cluster] extra ({error.name} is missing): pip install -e ".[cluster]"', 2)
    try:
        paths = write_report(directory, log=lambda line: print(line))
    except StorageError as error:
        return fail(str(error), 1)
    print(f"wrote {', '.join(str(p) for p in paths)}", file=sys.stderr)
    return 0
