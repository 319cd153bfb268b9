"""The README's walk through the command line runs as written, line by line, from a folder
other than the repository, with the exit code each line states (0 unless it says otherwise)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.io.shared import shared_data_dir

pytestmark = pytest.mark.slow  # make test-fast leaves these out

README = Path(__file__).resolve().parents[1] / "README.md"


def walkthrough() -> list[tuple[str, int]]:
    """``(command, expected exit code)`` of the README's walk-through block."""
    text = README.read_text()
    head = text.index("### A walk through the command line")
    block = text[text.index("```sh\n", head) + 6:]
    block = block[:block.index("```")]
    out = []
    for line in block.splitlines():
        if not line.strip():
            continue
        cmd, _, comment = line.partition("   # ")
        m = re.match(r"exit (\d+)", comment.strip())
        out.append((cmd.strip(), int(m.group(1)) if m else 0))
    return out


def test_the_readme_walkthrough_runs_as_written_from_another_folder(tmp_path, shared_file):
    for rel in ("mot/det/TUD-Campus/det.txt", "mot/gt/TUD-Campus/gt.txt",
                "detectors/yolox_nano.onnx", "detectors/coco.names", "detectors/dog.jpg"):
        shared_file(rel)  # skips (fails under CI=true) when the shared data is missing
    steps = walkthrough()
    assert len(steps) >= 15 and all(c.startswith("workbench ") for c, _ in steps)
    bindir = Path(sys.executable).parent
    assert shutil.which("workbench", path=str(bindir)), "the workbench entry point is installed"
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}",
           "WORKBENCH_SHARED_DATA": str(shared_data_dir()), "MPLBACKEND": "Agg"}
    work = tmp_path / "elsewhere"
    work.mkdir()
    repo_calibration = README.parent / "calibration"
    before = sorted((p.name, p.stat().st_mtime_ns) for p in repo_calibration.iterdir())
    for cmd, code in steps:
        run = subprocess.run(["bash", "-c", cmd], cwd=work, env=env, capture_output=True,
                             text=True, timeout=600)
        assert run.returncode == code, f"{cmd}\nexit {run.returncode}\n{run.stderr[-2000:]}"
        assert "Traceback" not in run.stderr, cmd
        if code == 2:
            assert len(run.stderr.strip().splitlines()) == 1, (cmd, run.stderr)
    assert (work / "calibration" / "lidar_camera.yaml").is_file()
    assert (work / "output_1.yaml").is_file() and (work / "drawn" / "dog.jpg").is_file()
    # relative paths are the working folder's: the repository's calibration/ is untouched
    assert sorted((p.name, p.stat().st_mtime_ns) for p in repo_calibration.iterdir()) == before
