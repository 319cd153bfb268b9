"""Every notebook runs headless on the sample data (nbclient, with a timeout)."""

import shutil
import warnings
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellTimeoutError, DeadKernelError

pytestmark = pytest.mark.slow  # make test-fast leaves these out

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
    "08_tabletop_recognition.ipynb": ["out/tabletop_params.yaml", "out/tabletop_model.skops",
                                      "out/output_1.yaml", "out/output_2.yaml",
                                      "out/output_3.yaml"],
}
DEFAULT_EXPORTS = ["out/tuned_params.yaml"]

#: Per notebook, values its export cell sets, read back through the params round trip: a
#: list of (exported file, node, namespace (None: the first), the file it started from,
#: {key: value set}); every other key of the node must keep the starting file's value, and
#: the notebook's code must set each value (``["key"].value = value``).
EXPORTED_VALUES = {
    "01_lidar_clustering.ipynb": [
        ("out/tuned_params.yaml", "clustering_node", None, "sample", {"cluster_tolerance": 0.25}),
        ("out/tuned_params.yaml", "pcl_preprocessing_node", None, "sample",
         {"agg_window": 3e8})],
    "02_lidar_preprocessing.ipynb": [("out/tuned_params.yaml", "pcl_preprocessing_node",
                                      "kitti", "kitti", {"voxel_grid_x_res": 0.15})],
    "05_detection_2d.ipynb": [("out/tuned_params.yaml", "detectorv5_node", None, "sample",
                               {"conf_thres": 0.3})],
    "06_projection_matching.ipynb": [("out/tuned_params.yaml", "detection_matcher_node", None,
                                      "sample", {"tresh": 0.05})],
    "07_tracking.ipynb": [
        ("out/tuned_params.yaml", "tracker_2d_node", None, "sample", {"max_age": 10}),
        ("out/tuned_params.yaml", "tracker_3d_node_matches", None, "sample", {"max_age": 5})],
}

#: Seconds one cell may take. The slowest cell (a generated calibration session) takes ~40 s
#: on a loaded 2-core machine; a cell far beyond that is a lost kernel message (seen once with
#: ipykernel 7: the kernel idle, nbclient still waiting), not slow code.
CELL_TIMEOUT = 300


def _execute(nb, workdir: Path):
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                            resources={"metadata": {"path": str(workdir)}})
    client.execute()
    return nb


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found in notebooks/"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        f"{path.name} is committed with outputs"
    try:
        nb = _execute(nb, tmp_path)
    except (CellTimeoutError, DeadKernelError) as exc:  # a hung kernel: run it once more, fresh
        warnings.warn(f"{path.name}: kernel lost ({type(exc).__name__}); running it again",
                      stacklevel=1)
        shutil.rmtree(tmp_path)
        tmp_path.mkdir()
        nb = _execute(nbformat.read(path, as_version=4), tmp_path)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    # the export cell wrote its files into the notebook's working folder
    missing = [f for f in EXPORTS.get(path.name, DEFAULT_EXPORTS) if not (tmp_path / f).is_file()]
    assert not missing, f"{path.name} did not export {missing}"
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    for entry in EXPORTED_VALUES.get(path.name, ()):
        for key, value in entry[-1].items():
            assert _sets(code, key, value), f"{path.name} does not set {key} = {value!r}"
        _check_exported_values(tmp_path, *entry)
    if path.name == "03_camera_intrinsics.ipynb":
        _check_camera_export(tmp_path)
    if path.name == "08_tabletop_recognition.ipynb":
        assert _sets(code, "cluster_tolerance", 0.012), "08 does not set cluster_tolerance"
        _check_tabletop_export(tmp_path, {"cluster_tolerance": 0.012})


def _sets(code: str, key: str, value) -> bool:
    """Whether the notebook's code assigns ``value`` to the widget of ``key``."""
    import ast
    import re

    found = []
    for text in re.findall(rf'\["{key}"\]\.value\s*=\s*([^\s#]+)', code):
        try:
            found.append(ast.literal_eval(text))
        except (ValueError, SyntaxError):
            continue
    return value in found


def _check_tabletop_export(workdir: Path, values: dict) -> None:
    """Notebook 08: the tuned chain values read back (every other key the seed's default),
    the model loads, and each output YAML answers the seed's pick list ``n`` in its order."""
    import yaml

    from workbench.recognize import TabletopParams, load_model
    from workbench.sim.tabletop import pick_list
    from workbench.ui.tabletop_panel import read_tabletop_params

    back = read_tabletop_params(workdir / "out" / "tabletop_params.yaml").to_dict()
    assert back == {**TabletopParams().to_dict(), **values}, back
    assert len(load_model(workdir / "out" / "tabletop_model.skops").classes) == 8
    for n in (1, 2, 3):
        doc = yaml.safe_load((workdir / "out" / f"output_{n}.yaml").read_text())
        entries = doc["object_list"]
        assert [e["object_name"] for e in entries] == [o["name"] for o in pick_list(n)]
        assert {e["test_scene_num"] for e in entries} == {n}


def _check_camera_export(workdir: Path) -> None:
    """Notebook 03: the params file's projection_node K and D are the exported camera's."""
    from workbench.io.calibration import read_camera_info
    from workbench.params.rosyaml import ParamsFile

    cam = read_camera_info(workdir / "out" / "camera_info.yaml")
    proj = ParamsFile.load(workdir / "out" / "tuned_params.yaml").node_params("projection_node")
    assert list(proj.K) == pytest.approx(cam.K.ravel().tolist(), rel=1e-6)
    assert list(proj.D) == pytest.approx(list(cam.D), rel=1e-6, abs=1e-9)


def _check_exported_values(workdir: Path, rel: str, node: str, namespace: str, start: str,
                           values: dict) -> None:
    from workbench.params.rosyaml import ParamsFile
    from workbench.pipeline import kitti_params_path
    from workbench.sample import sample_params_path

    origin = {"kitti": kitti_params_path, "sample": sample_params_path}[start]()
    back = ParamsFile.load(workdir / rel).node_params(node, namespace).to_dict()
    orig = ParamsFile.load(origin).node_params(node, namespace).to_dict()
    assert {k: back[k] for k in values} == values, f"{rel}: {node} exported {back}"
    assert {k: v for k, v in back.items() if k not in values} == \
        {k: v for k, v in orig.items() if k not in values}, f"{rel}: other {node} keys changed"
