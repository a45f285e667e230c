"""Lazy loading of heavy optional dependencies, with one actionable error."""

from __future__ import annotations

import importlib
from types import ModuleType

from qp_bimanual.errors import MissingDependencyError

_INSTALL_HINT = "pip install -e .   (the default install brings meshcat, torch and casadi)"


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependencyError` naming ``purpose``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised only on broken installs
        raise MissingDependencyError(
            f"{purpose} needs the Python package '{module}', which is not importable "
            f"({exc}). Install it with: {_INSTALL_HINT}"
        ) from exc
