"""The bundled sample scenario: generated on first use, never downloaded.

The sample rig is a Livox MID-70 in a generated room (``workbench.sim``); its
deployed-layout params file ships with the package (``sample_params_path``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .errors import WorkbenchError

__all__ = ["SAMPLE_SCENARIO", "default_sample_dir", "ensure_sample", "sample_params_path"]

#: How the sample scenario is generated (``workbench sim`` arguments).
SAMPLE_SCENARIO = {"frames": 20, "seed": 7, "lidar": "mid70"}


def default_sample_dir() -> Path:
    """``<repo>/data/sample`` for a source checkout, else ``./data/sample``."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "pyproject.toml").exists():
            return parent / "data" / "sample"
    return Path.cwd() / "data" / "sample"


def sample_params_path() -> Path:
    """The params file (deployed layout) tuned for the generated sample rig."""
    return Path(str(resources.files("workbench") / "resources" / "sample_rig_params.yaml"))


def ensure_sample(path: str | Path | None = None, progress: bool = True) -> Path:
    """Return the sample scenario folder, generating it when it is missing or incomplete."""
    from .io.recording import Recording
    from .sim import simulate

    out = Path(path) if path is not None else default_sample_dir()
    try:
        rec = Recording.open(out)
        if len(rec) == SAMPLE_SCENARIO["frames"]:
            return out
    except WorkbenchError:  # missing or unreadable: generate it again
        pass
    simulate(out, progress=progress, overwrite=True, **SAMPLE_SCENARIO)
    return out
