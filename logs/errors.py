"""The one exception type of the ``logs`` package."""

from __future__ import annotations


class LogError(Exception):
    """A problem with a log file the user can act on.

    The message is always one line and names the file: ``FILE: what is wrong``.
    """

    def __init__(self, path: object, message: str) -> None:
        self.path = str(path)
        self.message = " ".join(message.split())
        super().__init__(f"{self.path}: {self.message}")
