"""Every notebook runs headless on the sample data (nbclient, with a timeout)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))

#: Per notebook, the files its export cell writes (relative to its working folder); a
#: notebook not listed exports a params file.
EXPORTS = {
    "03_camera_intrinsics.ipynb": ["out/camera_info.yaml", "out/camera_opencv.yaml",
                                   "out/tuned_params.yaml"],
    "04_lidar_camera_extrinsics.ipynb": ["calibration/lidar_camera.yaml",
                                         "calibration/lidar_camera_static_transform.txt",
                                         "calibration/lidar_camera_joint.urdf"],
    "05_detection_2d.ipynb": ["out/tuned_params.yaml", "out/color_ranges.yaml",
                              "out/color_label_mappings.yaml", "out/lane_params.yaml"],
    "06_projection_matching.ipynb": ["out/tuned_params.yaml"],
}
DEFAULT_EXPORTS = ["out/tuned_params.yaml"]


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found in notebooks/"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        f"{path.name} is committed with outputs"
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    # the export cell wrote its files into the notebook's working folder
    missing = [f for f in EXPORTS.get(path.name, DEFAULT_EXPORTS) if not (tmp_path / f).is_file()]
    assert not missing, f"{path.name} did not export {missing}"
