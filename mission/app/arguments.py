"""Arguments shared by the commands: the mission, a file (``MISSION.yaml``) or a shipped example
(``--example NAME``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_file import example_path


def mission_path(args: argparse.Namespace) -> Path:
    """The file of ``MISSION.yaml`` or ``--example NAME`` (``args.mission``, ``args.example``)."""
    if args.example is not None:
        if args.mission is not None:
            raise UserError("give a mission file or --example NAME, not both")
        return example_path(args.example)
    if args.mission is not None:
        return Path(args.mission)
    raise UserError("give a mission file (MISSION.yaml) or --example NAME")
