"""The one error type a bad scenario raises."""

from __future__ import annotations

from pathlib import Path


class ScenarioError(ValueError):
    """A scenario, network or route file that cannot be used, and what to change.

    The message reads ``FILE:LINE: <element>: problem. Fix: remedy``.
    """

    def __init__(
        self,
        file: str | Path,
        line: int | None,
        element: str | None,
        problem: str,
        remedy: str,
    ) -> None:
        self.file = str(file)
        self.line = line
        self.element = element
        self.problem = problem
        self.remedy = remedy
        where = f"{self.file}:{line}" if line else self.file
        what = f" <{element}>:" if element else ""
        super().__init__(f"{where}:{what} {problem.rstrip('.')}. Fix: {remedy}")
