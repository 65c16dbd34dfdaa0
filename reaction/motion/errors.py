"""The one error every motion loader raises for bad input."""

from __future__ import annotations

import os


class MotionDataError(ValueError):
    """Bad motion input: names the file and says what is wrong with it."""

    def __init__(self, source: str | os.PathLike, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")
