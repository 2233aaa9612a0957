"""``aeromanip replay``: look at a run's MCAP log afterwards.

``add_replay_parser(subparsers)`` registers ``replay`` with the sub-commands ``info``, ``plot``,
``export``, ``recover``, ``layout``, ``rerun`` (:mod:`aeromanip.mission.app.rerun`) and
``identify`` (:mod:`aeromanip.mission.app.identify`). Each
handler takes the parsed arguments and returns the exit code; a problem with a file is one line on
stderr (``aeromanip: error: FILE: what``) and exit code 2, never a traceback
(:class:`aeromanip.mission.errors.UserError`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs.errors import LogError
from aeromanip.logs.export import EXPORTABLE, export_csv
from aeromanip.logs.layout import layout_json
from aeromanip.logs.reader import LogReader
from aeromanip.logs.recover import recover
from aeromanip.mission.app.identify import add_identify_parser
from aeromanip.mission.app.report import format_report
from aeromanip.mission.app.rerun import add_rerun_parser
from aeromanip.mission.app.timeline import build_report
from aeromanip.mission.errors import UserError


def _guarded(handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """``handler`` with ValueError/OSError about a file turned into a :class:`UserError` (one line,
    exit code 2; a LogError goes to the command line's handler as it is)."""

    def run(args: argparse.Namespace) -> int:
        try:
            return handler(args)
        except LogError:
            raise
        except ValueError as exc:
            raise UserError(" ".join(str(exc).split())) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            raise UserError(f"{where}{exc.strerror or exc}") from None

    run.__name__ = handler.__name__
    run.__doc__ = handler.__doc__
    return run


@_guarded
def cmd_replay_info(args: argparse.Namespace) -> int:
    """Prints the run's summary, phase timeline, per-phase errors and events."""
    with LogReader(args.log) as log:
        report = build_report(log)
    if args.json:
        print(json.dumps(report.as_json(), indent=2))
    else:
        print(format_report(report))
    return 0


@_guarded
def cmd_replay_plot(args: argparse.Namespace) -> int:
    """Writes the PNGs of a log into ``--out``."""
    from aeromanip.mission.app.log_plots import write_plots  # matplotlib: heavy, only for plots

    with LogReader(args.log) as log:
        if args.truth is None:
            files = write_plots(log, args.out)
        else:
            with LogReader(args.truth) as truth:
                if ch.TRUTH not in truth.topics:
                    raise UserError(f"{args.truth}: no {ch.TRUTH} channel (expected the log of aeromanip sitl-bridge)")
                files = write_plots(log, args.out, truth)
    for f in files:
        print(f)
    return 0


@_guarded
def cmd_replay_export(args: argparse.Namespace) -> int:
    """Writes one CSV per channel into ``--out``."""
    topics = None
    if args.topics:
        topics = [t if t.startswith("/") else "/" + t for t in args.topics]
        unknown = [t for t in topics if t not in EXPORTABLE]
        if unknown:
            raise UserError(f"--topics: unknown or not exportable {', '.join(unknown)} "
                            f"(exportable: {', '.join(EXPORTABLE)})")
    with LogReader(args.log) as log:
        missing = [t for t in topics or () if t not in log.topics]
        if missing:
            raise UserError(f"{args.log}: the log has no channel {', '.join(missing)}")
        files = export_csv(log, args.out, topics)
    for f in files:
        print(f"{f.path}  ({f.rows} rows, {f.topic})")
    return 0


@_guarded
def cmd_replay_recover(args: argparse.Namespace) -> int:
    """Rewrites a crashed log into a complete, indexed one."""
    r = recover(args.broken, args.fixed)
    span = ""
    if r.first_log_time is not None and r.last_log_time is not None:
        span = f", t = {r.first_log_time * 1e-9:.3f} .. {r.last_log_time * 1e-9:.3f} s"
    state = "the file was complete, nothing lost" if r.complete else (
        f"kept {r.bytes_kept} of {r.bytes_total} bytes, dropped the rest ({r.reason})")
    print(f"{args.fixed}: {r.messages} messages in {r.chunks} chunks{span}; {state}")
    return 0


def cmd_replay_layout(args: argparse.Namespace) -> int:
    """Prints the Foxglove layout of an aeromanip run."""
    sys.stdout.write(layout_json())
    return 0


def add_replay_parser(subparsers: Any) -> Any:
    """Registers ``replay`` and its sub-commands on the main parser's ``subparsers``; returns the
    ``replay`` sub-command action (``.add_parser(...)`` adds another, e.g. ``rerun``). Handlers are
    set as ``func`` defaults."""
    replay = subparsers.add_parser(
        "replay", help="look at a run's MCAP log: info, plot, export, recover, layout",
        description="Look at a run's MCAP log afterwards.",
    )
    sub = replay.add_subparsers(dest="replay_command", required=True, metavar="COMMAND")

    p = sub.add_parser("info", help="the run's summary, phase timeline, per-phase errors and events")
    p.add_argument("log", metavar="LOG", help="an aeromanip MCAP log")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_replay_info)

    p = sub.add_parser("plot", help="PNG plots of the path, errors, commands, estimate and mass")
    p.add_argument("log", metavar="LOG", help="an aeromanip MCAP log")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the PNGs (created if needed)")
    p.add_argument("--truth", metavar="BRIDGE.mcap",
                   help="the flight's truth from another log (aeromanip sitl-bridge's): plots the estimate's error")
    p.set_defaults(func=cmd_replay_plot)

    p = sub.add_parser("export", help="tidy CSV, one file per channel")
    p.add_argument("log", metavar="LOG", help="an aeromanip MCAP log")
    p.add_argument("--format", choices=("csv",), default="csv", help="output format (csv)")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the files (created if needed)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help=f"channels to export (default: all of {', '.join(ch.REPLAY_TOPICS)})")
    p.set_defaults(func=cmd_replay_export)

    p = sub.add_parser("recover", help="rewrite a crashed (truncated) log into a complete, indexed one")
    p.add_argument("broken", metavar="BROKEN", help="the truncated MCAP file")
    p.add_argument("fixed", metavar="FIXED", help="the file to write")
    p.set_defaults(func=cmd_replay_recover)

    p = sub.add_parser("layout", help="print the Foxglove layout of a run (aeromanip replay layout > aeromanip.json)")
    p.set_defaults(func=cmd_replay_layout)
    add_rerun_parser(sub)
    add_identify_parser(sub)
    return sub
