"""Every notebook runs headless on the sample data (nbclient, with a timeout)."""

import warnings
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellTimeoutError, DeadKernelError

pytestmark = pytest.mark.slow  # make test-fast leaves these out

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))

#: Per notebook, the files it writes (relative to its working folder).
EXPORTS = {
    "03_camera_intrinsics.ipynb": ["out/camera_info.yaml", "out/camera_opencv.yaml",
                                   "out/camera_params.yaml"],
    "04_lidar_camera_extrinsics.ipynb": ["calibration/lidar_camera.yaml",
                                         "calibration/lidar_camera_static_transform.txt",
                                         "calibration/lidar_camera_joint.urdf"],
    "05_detection_2d.ipynb": ["out/color_ranges.yaml", "out/color_label_mappings.yaml",
                              "out/lane_params.yaml"],
    "08_tabletop_recognition.ipynb": ["out/tabletop_params.yaml", "out/tabletop_model.skops",
                                      "out/output_1.yaml", "out/output_2.yaml",
                                      "out/output_3.yaml"],
    "10_fidelity.ipynb": ["out/bags/sample_bag/metadata.yaml",
                          "out/bags/robot_bag/metadata.yaml"],
    "09_export_params.ipynb": ["out/tuned_params.yaml"]
    + [f"out/tuned_params_{ns}_{f}" for ns in ("loki_1", "odin_1")
       for f in ("static_transform.txt", "joint.urdf")],
}

#: What the test does with the widgets, as a user would, just before the cell holding the
#: marker runs (the notebooks set no value themselves): per notebook (marker, code,
#: {(node, key): value}), the values the params file that 09 writes must hold.
DRIVE = {
    "01_lidar_clustering.ipynb": (
        "tuner.keep(", 'tuner.clu_widgets["cluster_tolerance"].value = 0.25\n'
        'tuner.pre_widgets["agg_window"].value = 3e8',
        {("clustering_node", "cluster_tolerance"): 0.25,
         ("pcl_preprocessing_node", "agg_window"): 3e8}),
    "02_lidar_preprocessing.ipynb": (
        "robot.keep(", 'robot.pre_panel.widgets["voxel_grid_x_res"].value = 0.15',
        {("pcl_preprocessing_node", "voxel_grid_x_res"): 0.15}),
    "05_detection_2d.ipynb": (
        "sim_panel.keep(", 'sim_panel.params_panel.widgets["conf_thres"].value = 0.3',
        {("detectorv5_node", "conf_thres"): 0.3}),
    "06_projection_matching.ipynb": (
        "panel.keep(", 'panel.params_panel.widgets["tresh"].value = 0.05',
        {("detection_matcher_node", "tresh"): 0.05}),
    "07_tracking.ipynb": (
        "panel.keep(", 'panel.panel_2d.widgets["max_age"].value = 10\n'
        'panel.panel_3d.widgets["max_age"].value = 5',
        {("tracker_2d_node", "max_age"): 10, ("tracker_3d_node_matches", "max_age"): 5}),
    "08_tabletop_recognition.ipynb": (
        'panel.export("out/tabletop_params.yaml")',
        'panel.params_panel.widgets["cluster_tolerance"].value = 0.012', {}),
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
    assert [p.name[:3] for p in NOTEBOOKS] == [f"{i:02d}_" for i in range(11)], NOTEBOOKS


def _driven(path: Path):
    """The notebook with the test's widget changes put just before the cell that keeps them."""
    nb = nbformat.read(path, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        f"{path.name} is committed with outputs"
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert '"].value = ' not in code, \
        f"{path.name} sets a widget itself: its export would write the notebook's literal"
    if path.name in DRIVE:
        marker, drive, _ = DRIVE[path.name]
        at = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and marker in c.source]
        assert at, f"{path.name}: no cell with {marker!r}"
        nb.cells.insert(at[0], nbformat.v4.new_code_cell(drive))
    return nb


def _run(path: Path, workdir: Path) -> None:
    try:
        nb = _execute(_driven(path), workdir)
    except (CellTimeoutError, DeadKernelError) as exc:  # a hung kernel: run it once more
        warnings.warn(f"{path.name}: kernel lost ({type(exc).__name__}); running it again",
                      stacklevel=1)
        nb = _execute(_driven(path), workdir)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors, f"{path.name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    missing = [f for f in EXPORTS.get(path.name, ()) if not (workdir / f).is_file()]
    assert not missing, f"{path.name} did not write {missing}"


def test_notebooks_run_in_order_on_one_session(tmp_path):
    """00 to 10 in one folder on one session: the widgets set in 01 to 08 are what 09 writes,
    and only those lines of the params file change (10 replays bags and writes no params)."""
    import subprocess
    import sys

    from workbench.io.calibration import read_camera_info
    from workbench.params.rosyaml import ParamsFile
    from workbench.sample import sample_params_path

    for path in NOTEBOOKS:
        _run(path, tmp_path)
        if path.name == "03_camera_intrinsics.ipynb":
            _check_camera_export(tmp_path)
        if path.name == "08_tabletop_recognition.ipynb":
            _check_tabletop_export(tmp_path, {"cluster_tolerance": 0.012})

    out = tmp_path / "out" / "tuned_params.yaml"
    start = ParamsFile.load(sample_params_path())
    back = ParamsFile.load(out)
    expected = {k: v for _, _, vals in DRIVE.values() for k, v in vals.items()}
    cam = read_camera_info(tmp_path / "out" / "camera_info.yaml")  # the camera 03 kept
    spaces = ("loki_1", "odin_1")  # 09 exports to every robot of the file (NAMESPACES = "all")
    for ns in spaces:
        for (node, key), value in expected.items():
            assert back.node_params(node, ns).to_dict()[key] == pytest.approx(value), (ns, key)
        proj = back.node_params("projection_node", ns)
        assert list(proj.K) == pytest.approx(cam.K.ravel().tolist(), rel=1e-6)
        assert list(proj.D) == pytest.approx(list(cam.D), rel=1e-6, abs=1e-9)
    changed = {p for p, _, _ in start.diff(back)}
    want = {f"{ns}.{node}.{key}" for ns in spaces for node, key in expected} | \
        {f"{ns}.projection_node.{k}" for ns in spaces for k in ("K", "D")}
    assert changed == want, f"beyond / short of the tuned keys: {sorted(changed ^ want)}"
    # every other line byte for byte: a line that differs holds a tuned key
    a = sample_params_path().read_bytes().splitlines()
    b = out.read_bytes().splitlines()
    assert len(a) == len(b)
    keys = {k.rsplit(".", 1)[-1] for k in want}
    for x, y in zip(a, b, strict=True):
        if x != y:
            assert y.decode().split(":")[0].strip() in keys, y
    res = subprocess.run([sys.executable, "-m", "workbench", "params", "check", str(out)],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
    # the extrinsic kept in 04 goes beside it, with each robot's frames
    for ns in spaces:
        line = (tmp_path / "out" / f"tuned_params_{ns}_static_transform.txt").read_text().split()
        assert line[-2:] == [f"{ns}_lidar_front", f"{ns}_camera_front"]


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
    proj = ParamsFile.load(workdir / "out" / "camera_params.yaml").node_params("projection_node")
    assert list(proj.K) == pytest.approx(cam.K.ravel().tolist(), rel=1e-6)
    assert list(proj.D) == pytest.approx(list(cam.D), rel=1e-6, abs=1e-9)
