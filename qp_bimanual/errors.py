"""One exception hierarchy for the whole package.

Every error says what is wrong *and* what to do about it; callers that want to keep a
control loop alive catch :class:`QPBimanualError` (or a subclass) and nothing broader.
"""

from __future__ import annotations


class QPBimanualError(Exception):
    """Base class of every error raised on purpose by qp-bimanual."""


class ConfigError(QPBimanualError, ValueError):
    """A configuration value or record is invalid (message names the field)."""


class RobotDescriptionError(ConfigError):
    """A robot record or URDF is inconsistent (unknown frame/joint, bad limits, ...)."""


class TrajectoryFileError(QPBimanualError, ValueError):
    """A hand-trajectory file is malformed; the message names the file, row and problem."""

    def __init__(self, path: object, problem: str, row: int | None = None) -> None:
        where = f"{path}" if row is None else f"{path}, row {row}"
        super().__init__(f"{where}: {problem}")
        self.path = path
        self.row = row
        self.problem = problem


class SolverError(QPBimanualError, RuntimeError):
    """The IK backend could not produce a command (raised only outside the safe loop)."""


class MissingDependencyError(QPBimanualError, ImportError):
    """An optional heavy dependency is not installed; the message says how to install it."""


class ModelFileError(QPBimanualError, ValueError):
    """A classifier model file is missing, corrupt or incompatible; the message names the
    file and the problem."""

    def __init__(self, path: object, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem
