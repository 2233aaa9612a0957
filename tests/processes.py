"""Child processes of the installed CLI for the end-to-end tests: :class:`Proc` collects a child's
output lines in threads (no pipe can fill up) and waits for a line; the ``procs`` fixture (conftest.py)
starts them and stops every one it started (SIGTERM, then SIGKILL) at the end of the test."""

from __future__ import annotations

import re
import signal
import subprocess
import threading
import time
from pathlib import Path

from installed import AEROMANIP, cli_env

REPO = Path(__file__).resolve().parents[1]
ENV = cli_env()
EVENT = re.compile(r"^\[\s*([0-9.]+)\] (\w+): (.*)$")


class Proc:
    """A child process whose output lines are collected by threads (no pipe can fill up)."""

    def __init__(self, args: list[str]) -> None:
        self.popen = subprocess.Popen([*AEROMANIP, *args], cwd=REPO, env=ENV,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._pump, args=(s, d), daemon=True)
                         for s, d in ((self.popen.stdout, self.out), (self.popen.stderr, self.err))]  # fmt: skip
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream: object, dest: list[str]) -> None:
        for line in stream:  # type: ignore[attr-defined]
            dest.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout: float, stream: str = "out") -> str | None:
        lines = self.out if stream == "out" else self.err
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(lines):
                if re.search(pattern, line):
                    return line
            if self.popen.poll() is not None and not any(t.is_alive() for t in self._threads):
                break
            time.sleep(0.02)
        return next((line for line in list(lines) if re.search(pattern, line)), None)

    def wait(self, timeout: float) -> int:
        code = self.popen.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5.0)
        return code

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        for t in self._threads:
            t.join(timeout=5.0)

    def events(self) -> list[tuple[float, str, str]]:
        """The sim vehicle's event lines (stderr): (vehicle time, kind, detail)."""
        found = []
        for line in list(self.err):
            m = EVENT.match(line)
            if m:
                found.append((float(m.group(1)), m.group(2), m.group(3)))
        return found
