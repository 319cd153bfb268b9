"""Locate the real public data in ``../shared/data`` (never copied into the repo)."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import DataMissingError

__all__ = ["shared_data_dir", "shared_path"]


def shared_data_dir() -> Path:
    """The shared data folder: ``$WORKBENCH_SHARED_DATA`` or ``<repo>/../shared/data``."""
    env = os.environ.get("WORKBENCH_SHARED_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "pyproject.toml").exists():
            return parent.parent / "shared" / "data"
    return Path.cwd().parent / "shared" / "data"


def shared_path(relpath: str) -> Path:
    """Path of ``relpath`` inside the shared data folder; raise when it is missing."""
    path = shared_data_dir() / relpath
    if not path.exists():
        raise DataMissingError(f"shared data file missing: {path}")
    return path
