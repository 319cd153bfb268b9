"""``workbench params check|set|diff`` driven like a user, on the real deployed file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.params import ParamsFile


@pytest.fixture
def bad_file(ref_path, tmp_path) -> Path:
    text = (ref_path.read_text().replace("step: 30", "step: '30.5'", 1)
            .replace("step: 30\n", "step: 31\n", 1))
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def test_check_valid_file(ref_path, capsys):
    assert main(["params", "check", str(ref_path)]) == 0
    assert capsys.readouterr().out == f"{ref_path}: ok (2 namespaces, 20 nodes checked)\n"


def test_check_lists_errors_then_warnings(bad_file, capsys):
    assert main(["params", "check", str(bad_file)]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "error: loki_1.clustering_node.step: expected int, got '30.5'",
        "warning: odin_1.clustering_node.step: odd step 31: the deployed node rotates by 30 "
        "degrees per pass while reporting k*31 (use an even step)",
    ]
    assert main(["params", "check", str(bad_file), "--json"]) == 1
    problems = json.loads(capsys.readouterr().out)
    assert [(p["path"], p["severity"]) for p in problems] == [
        ("loki_1.clustering_node.step", "error"), ("odin_1.clustering_node.step", "warning")]
    assert problems[0]["message"] == "expected int, got '30.5'"


def test_check_warnings_only_exits_0(ref_path, tmp_path, capsys):
    path = tmp_path / "odd.yaml"
    path.write_text(ref_path.read_text().replace("step: 30", "step: 31"))
    assert main(["params", "check", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out[:2]] == ["warning", "warning"]
    assert out[2] == f"{path}: ok (2 namespaces, 20 nodes checked, 2 warnings)"


def test_check_missing_file_exits_2_with_one_line(tmp_path, capsys):
    assert main(["params", "check", str(tmp_path / "nope.yaml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "nope.yaml: no such file" in err


def test_check_not_yaml_exits_1_naming_the_line(tmp_path, capsys):
    path = tmp_path / "broken.yaml"
    path.write_text("n:\n  ros__parameters:\n    a: [1, 2\n")
    assert main(["params", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"error: {path}:") and "not valid YAML" in out


def test_set_every_namespace(ref_path, tmp_path, capsys):
    out = tmp_path / "tuned.yaml"
    rc = main(["params", "set", str(ref_path), "clustering_node.step=10",
               "pcl_preprocessing_node.voxel_grid_z_res=0.05", "--out", str(out)])
    assert rc == 0
    pf = ParamsFile.load(out)
    for ns in ("loki_1", "odin_1"):
        assert pf.node_params("clustering_node", ns).step == 10
        assert pf.node_params("pcl_preprocessing_node", ns).voxel_grid_z_res == 0.05
    changed = [a for a, b in zip(ref_path.read_text().splitlines(), out.read_text().splitlines(),
                                 strict=True) if a != b]
    assert changed == ["      voxel_grid_z_res: 0.025", "      step: 30"] * 2


def test_set_one_namespace_and_in_place(ref_path, tmp_path, capsys):
    path = tmp_path / "p.yaml"
    path.write_bytes(ref_path.read_bytes())
    assert main(["params", "set", str(path), "clustering_node.OBB=false", "--namespace",
                 "odin_1", "--in-place"]) == 0
    pf = ParamsFile.load(path)
    assert pf.node_params("clustering_node", "loki_1").OBB is True
    assert pf.node_params("clustering_node", "odin_1").OBB is False
    backups = sorted(tmp_path.glob("p.yaml.*.bak"))  # the replaced file is kept
    assert len(backups) == 1 and backups[0].read_bytes() == ref_path.read_bytes()
    assert "backup" in capsys.readouterr().err


def test_set_refuses_out_onto_its_input_and_follows_symlinks(ref_path, tmp_path, capsys):
    path = tmp_path / "p.yaml"
    path.write_bytes(ref_path.read_bytes())
    assert main(["params", "set", str(path), "clustering_node.step=10", "--out", str(path)]) == 2
    assert "is the input" in capsys.readouterr().err
    assert path.read_bytes() == ref_path.read_bytes()
    # colcon --symlink-install: the installed file is a link to the source file
    src = tmp_path / "src" / "params.yaml"
    src.parent.mkdir()
    src.write_bytes(ref_path.read_bytes())
    link = tmp_path / "install_params.yaml"
    link.symlink_to(src)
    assert main(["params", "set", str(link), "clustering_node.step=10", "--namespace",
                 "loki_1", "--in-place"]) == 0
    assert link.is_symlink()
    assert ParamsFile.load(src).node_params("clustering_node", "loki_1").step == 10
    assert [p.name for p in src.parent.glob("params.yaml.*.bak")]  # backup beside the target


def test_set_same_value_is_byte_identical(ref_path, tmp_path):
    out = tmp_path / "same.yaml"
    assert main(["params", "set", str(ref_path), "clustering_node.step=30",
                 "pcl_preprocessing_node.agg_window=2e8", "--out", str(out)]) == 0
    assert out.read_bytes() == ref_path.read_bytes()


def test_set_warns_on_odd_step(ref_path, tmp_path, capsys):
    out = tmp_path / "odd.yaml"
    assert main(["params", "set", str(ref_path), "clustering_node.step=31", "--namespace",
                 "loki_1", "--out", str(out)]) == 0
    assert "warning: loki_1.clustering_node.step: odd step 31" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("clustering_node.step='30.5'", "error: loki_1.clustering_node.step: expected int, got '30.5'"),
        ("clustering_node.stepp=3",
         "error: loki_1.clustering_node.stepp: unknown key; did you mean 'step'?"),
        ("clustering_node.step=30.0", "error: loki_1.clustering_node.step: expected int, got 30.0"),
        ("clustering_node.min_cluster_size=9999",
         "error: loki_1.clustering_node.min_cluster_size: 9999 > max_cluster_size 5000 "
         "(expected min_cluster_size <= max_cluster_size)"),
        ("no_such_node.x=1", "error: loki_1.no_such_node.x: no node 'no_such_node' in namespace "
         "'loki_1'"),
        ("step=3", "error: 'step=3': expected NODE.KEY=VALUE"),
    ],
)
def test_set_error_writes_nothing(ref_path, tmp_path, capsys, assignment, message):
    out = tmp_path / "out.yaml"
    out.write_bytes(b"pre-existing\n")
    rc = main(["params", "set", str(ref_path), "clustering_node.step=10", assignment,
               "--namespace", "loki_1", "--out", str(out), "--overwrite"])
    assert rc == 2
    assert any(line.endswith(message) for line in capsys.readouterr().err.splitlines())
    assert out.read_bytes() == b"pre-existing\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.yaml"]


def test_diff(ref_path, tmp_path, capsys):
    assert main(["params", "diff", str(ref_path), str(ref_path)]) == 0
    assert capsys.readouterr().out == ""
    b = tmp_path / "b.yaml"
    b.write_text(ref_path.read_text()
                 .replace("step: 30", "step: 10", 1)
                 .replace("      debug: false\n\n  map_lookup_node", "\n  map_lookup_node", 1)
                 .replace("      agg_window: 2e8", "      agg_window: 2e8\n      extra: 'x'", 1))
    assert main(["params", "diff", str(ref_path), str(b)]) == 1
    assert capsys.readouterr().out.splitlines() == [
        'loki_1.pcl_preprocessing_node.extra: (absent) -> "x"',
        "loki_1.clustering_node.step: 30 -> 10",
        "loki_1.clustering_node.debug: false -> (absent)",
    ]


def test_entry_points(ref_path, tmp_path):
    """The module and the console script run the same command line."""
    proc = subprocess.run([sys.executable, "-m", "workbench", "params", "check", str(ref_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    script = Path(sys.executable).parent / "workbench"
    if not script.exists():
        pytest.skip(f"console script not installed: {script} (pip install -e .)")
    out = tmp_path / "t.yaml"
    proc = subprocess.run([str(script), "params", "set", str(ref_path), "clustering_node.step=12",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run([str(script), "params", "diff", str(ref_path), str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stdout.splitlines() == ["loki_1.clustering_node.step: 30 -> 12",
                                        "odin_1.clustering_node.step: 30 -> 12"]
