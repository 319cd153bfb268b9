"""No command loses a user's data: outputs never replace inputs, existing files need
--overwrite, multi-file exports are all or nothing, folders are replaced only when a workbench
command wrote them; every OSError on an output is one line, exit 2."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.io.atomic import (
    MARKER,
    FileSet,
    OutputError,
    OutputFolder,
    atomic_write_text,
    backup_file,
)


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` with its hash (what a refused command must leave alone)."""
    return {str(p.relative_to(folder)): digest(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def one_error_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for n in needles:
        assert n in err[0], err[0]
    assert "Traceback" not in err[0]
    return err[0]


MOT_ROWS = "1,-1,10,10,20,20,0.9,-1,-1,-1\n2,-1,11,10,20,20,0.9,-1,-1,-1\n3,-1,12,10,20,20,0.9,-1,-1,-1\n"


@pytest.fixture
def det_txt(tmp_path):
    path = tmp_path / "det.txt"
    path.write_text(MOT_ROWS)
    return path


# ------------------------------------------------------------------ the write helpers
def test_atomic_write_through_a_symlink_updates_its_target(tmp_path):
    real = tmp_path / "install" / "params.yaml"
    real.parent.mkdir()
    real.write_text("old\n")
    link = tmp_path / "params.yaml"
    link.symlink_to(real)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new\n"


def test_file_set_is_all_or_nothing(tmp_path):
    keep = tmp_path / "a.yaml"
    keep.write_text("before\n")
    blocker = tmp_path / "ro"
    blocker.write_text("a file where a folder is expected")
    with pytest.raises(OSError), FileSet() as fs:
        fs.add(keep, "after\n")
        fs.add(tmp_path / "new.txt", "new\n")
        fs.add(blocker / "cam.yml", "x")  # NotADirectoryError
    assert keep.read_text() == "before\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml", "ro"]  # no temporaries


def test_file_set_restores_replaced_files_when_a_rename_fails(tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("A0")
    b.write_text("B0")
    fs = FileSet()
    fs.add(a, "A1")
    fs.add(b, "B1")
    real_replace, calls = os.replace, []

    def failing_replace(src, dst):
        calls.append(dst)
        if str(dst) == str(b) and len([c for c in calls if str(c) == str(b)]) == 1:
            raise PermissionError(13, "Permission denied", str(b))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(PermissionError):
        fs.commit()
    monkeypatch.setattr(os, "replace", real_replace)
    assert a.read_text() == "A0" and b.read_text() == "B0"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_backup_keeps_the_old_bytes(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_bytes(b"x: 1\n")
    kept = backup_file(f)
    assert kept is not None and kept.name.startswith("p.yaml.") and kept.suffix == ".bak"
    assert kept.read_bytes() == b"x: 1\n"
    assert backup_file(tmp_path / "missing.yaml") is None


def test_output_folder_replaces_only_its_own_files(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, "demo", own_run=True) as f:
        (f.staging / "summary.json").write_text("{}")
        (f.staging / "bev_deployed.png").write_bytes(b"old run")
    assert json.loads((out / MARKER).read_text())["files"] == ["bev_deployed.png", "summary.json"]
    with OutputFolder(out, "demo", own_run=True) as f:  # the next run writes fewer files
        (f.staging / "summary.json").write_text('{"run": 2}')
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "summary.json"]
    (out / "my_notes.txt").write_text("mine")  # a user's file: the folder is no longer ours
    with pytest.raises(OutputError, match="my_notes.txt"):
        OutputFolder(out, "demo", own_run=True)
    assert (out / "my_notes.txt").read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging


def test_output_folder_never_replaces_a_foreign_folder(tmp_path):
    mine = tmp_path / "photos"
    mine.mkdir()
    (mine / "a.jpg").write_bytes(b"\xff\xd8 my photo")
    before = tree(mine)
    for overwrite in (False, True):
        with pytest.raises(OutputError, match="no workbench command wrote"):
            OutputFolder(mine, "sim", overwrite=overwrite)
    assert tree(mine) == before


# ------------------------------------------------------------------ data-loss cases
def test_track_refuses_to_write_over_its_detections(det_txt, capsys):
    before = digest(det_txt)
    assert main(["track", "--det", str(det_txt), "--out", str(det_txt)]) == 2
    one_error_line(capsys, "--out", "is the input --det")
    assert digest(det_txt) == before


def test_track_refuses_an_output_that_is_a_symlink_to_the_input(det_txt, tmp_path, capsys):
    link = tmp_path / "res.txt"
    link.symlink_to(det_txt)
    before = digest(det_txt)
    assert main(["track", "--det", str(det_txt), "--out", str(link)]) == 2
    one_error_line(capsys, "is the input --det")
    assert digest(det_txt) == before


def test_existing_output_needs_overwrite(det_txt, tmp_path, capsys):
    res = tmp_path / "res.txt"
    res.write_text("a user's earlier results\n")
    assert main(["track", "--det", str(det_txt), "--out", str(res)]) == 2
    one_error_line(capsys, "exists", "--overwrite")
    assert res.read_text() == "a user's earlier results\n"
    assert main(["track", "--det", str(det_txt), "--out", str(res), "--overwrite"]) == 0
    assert res.read_text().startswith("1,")


@pytest.mark.parametrize("case", ["missing folder", "folder in the way", "file in the way"])
def test_an_unwritable_output_is_one_line(det_txt, tmp_path, capsys, case):
    blocker = tmp_path / "blocker"
    if case == "missing folder":
        out = tmp_path / "no" / "such" / "res.txt"
    elif case == "folder in the way":
        out = tmp_path / "adir"
        out.mkdir()
    else:
        blocker.write_text("x")
        out = blocker / "res.txt"
    assert main(["track", "--det", str(det_txt), "--out", str(out)]) == 2
    line = one_error_line(capsys, "workbench track: error:")
    assert str(out.name) in line or str(out) in line or "blocker" in line
    assert det_txt.read_text() == MOT_ROWS


def test_tabletop_refuses_to_write_over_its_cloud(tmp_path, capsys):
    from workbench.io.pcd import write_pcd
    from workbench.types import Cloud

    cloud = tmp_path / "c.pcd"
    write_pcd(cloud, Cloud(np.zeros((4, 3), np.float32)))
    before = digest(cloud)
    assert main(["tabletop", "--cloud", str(cloud), "--model", str(tmp_path / "m.skops"),
                 "--out", str(cloud)]) == 2
    one_error_line(capsys, "is the input --cloud")
    assert digest(cloud) == before


def test_detect_never_replaces_its_images(tmp_path, capsys, shared_file):
    model = shared_file("detectors/yolox_nano.onnx")
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    img = imgs / "dog.jpg"
    img.write_bytes(shared_file("detectors/dog.jpg").read_bytes())
    before = tree(imgs)
    for argv in ([str(img), "--mot", str(img)],  # the MOT file onto the image
                 [str(imgs), "--draw", str(imgs)],  # drawings into the images' folder
                 [str(img), "--draw", str(imgs)]):  # the drawing would take the image's name
        assert main(["detect", "--model", str(model), *argv, "--quiet"]) == 2
        one_error_line(capsys, "refusing to write over an input")
        assert tree(imgs) == before


def test_calibrate_intrinsics_refuses_outputs_onto_its_images(tmp_path, capsys, shared_file):
    src = shared_file("opencv_calib/chessboard/left01.jpg").parent
    imgs = tmp_path / "cal"
    imgs.mkdir()
    for p in sorted(src.glob("left*.jpg")):
        (imgs / p.name).write_bytes(p.read_bytes())
    before = tree(imgs)
    for images in (str(imgs / "*.jpg"), str(imgs)):  # a glob, or the folder
        for flag in ("--out", "--opencv"):
            assert main(["calibrate", "intrinsics", "--images", images, "--board",
                         "chessboard:9x6", "--square", "0.025", flag, str(imgs / "left01.jpg"),
                         "--quiet"]) == 2
            one_error_line(capsys, flag, "is the input --images")
            assert tree(imgs) == before


def test_calibrate_intrinsics_writes_all_its_files_or_none(tmp_path, capsys, shared_file):
    src = shared_file("opencv_calib/chessboard/left01.jpg").parent
    blocker = tmp_path / "ro"
    blocker.write_text("a file where the folder of --opencv should be")
    ok = tmp_path / "ok.yaml"
    assert main(["calibrate", "intrinsics", "--images", str(src / "left*.jpg"), "--board",
                 "chessboard:9x6", "--square", "0.025", "--out", str(ok),
                 "--opencv", str(blocker / "cam.yml"), "--quiet"]) == 2
    one_error_line(capsys, "cam.yml")
    assert not ok.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ro"]


def _foreign_folder(tmp_path) -> Path:
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("months of work")
    (mine / "figs").mkdir()
    (mine / "figs" / "plot.png").write_bytes(b"\x89PNG")
    return mine


def test_sim_overwrite_never_deletes_a_folder_it_did_not_write(tmp_path, capsys):
    mine = _foreign_folder(tmp_path)
    before = tree(mine)
    assert main(["sim", "--frames", "1", "--out", str(mine), "--overwrite", "--quiet"]) == 2
    one_error_line(capsys, "no workbench command wrote", "left untouched")
    assert tree(mine) == before
    for sub in (["sim", "calib", "--board", "chessboard:7x5", "--square", "0.1", "--views", "1"],
                ["sim", "tabletop", "--pick-list", "1"]):
        assert main([*sub, "--out", str(mine), "--overwrite"]) == 2
        one_error_line(capsys, "no workbench command wrote")
        assert tree(mine) == before


def test_sim_overwrite_replaces_its_own_folder(tmp_path):
    out = tmp_path / "rec"
    assert main(["sim", "--frames", "1", "--seed", "3", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / MARKER).read_text())["command"] == "sim"
    assert main(["sim", "--frames", "1", "--seed", "3", "--out", str(out), "--quiet"]) == 2
    assert main(["sim", "--frames", "2", "--seed", "3", "--out", str(out), "--quiet",
                 "--overwrite"]) == 0
    assert len(list((out / "pcl").glob("*.pcd"))) == 2


def test_demo_never_writes_into_a_foreign_folder(tmp_path, capsys):
    mine = _foreign_folder(tmp_path)
    before = tree(mine)
    assert main(["demo", "--out", str(mine), "--data", str(tmp_path / "nothing_yet"),
                 "--no-progress"]) == 2
    one_error_line(capsys, "no workbench command wrote")
    assert tree(mine) == before
    assert not (tmp_path / "nothing_yet").exists()  # refused before any work


def test_demo_refuses_its_recording_as_the_output(tmp_path, capsys):
    from workbench.sim import simulate

    rec = simulate(tmp_path / "rec", frames=1, seed=11, lidar="mid70", progress=False)
    before = tree(rec)
    for out in (rec, tmp_path):  # the recording itself, a folder that holds it
        assert main(["demo", "--data", str(rec), "--out", str(out), "--no-progress"]) == 2
        one_error_line(capsys, "--out")
        assert tree(rec) == before


# ------------------------------------------------------------------ every command, output = input
def _cases(tmp_path: Path) -> list[tuple[str, list[str], Path]]:
    """(name, argv, the input named as an output) for every sub-command that writes files."""
    det = tmp_path / "det.txt"
    det.write_text(MOT_ROWS)
    cloud = tmp_path / "c.pcd"
    cloud.write_bytes(b"not read: the command is refused first")
    params = tmp_path / "params.yaml"
    params.write_text("loki_1:\n  clustering_node:\n    ros__parameters:\n      step: 30\n")
    img = tmp_path / "img.jpg"
    img.write_bytes(b"\xff\xd8 not read")
    model = tmp_path / "m.onnx"
    model.write_bytes(b"not read")
    rec = tmp_path / "rec"
    (rec / "pcl").mkdir(parents=True)
    (tmp_path / "lidar_camera.yaml").write_text("a camera file the user named so\n")
    return [
        ("track", ["track", "--det", str(det), "--out", str(det)], det),
        ("detect --mot", ["detect", "--model", str(model), str(img), "--mot", str(img)], img),
        ("detect --mot model", ["detect", "--model", str(model), str(img), "--mot", str(model)],
         model),
        ("tabletop", ["tabletop", "--cloud", str(cloud), "--model", str(model), "--out",
                      str(cloud)], cloud),
        ("tabletop model", ["tabletop", "--cloud", str(cloud), "--model", str(model), "--out",
                            str(model)], model),
        ("calibrate intrinsics --params-out", ["calibrate", "intrinsics", "--images", str(img),
                                               "--board", "chessboard:9x6", "--square", "0.025",
                                               "--params", str(params), "--params-out",
                                               str(params)], params),
        ("calibrate intrinsics --out", ["calibrate", "intrinsics", "--images", str(img),
                                        "--board", "chessboard:9x6", "--square", "0.025",
                                        "--out", str(img)], img),
        ("demo", ["demo", "--data", str(rec), "--out", str(rec)], rec / "pcl"),
        ("demo --params", ["demo", "--params", str(params), "--out", str(tmp_path)], params),
        ("bench --out", ["bench", "lidar", "--kitti", str(det), "--out", str(det)], det),
        ("params set", ["params", "set", str(params), "clustering_node.step=10", "--out",
                        str(params)], params),
        ("calibrate extrinsics --out = recording", ["calibrate", "extrinsics", "--method",
                                                    "target", str(rec), "--board",
                                                    "chessboard:9x6", "--square", "0.06",
                                                    "--out", str(rec)], rec / "pcl"),
        ("calibrate extrinsics export onto --camera", ["calibrate", "extrinsics", "--method",
                                                       "points", "--pairs", str(det), "--camera",
                                                       str(tmp_path / "lidar_camera.yaml"),
                                                       "--out", str(tmp_path)],
         tmp_path / "lidar_camera.yaml"),
        ("calibrate pairs", ["calibrate", "pairs", str(rec), "--board", "chessboard:9x6",
                             "--square", "0.06", "--camera", str(params), "--out", str(params)],
         params),
    ]


def test_every_command_refuses_an_output_that_is_one_of_its_inputs(tmp_path, capsys):
    for name, argv, victim in _cases(tmp_path):
        before = digest(victim) if victim.is_file() else tree(victim)
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2, (name, err)
        assert len(err.strip().splitlines()) == 1 and "input" in err, (name, err)
        assert (digest(victim) if victim.is_file() else tree(victim)) == before, name


# ------------------------------------------------------------------ one line, never a traceback
def _blocked_outputs(tmp_path: Path) -> list[tuple[str, list[str]]]:
    """(name, argv) of every command writing where it cannot: under a file, in a missing
    folder, onto a folder."""
    det = tmp_path / "det.txt"
    det.write_text(MOT_ROWS)
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a folder should be")
    adir = tmp_path / "adir"
    adir.mkdir(exist_ok=True)
    img = tmp_path / "img.jpg"
    img.write_bytes(b"\xff\xd8 not read")
    model = tmp_path / "m.onnx"
    model.write_bytes(b"not read")
    cloud = tmp_path / "c.pcd"
    cloud.write_bytes(b"not read")
    cases = []
    for where, out in (("under a file", blocker / "x.out"), ("missing folder",
                                                           tmp_path / "no" / "x.out"),
                       ("a folder", adir)):
        cases += [
            (f"track, {where}", ["track", "--det", str(det), "--out", str(out)]),
            (f"detect --mot, {where}", ["detect", "--model", str(model), str(img), "--mot",
                                        str(out)]),
            (f"tabletop --out, {where}", ["tabletop", "--cloud", str(cloud), "--model",
                                          str(model), "--out", str(out)]),
            (f"tabletop --train --model, {where}", ["tabletop", "--train", "5", "--model",
                                                    str(out)]),
            (f"bench --out, {where}", ["bench", "fusion", "--out", str(out)]),
            (f"calibrate intrinsics --opencv, {where}", ["calibrate", "intrinsics", "--images",
                                                         str(img), "--board", "chessboard:9x6",
                                                         "--square", "0.025", "--opencv",
                                                         str(out)]),
        ]
    cases += [("calibrate extrinsics --out under a file",
               ["calibrate", "extrinsics", "--method", "points", "--pairs", str(det),
                "--camera", str(img), "--out", str(blocker / "calib")]),
              ("calibrate pairs --out under a file",
               ["calibrate", "pairs", str(tmp_path / "rec"), "--board", "chessboard:9x6",
                "--square", "0.06", "--out", str(blocker / "pairs.csv")])]
    for where, out in (("a file", blocker), ("under a file", blocker / "sub")):
        cases += [(f"sim, {where}", ["sim", "--frames", "1", "--out", str(out), "--quiet"]),
                  (f"demo, {where}", ["demo", "--data", str(tmp_path / "none"), "--out",
                                      str(out), "--no-progress"])]
    return cases


def test_every_unwritable_output_is_one_line_before_any_work(tmp_path, capsys):
    for name, argv in _blocked_outputs(tmp_path):
        before = tree(tmp_path)
        rc = main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, (name, err)
        assert len(err) == 1 and err[0].startswith("workbench "), (name, err)
        assert tree(tmp_path) == before, name  # nothing written, nothing generated
        assert not (tmp_path / "none").exists(), name


@pytest.mark.parametrize("argv, needle", [
    (["sim", "--seed", "-1", "--out", "x"], "argument --seed: expected a seed in [0, 4294967295]"),
    (["sim", "--frames", "99999999999", "--out", "x"], "argument --frames: expected at most"),
    (["fuse", "--data", "x", "--frames", "0-99999999999"], "--frames: range 0-99999999999"),
    (["demo", "--iou", "-1"], "argument --iou: expected an IoU in (0, 1]"),
    (["demo", "--iou", "0"], "argument --iou: expected an IoU in (0, 1]"),
    (["fuse", "--data", "x", "--conf", "nan"], "argument --conf: expected a finite number"),
    (["fuse", "--data", "x", "--conf", "2"], "argument --conf: expected a value in [0, 1]"),
    (["track", "--det", "d.txt", "--out", "r.txt", "--tracker", "deepsort", "--n-init", "0"],
     "argument --n-init: expected an integer >= 1"),
    (["bench", "lidar", "--repeat", "0"], "argument --repeat: expected an integer >= 1"),
])  # fmt: skip
def test_bad_numbers_are_one_line_at_the_parser(tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_a_binary_file_where_text_is_expected_is_one_line(tmp_path, capsys):
    det = tmp_path / "det.txt"
    det.write_bytes(bytes(range(256)) * 8)
    assert main(["track", "--det", str(det), "--out", str(tmp_path / "r.txt")]) == 2
    one_error_line(capsys, "workbench track: error:")


def test_help_states_the_exit_codes(capsys):
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "Exit codes: 0 done; 1 the run worked but fails its own quality check" in text
    assert "2 bad input" in text and "--overwrite" in text
