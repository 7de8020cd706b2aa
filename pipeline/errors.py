"""One error hierarchy for the whole pipeline; ``cli`` maps it to exit codes."""

from __future__ import annotations

from pathlib import Path


class BayeslogError(Exception):
    """Base of every error the pipeline raises on purpose."""

    exit_code = 1


class BadInputError(BayeslogError):
    """A log, map or table the user gave is not what was expected.

    The message names the file, the place in it (line, message index, topic, key) and
    what was expected, in one line.
    """

    exit_code = 2

    def __init__(self, path: str | Path | None, where: str | None, problem: str) -> None:
        self.path = str(path) if path is not None else None
        self.where = where
        self.problem = problem
        parts = [p for p in (self.path, where) if p]
        super().__init__(": ".join([*parts, problem]))


class AmbiguousTopicError(BadInputError):
    """Two or more streams qualify for one role (e.g. two LaserScan topics)."""

    def __init__(self, path: str | Path, role: str, candidates: list[str], option: str) -> None:
        self.role = role
        self.candidates = candidates
        super().__init__(
            path,
            None,
            f"{len(candidates)} candidate {role} topics ({', '.join(candidates)}); choose one with {option}",
        )


class BadConfigError(BayeslogError):
    """A configuration value or option is out of its allowed range."""

    exit_code = 2


class DivergedError(BayeslogError):
    """A filter lost track and the user asked for that to be a failure."""

    exit_code = 1
