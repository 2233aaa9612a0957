"""A sweep as JUnit XML (``aeromanip sweep --junit FILE``): one test case per run, a failed run a
``<failure>`` with its reason and the command that flies it again, so that CI systems list the
failures natively."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from aeromanip.mission.app.sweep_report import CommandFor
from aeromanip.mission.errors import UserError
from aeromanip.mission.sweep_stats import SweepResult, failure_reason


def junit_tree(r: SweepResult, command_for: CommandFor) -> ET.ElementTree:
    """``<testsuites><testsuite name="sweep.MISSION">`` with a ``<testcase>`` per counted run."""
    failures = len(r.failures)
    total_time = f"{r.wall_time_s:.3f}"
    suites = ET.Element("testsuites", name="aeromanip sweep", tests=str(r.runs), failures=str(failures),
                        errors="0", time=total_time)
    suite = ET.SubElement(suites, "testsuite", name=f"sweep.{r.mission}", tests=str(r.runs),
                          failures=str(failures), errors="0", skipped="0", time=total_time)
    props = ET.SubElement(suite, "properties")
    for name, value in (("sweep_seed", str(r.spec.seed)), ("requested_runs", str(r.requested)),
                        ("stopped_early", str(r.stopped_early).lower()), ("workers", str(r.workers))):
        ET.SubElement(props, "property", name=name, value=value)
    for o in r.outcomes:
        case = ET.SubElement(suite, "testcase", classname=f"sweep.{r.mission}",
                             name=f"run {o.index} (seed {o.sim_seed})", time=f"{o.wall_time_s:.3f}")
        if not o.succeeded:
            fail = ET.SubElement(case, "failure", message=failure_reason(o.outcome, o.reason), type=o.outcome)
            values = ", ".join(f"{k} = {v:.6g}" for k, v in o.values) or "seed only"
            fail.text = f"{o.outcome}: {o.reason}\nparameters: {values}\nfly it again: {command_for(o.index)}\n"
    ET.indent(suites)
    return ET.ElementTree(suites)


def write_junit(path: str | Path, r: SweepResult, command_for: CommandFor) -> None:
    """Write the JUnit XML; a path that cannot be written is a :class:`UserError`."""
    try:
        junit_tree(r, command_for).write(path, encoding="utf-8", xml_declaration=True)
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None
