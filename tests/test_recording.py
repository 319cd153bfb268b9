"""Tests of the writer-node recording layout (workbench.io.recording)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from workbench.errors import DataMissingError, WorkbenchError
from workbench.io.recording import (
    Recording,
    RecordingWriter,
    format_stamp,
    parse_stamp,
    read_timestamps,
)
from workbench.sim import Scene, scan_with_labels, simulate
from workbench.sim.generate import frame_rng
from workbench.types import Box3D, Cloud

# -- stamps -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("5.5000", (5, 5000)),  # NOT 5.5 s: nanoseconds are not zero-padded
        ("5.500000000", (5, 500_000_000)),
        ("0.0", (0, 0)),
        ("1700000000.999999999", (1_700_000_000, 999_999_999)),
        (" 12.7 ", (12, 7)),
    ],
)
def test_parse_stamp(text, expected):
    assert parse_stamp(text) == expected


@pytest.mark.parametrize(
    "text", ["5", "5.", ".5", "-1.5", "5.1234567890", "5.5e3", "abc", "5.5.5", ""]
)
def test_parse_stamp_rejects(text):
    with pytest.raises(WorkbenchError, match="stamp"):
        parse_stamp(text)


def test_format_stamp():
    assert format_stamp(5, 5000) == "5.5000"
    assert format_stamp(5, 500_000_000) == "5.500000000"
    assert format_stamp(3, 0) == "3.0"
    for bad in [(5, 1_000_000_000), (5, -1), (-1, 0)]:
        with pytest.raises(WorkbenchError):
            format_stamp(*bad)


@given(st.integers(0, 2**32), st.integers(0, 999_999_999))
def test_stamp_round_trip(sec, nsec):
    assert parse_stamp(format_stamp(sec, nsec)) == (sec, nsec)


def test_bad_timestamps_line_names_file_and_line(tmp_path):
    path = tmp_path / "timestamps.csv"
    path.write_text("1.5, 0\n1.100000000, 1\n1.2 2\n")
    with pytest.raises(WorkbenchError) as err:
        read_timestamps(path)
    msg = str(err.value)
    assert str(path) in msg and ":3:" in msg and "1.2 2" in msg
    path.write_text("1.5, 0\n1.x, 1\n")
    with pytest.raises(WorkbenchError, match=r"timestamps.csv:2:"):
        read_timestamps(path)
    path.write_text("1.5, zero\n")
    with pytest.raises(WorkbenchError, match=r":1:.*counter"):
        read_timestamps(path)
    with pytest.raises(DataMissingError):
        read_timestamps(tmp_path / "nope.csv")


# -- writer and reader --------------------------------------------------------------------------


def _cloud(n: int, seed: int) -> Cloud:
    rng = np.random.default_rng(seed)
    return Cloud(
        points=rng.normal(0, 5, (n, 3)).astype(np.float32),
        fields={
            "intensity": rng.uniform(0, 255, n).astype(np.float32),
            "ring": rng.integers(0, 16, n).astype(np.uint16),
        },
    )


STAMPS = [(5, 5000), (5, 100_005_000), (6, 0)]


@pytest.fixture
def written(tmp_path) -> tuple[Path, list[Cloud], list[list[Box3D]], list[np.ndarray]]:
    clouds = [_cloud(n, k) for k, n in enumerate([50, 0, 7])]
    boxes = [
        [
            Box3D(
                [k + 1.0, 2.0, 0.3],
                [0.5, 0.4, 1.7],
                yaw=0.3 * k,
                label="person",
                score=1.0,
                track_id=0,
            )
        ]
        for k in range(3)
    ]
    labels = [np.where(np.arange(len(c)) % 2 == 0, 0, -1).astype(np.int32) for c in clouds]
    out = tmp_path / "rec"
    with RecordingWriter(out) as w:
        for c, s, b, lab in zip(clouds, STAMPS, boxes, labels, strict=True):
            w.add(c, s, boxes=b, n_points=[int((lab == 0).sum())], labels=lab)
        w.finish({"lidar": "test"})
    return out, clouds, boxes, labels


def test_layout_and_timestamps_text(written):
    out, *_ = written
    names = sorted(p.name for p in (out / "pcl").iterdir())
    assert names == ["pcl000000.pcd", "pcl000001.pcd", "pcl000002.pcd", "timestamps.csv"]
    assert (out / "pcl" / "timestamps.csv").read_text() == "5.5000, 0\n5.100005000, 1\n6.0, 2\n"
    assert (out / "pcl" / "pcl000000.pcd").read_text().splitlines()[10] == "DATA ascii"
    assert sorted(p.name for p in (out / "gt").iterdir()) == [
        f"labels00000{k}.npy" for k in range(3)
    ]
    gt = json.loads((out / "ground_truth.json").read_text())
    assert gt["format"] == "workbench.ground_truth/1" and gt["lidar"] == "test"
    f0 = gt["frames"][0]
    assert f0["index"] == 0 and f0["stamp"] == {"sec": 5, "nanosec": 5000} and f0["n_points"] == 50
    assert f0["boxes"][0]["class"] == "person" and f0["boxes"][0]["n_points"] == 25
    assert not any(p.name.startswith(".") for p in out.parent.iterdir())


def test_read_back_equals_written(written):
    out, clouds, boxes, labels = written
    rec = Recording.open(out)
    assert len(rec) == 3
    assert [p.name for p in rec.frames] == ["pcl000000.pcd", "pcl000001.pcd", "pcl000002.pcd"]
    assert rec.timestamps == STAMPS
    assert rec.stamp(0) == pytest.approx(5.000005)
    for i in range(3):
        got = rec.cloud(i)
        np.testing.assert_array_equal(got.points, clouds[i].points)
        assert list(got.fields) == ["intensity", "ring"]
        for k, v in clouds[i].fields.items():
            assert got.fields[k].dtype == v.dtype
            np.testing.assert_array_equal(got.fields[k], v)
        gb = rec.ground_truth(i)
        assert len(gb) == 1 and gb[0].label == "person" and gb[0].track_id == 0
        np.testing.assert_allclose(gb[0].center, boxes[i][0].center)
        assert gb[0].yaw == pytest.approx(boxes[i][0].yaw)
        np.testing.assert_array_equal(rec.labels(i), labels[i])
    assert rec.ground_truth(1, min_points=1) == []  # the empty cloud saw nothing
    assert rec.gt_points(0) == [25]


def test_missing_folder_and_parts(tmp_path, written):
    with pytest.raises(DataMissingError, match="does not exist"):
        Recording.open(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataMissingError, match="pcl"):
        Recording.open(tmp_path / "empty")
    out, *_ = written
    (out / "pcl" / "timestamps.csv").unlink()
    with pytest.raises(DataMissingError, match="timestamps"):
        Recording.open(out)


def test_count_mismatch_is_an_error(written):
    out, *_ = written
    (out / "pcl" / "pcl000001.pcd").unlink()
    with pytest.raises(WorkbenchError, match=r"3 lines but 2 PCD files.*counter 1"):
        Recording.open(out)


def test_extra_file_without_line_is_an_error(written):
    out, *_ = written
    (out / "pcl" / "pcl000003.pcd").write_bytes((out / "pcl" / "pcl000000.pcd").read_bytes())
    with pytest.raises(WorkbenchError, match="files without a line: pcl000003.pcd"):
        Recording.open(out)


def test_duplicate_counter_and_bad_name(written):
    out, *_ = written
    ts = out / "pcl" / "timestamps.csv"
    good = ts.read_text()
    ts.write_text(good + "7.0, 2\n")
    with pytest.raises(WorkbenchError, match="appears twice"):
        Recording.open(out)
    ts.write_text(good)
    (out / "pcl" / "cloud.pcd").write_text("x")
    with pytest.raises(WorkbenchError, match="cloud.pcd: unexpected file name"):
        Recording.open(out)


def test_counter_gaps_like_a_failed_save_and_player_order(tmp_path):
    # the node's counter advances when a save fails: numbers may skip
    out = tmp_path / "gaps"
    (out / "pcl").mkdir(parents=True)
    from workbench.io.pcd import write_pcd

    for n in (0, 1, 3):
        write_pcd(out / "pcl" / f"pcl{n:06d}.pcd", _cloud(3, n), encoding="ascii")
    (out / "pcl" / "timestamps.csv").write_text("1.0, 0\n1.100000000, 1\n1.300000000, 3\n")
    rec = Recording.open(out)
    assert rec.numbers == [0, 1, 3] and rec.timestamps[2] == (1, 300_000_000)
    assert not rec.has_ground_truth
    with pytest.raises(DataMissingError, match="ground_truth.json"):
        rec.ground_truth(0)
    with pytest.raises(WorkbenchError, match="out of range"):
        rec.cloud(3)


def test_start_counter(tmp_path):
    with RecordingWriter(tmp_path / "r", start_counter=41) as w:
        w.add(_cloud(2, 0), (1, 2))
    assert (tmp_path / "r" / "pcl" / "pcl000041.pcd").is_file()
    assert (tmp_path / "r" / "pcl" / "timestamps.csv").read_text() == "1.2, 41\n"
    assert Recording.open(tmp_path / "r").numbers == [41]


def test_interrupted_writer_leaves_nothing(tmp_path):
    out = tmp_path / "half"
    with pytest.raises(RuntimeError), RecordingWriter(out) as w:
        w.add(_cloud(5, 0), (0, 0))
        raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_non_empty_folder_and_overwrites_on_request(written):
    out, *_ = written
    with pytest.raises(WorkbenchError, match="not empty"):
        RecordingWriter(out)
    with RecordingWriter(out, overwrite=True) as w:
        w.add(_cloud(4, 9), (9, 9))
    rec = Recording.open(out)
    assert len(rec) == 1 and rec.timestamps == [(9, 9)] and not rec.has_ground_truth
    assert not (out / "gt").exists()


def test_bad_labels_shape_is_refused(tmp_path):
    with pytest.raises(WorkbenchError, match="labels"), RecordingWriter(tmp_path / "r") as w:
        w.add(_cloud(5, 0), (0, 0), labels=np.zeros(4, np.int32))
    assert not (tmp_path / "r").exists()


def test_simulated_recording_reads_back_as_generated(tmp_path):
    out = simulate(tmp_path / "sim", frames=3, seed=21, lidar="mid70", rate_hz=10.0, progress=False)
    rec = Recording.open(out)
    assert len(rec) == 3 and [p.name for p in rec.frames][0] == "pcl000000.pcd"
    assert (
        out / "pcl" / "timestamps.csv"
    ).read_text() == "0.0, 0\n0.100000000, 1\n0.200000000, 2\n"
    scene = Scene.from_dict(rec.scene())
    for i in range(3):
        cloud, labels = scan_with_labels(scene, i / 10.0, "mid70", frame_rng(21, i))
        got = rec.cloud(i)
        np.testing.assert_array_equal(got.points, cloud.points)
        for k in ("intensity", "tag", "line"):
            np.testing.assert_array_equal(got.fields[k], cloud.fields[k])
        np.testing.assert_array_equal(rec.labels(i), labels)
        assert rec.gt_entry(i)["n_points"] == len(cloud)


def test_gt_points_unknown_for_hand_made_ground_truth(tmp_path):
    box = Box3D([1.0, 0.0, 0.0], [1.0, 1.0, 1.0], label="box", track_id=3)
    with RecordingWriter(tmp_path / "r") as w:
        w.add(_cloud(3, 0), (0, 0), boxes=[box])
    rec = Recording.open(tmp_path / "r")
    assert rec.gt_points(0) is None
    assert rec.ground_truth(0)[0].track_id == 3 and rec.ground_truth(0)[0].label == "box"
