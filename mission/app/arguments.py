"""Arguments shared by the commands (``run``, ``sweep``, ``sitl-bridge``, ``sim-vehicle``): the
mission, a file (``MISSION.yaml``) or a shipped example (``--example NAME``), the default log path,
and the positive-number type."""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path

from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.mission.mission_model import Mission


def positive_float(text: str) -> float:
    """An argparse type: a number > 0 (argparse's one-line error otherwise)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def mission_path(args: argparse.Namespace) -> Path:
    """The file of ``MISSION.yaml`` or ``--example NAME`` (``args.mission``, ``args.example``)."""
    if args.example is not None:
        if args.mission is not None:
            raise UserError("give a mission file or --example NAME, not both")
        return example_path(args.example)
    if args.mission is not None:
        return Path(args.mission)
    raise UserError("give a mission file (MISSION.yaml) or --example NAME")


def mission_argument(args: argparse.Namespace) -> tuple[Mission, Path]:
    """The mission of ``MISSION.yaml`` or ``--example NAME``, and its file."""
    path = mission_path(args)
    return load_mission(path), path


def default_log_path(mission_name: str, suffix: str = "") -> Path:
    """``logs-out/<UTC time>-<mission><suffix>.mcap``."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in mission_name + suffix)
    return Path("logs-out") / f"{stamp}-{safe}.mcap"
