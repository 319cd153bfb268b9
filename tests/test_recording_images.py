"""The image/ folder of recordings (workbench.io.recording): reading, pairing, writing."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import DataMissingError, WorkbenchError
from workbench.io.pcd import write_pcd
from workbench.io.recording import Recording, RecordingWriter, pair_by_stamp
from workbench.types import Box3D, Cloud

BASE_NS = 1_700_000_000 * 10**9 + 950_000_000  # crosses a second boundary during the recording
CLOUD_NS = [BASE_NS + k * 100_000_000 + (k % 3) * 1_000_000 for k in range(10)]  # 10 Hz, jitter
IMAGE_OFFSET_NS = 7_000_000  # the camera runs 7 ms after the LiDAR
FIRST_IMAGE = 3  # images start 0.1 s after the first cloud
MISSING_IMAGE = 12  # the image that goes with cloud 4 was never saved
SLOP = 0.02


def _stamp(ns: int) -> str:
    return f"{ns // 10**9}.{ns % 10**9}"  # the writer node: nanoseconds not zero-padded


def _image(k: int) -> np.ndarray:
    img = np.zeros((12, 16, 3), np.uint8)
    img[:, :, 0] = 8 * k  # distinguishable per file
    img[:, :, 2] = 255 - 8 * k
    return img


def _cloud(n: int, seed: int) -> Cloud:
    rng = np.random.default_rng(seed)
    return Cloud(points=rng.normal(0, 3, (n, 3)).astype(np.float32),
                 fields={"intensity": rng.uniform(0, 255, n).astype(np.float32)})


@pytest.fixture
def hand_made(tmp_path) -> Path:
    """Clouds at 10 Hz, images at 30 Hz (one missing), written without the workbench writer."""
    root = tmp_path / "rec"
    (root / "pcl").mkdir(parents=True)
    (root / "image").mkdir()
    lines = []
    for k, ns in enumerate(CLOUD_NS):
        write_pcd(root / "pcl" / f"pcl{k:06d}.pcd", _cloud(4, k), encoding="ascii")
        lines.append(f"{_stamp(ns)}, {k}\n")
    (root / "pcl" / "timestamps.csv").write_text("".join(lines))
    lines = []
    for n in range(FIRST_IMAGE, 30):
        if n == MISSING_IMAGE:  # counter skips: the save failed
            continue
        ns = BASE_NS + n * 100_000_000 // 3 + IMAGE_OFFSET_NS
        cv2.imwrite(str(root / "image" / f"frame{n:06d}.jpg"), _image(n))
        lines.append(f"{_stamp(ns)}, {n}\n")
    lines.insert(5, lines.pop(0))  # line order does not matter, the counter does
    (root / "image" / "timestamps.csv").write_text("".join(lines))
    return root


def test_hand_made_images_read_like_the_players(hand_made):
    rec = Recording.open(hand_made)
    expected_numbers = [n for n in range(FIRST_IMAGE, 30) if n != MISSING_IMAGE]
    assert rec.n_images == len(expected_numbers) == 26
    assert rec.image_numbers == expected_numbers
    assert [p.name for p in rec.images] == [f"frame{n:06d}.jpg" for n in expected_numbers]
    assert rec.image_path(0) == hand_made / "image" / "frame000003.jpg"
    first_ns = BASE_NS + FIRST_IMAGE * 100_000_000 // 3 + IMAGE_OFFSET_NS
    assert rec.image_timestamps[0] == (first_ns // 10**9, first_ns % 10**9)
    assert rec.image_stamp(0) == pytest.approx(first_ns * 1e-9, abs=1e-6)
    img = rec.image(-1)
    assert img.dtype == np.uint8 and img.shape == (12, 16, 3)
    np.testing.assert_array_equal(img, cv2.imread(str(hand_made / "image" / "frame000029.jpg")))
    assert abs(img[..., 0].mean() - 8 * 29) <= 3 and abs(img[..., 2].mean() - (255 - 8 * 29)) <= 3
    assert len(rec) == 10 and rec.camera_path is None
    assert "26 images" in repr(rec)


def test_out_of_sync_stamps_pair_correctly(hand_made):
    rec = Recording.open(hand_made)
    pairing = rec.pair_frames(slop=SLOP)
    # expected by construction: cloud k goes with image counter 3k (7 ms later, minus jitter);
    # cloud 0 precedes the first image, cloud 4's image was never saved
    index_of = {n: i for i, n in enumerate(rec.image_numbers)}
    expected = []
    for k, ns in enumerate(CLOUD_NS):
        n = 3 * k
        if n in index_of:
            dt_ns = BASE_NS + n * 100_000_000 // 3 + IMAGE_OFFSET_NS - ns
            expected.append((k, index_of[n], dt_ns * 1e-9))
    assert [(c, i) for c, i, _ in pairing.pairs] == [(c, i) for c, i, _ in expected]
    np.testing.assert_allclose([dt for *_, dt in pairing.pairs], [dt for *_, dt in expected],
                               atol=1e-12)
    assert pairing.unpaired_clouds == [0, 4]
    used = {i for _, i, _ in expected}
    assert pairing.unpaired_images == [i for i in range(rec.n_images) if i not in used]
    assert len(pairing) == 8 and pairing.max_abs_dt <= SLOP
    assert "8 pairs" in str(pairing) and "2 clouds" in str(pairing)
    # a slop too small for the 7 ms offset pairs nothing; never shifted to make pairs
    none = rec.pair_frames(slop=0.004)
    assert none.pairs == [] and none.unpaired_clouds == list(range(10))
    # a wide slop lets cloud 4 take its nearest free neighbour (26 ms before its lost image)
    wide = rec.pair_frames(slop=0.03)
    assert (4, index_of[11], pytest.approx((BASE_NS + 1_100_000_000 // 3 + IMAGE_OFFSET_NS
                                            - CLOUD_NS[4]) * 1e-9)) in wide.pairs
    assert wide.unpaired_clouds == [0]


def test_each_image_is_used_once_nearest_first():
    ms = 1_000_000
    clouds = [(0, 0), (0, 30 * ms)]
    images = [(0, 20 * ms), (0, 100 * ms)]
    p = pair_by_stamp(clouds, images, slop=0.05)
    # both clouds want image 0; cloud 1 is nearer (10 ms < 20 ms); cloud 0 has nothing else
    assert p.pairs == [(1, 0, pytest.approx(-0.01))]
    assert p.unpaired_clouds == [0] and p.unpaired_images == [1]
    # the slop is inclusive, compared in integer nanoseconds
    p = pair_by_stamp([(1, 999_999_990)], [(2, 49_999_990)], slop=0.05)
    assert p.pairs == [(0, 0, pytest.approx(0.05))]
    assert pair_by_stamp([(1, 999_999_990)], [(2, 49_999_991)], slop=0.05).pairs == []
    assert pair_by_stamp([], [(0, 0)], 0.1).unpaired_images == [0]
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(WorkbenchError, match="slop"):
            pair_by_stamp(clouds, images, bad)


stamps_ns = st.lists(st.integers(0, 2_000_000_000), max_size=25)


@settings(max_examples=200, deadline=None)
@given(stamps_ns, stamps_ns, st.integers(0, 300_000_000))
def test_pairing_properties(cloud_ns, image_ns, slop_ns):
    """Within the slop, one-to-one, complete report, and no pair left that could be made."""
    to_stamp = [(ns // 10**9, ns % 10**9) for ns in cloud_ns]
    ti = [(ns // 10**9, ns % 10**9) for ns in image_ns]
    p = pair_by_stamp(to_stamp, ti, slop_ns * 1e-9)
    cs = [c for c, _, _ in p.pairs]
    im = [i for _, i, _ in p.pairs]
    assert len(set(cs)) == len(cs) and len(set(im)) == len(im)
    assert sorted(cs + p.unpaired_clouds) == list(range(len(cloud_ns)))
    assert sorted(im + p.unpaired_images) == list(range(len(image_ns)))
    for c, i, dt in p.pairs:
        assert abs(image_ns[i] - cloud_ns[c]) <= slop_ns
        assert dt == pytest.approx((image_ns[i] - cloud_ns[c]) * 1e-9, abs=1e-12)
    for c in p.unpaired_clouds:  # maximal: nothing free within the slop
        assert all(abs(image_ns[i] - cloud_ns[c]) > slop_ns for i in p.unpaired_images)
    # nearest first: no unpaired image is nearer to a paired cloud than its partner
    for c, i, _ in p.pairs:
        d = abs(image_ns[i] - cloud_ns[c])
        assert all(abs(image_ns[j] - cloud_ns[c]) >= d for j in p.unpaired_images)


# -- bad folders --------------------------------------------------------------------------------


def test_listed_image_missing_is_reported(hand_made):
    (hand_made / "image" / "frame000005.jpg").unlink()
    with pytest.raises(WorkbenchError, match=r"image/timestamps.csv: 26 lines but 25 JPEG files"
                       r".*lines without a file: counter 5"):
        Recording.open(hand_made)


def test_unlisted_image_is_reported(hand_made):
    cv2.imwrite(str(hand_made / "image" / f"frame{MISSING_IMAGE:06d}.jpg"), _image(0))
    with pytest.raises(WorkbenchError, match=r"files without a line: frame000012\.jpg"):
        Recording.open(hand_made)


def test_other_image_folder_problems(hand_made):
    ts = hand_made / "image" / "timestamps.csv"
    good = ts.read_text()
    ts.write_text(good + "1.0, 3\n")
    with pytest.raises(WorkbenchError, match=r"image/timestamps.csv: file counter 3 appears twice"):
        Recording.open(hand_made)
    ts.write_text(good.replace(", 20\n", " 20\n"))
    with pytest.raises(WorkbenchError, match=r"image/timestamps.csv:\d+: expected"):
        Recording.open(hand_made)
    ts.unlink()
    with pytest.raises(DataMissingError, match=r"image/timestamps.csv: timestamps file missing"):
        Recording.open(hand_made)
    ts.write_text(good)
    (hand_made / "image" / "snapshot.jpg").write_bytes(b"x")
    with pytest.raises(WorkbenchError, match="snapshot.jpg: unexpected file name, expected frameNNNNNN"):
        Recording.open(hand_made)
    (hand_made / "image" / "snapshot.jpg").unlink()
    (hand_made / "image" / "frame000007.jpg").write_bytes(b"not a jpeg")
    rec = Recording.open(hand_made)
    with pytest.raises(WorkbenchError, match=r"frame000007\.jpg: not an image"):
        rec.image(4)
    with pytest.raises(WorkbenchError, match="image 26 out of range"):
        rec.image(26)


def test_pcl_only_recording_has_no_images(tmp_path):
    with RecordingWriter(tmp_path / "r") as w:
        w.add(_cloud(3, 0), (1, 0))
        w.add(_cloud(3, 1), (1, 100_000_000))
    rec = Recording.open(tmp_path / "r")
    assert not (tmp_path / "r" / "image").exists()
    assert rec.n_images == 0 and rec.images == [] and rec.camera_path is None
    p = rec.pair_frames(slop=1.0)
    assert p.pairs == [] and p.unpaired_clouds == [0, 1] and p.unpaired_images == []
    with pytest.raises(DataMissingError, match="no images"):
        rec.image(0)
    with pytest.raises(DataMissingError, match="no images"):
        rec.image_stamp(0)


# -- writer -------------------------------------------------------------------------------------


def _smooth(k: int) -> np.ndarray:
    y, x = np.mgrid[0:48, 0:64]
    img = np.stack([x * 3 + k, y * 4, (x + y) * 2], axis=2)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_writer_round_trip(tmp_path):
    out = tmp_path / "rec"
    info = b"image_width: 64\nimage_height: 48\ncamera_name: cam\n"
    with RecordingWriter(out, start_image_counter=5) as w:
        for k in range(3):
            w.add(_cloud(5, k), (2, k * 100_000_000), boxes=[Box3D([1, 0, 0], [1, 1, 1])],
                  extra={"image": f"image/frame{5 + 3 * k:06d}.jpg",
                         "boxes_2d": [[1.0, 2.0, 30.0, 40.0]]})
        for k in range(9):
            assert w.add_image(_smooth(k), (2, k * 33_333_333 + 1000)) == 5 + k
        assert w.write_file("camera_info.yaml", info) == out / "camera_info.yaml"
        w.write_file("gt/masks/mask000000.png", cv2.imencode(".png", np.eye(4, dtype=np.uint8))[1].tobytes())
        assert not out.exists()  # nothing appears before finish
    assert sorted(p.name for p in (out / "image").iterdir()) == [
        *(f"frame{n:06d}.jpg" for n in range(5, 14)), "timestamps.csv"]
    assert (out / "image" / "timestamps.csv").read_text().splitlines()[:2] == [
        "2.1000, 5", "2.33334333, 6"]
    rec = Recording.open(out)
    assert rec.n_images == 9 and rec.image_numbers == list(range(5, 14))
    assert rec.camera_path == out / "camera_info.yaml"
    assert rec.camera_path.read_bytes() == info
    assert (out / "gt" / "masks" / "mask000000.png").is_file()
    for k in range(9):
        got = rec.image(k)
        assert got.shape == (48, 64, 3) and got.dtype == np.uint8
        assert np.abs(got.astype(int) - _smooth(k)).mean() < 2.0  # JPEG at quality 95
    assert rec.image_stamp(1) == pytest.approx(2.033334333)
    entry = rec.gt_entry(1)
    assert entry["image"] == "image/frame000008.jpg" and entry["boxes_2d"] == [[1.0, 2.0, 30.0, 40.0]]
    assert len(rec.ground_truth(1)) == 1
    pairing = rec.pair_frames(slop=0.01)
    assert [(c, i) for c, i, _ in pairing.pairs] == [(0, 0), (1, 3), (2, 6)]
    # quality is passed to the encoder: a lower one gives a smaller file
    with RecordingWriter(tmp_path / "q") as w:
        w.add_image(_smooth(0) + np.random.default_rng(0).integers(0, 40, (48, 64, 3), np.uint8),
                    (0, 0), quality=10)
        w.add_image(_smooth(0) + np.random.default_rng(0).integers(0, 40, (48, 64, 3), np.uint8),
                    (0, 1), quality=100)
    sizes = [p.stat().st_size for p in sorted((tmp_path / "q" / "image").glob("*.jpg"))]
    assert sizes[0] < sizes[1]
    # grey images are written too (and read back as BGR)
    with RecordingWriter(tmp_path / "g") as w:
        w.add(_cloud(2, 0), (0, 0))
        w.add_image(np.full((8, 8), 128, np.uint8), (0, 0))
    assert Recording.open(tmp_path / "g").image(0).shape == (8, 8, 3)


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda w: w.add_image(np.zeros((8, 8, 3), np.float32), (0, 0)), "uint8"),
        (lambda w: w.add_image(np.zeros((8, 8, 4), np.uint8), (0, 0)), r"\(H, W, 3\)"),
        (lambda w: w.add_image(np.zeros((0, 8, 3), np.uint8), (0, 0)), "empty"),
        (lambda w: w.add_image(np.zeros((8, 8, 3), np.uint8), (0, 0), quality=101), "quality"),
        (lambda w: w.add_image(np.zeros((8, 8, 3), np.uint8), (0, 10**9)), "stamp"),
        (lambda w: w.write_file("../escape.txt", b"x"), "relative path inside"),
        (lambda w: w.write_file("/tmp/abs.txt", b"x"), "relative path inside"),
        (lambda w: w.write_file("", b"x"), "relative path inside"),
        (lambda w: w.write_file("pcl/extra.pcd", b"x"), "managed by the writer"),
        (lambda w: w.write_file("image/frame000000.jpg", b"x"), "managed by the writer"),
        (lambda w: w.write_file("ground_truth.json", b"{}"), "managed by the writer"),
        (lambda w: w.write_file("notes.txt", "text"), "must be bytes"),
        (lambda w: w.add(_cloud(2, 0), (0, 0), extra={"stamp": 1}), "set by the writer"),
        (lambda w: w.add(_cloud(2, 0), (0, 0), extra={"x": object()}), "JSON"),
    ],
)
def test_writer_refuses_bad_input_and_leaves_nothing(tmp_path, call, pattern):
    out = tmp_path / "r"
    with pytest.raises(WorkbenchError, match=pattern), RecordingWriter(out) as w:
        w.add(_cloud(2, 0), (0, 0))
        w.add_image(np.zeros((8, 8, 3), np.uint8), (0, 0))
        w.write_file("camera_info.yaml", b"x: 1\n")
        call(w)
    assert list(tmp_path.iterdir()) == []  # no recording, no staging folder, nothing outside


def test_interrupted_writer_with_images_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), RecordingWriter(tmp_path / "r") as w:
        w.add_image(_smooth(0), (0, 0))
        w.write_file("camera_info.yaml", b"x: 1\n")
        raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
    w = RecordingWriter(tmp_path / "s")
    w.finish()
    with pytest.raises(WorkbenchError, match="already finished"):
        w.add_image(_smooth(0), (0, 0))
    with pytest.raises(WorkbenchError, match="already finished"):
        w.write_file("a.txt", b"")


def test_reader_tolerates_extra_ground_truth_keys(tmp_path):
    with RecordingWriter(tmp_path / "r") as w:
        w.add(_cloud(3, 0), (0, 0), boxes=[Box3D([1, 0, 0], [1, 1, 1], label="box")])
        w.add_image(_smooth(0), (0, 0))
        w.finish({"lidar": "mid70"})
    path = tmp_path / "r" / "ground_truth.json"
    gt = json.loads(path.read_text())
    gt["T_cam_lidar"] = np.eye(4).tolist()
    gt["camera"] = {"image_width": 64}
    gt["frames"][0]["boxes_2d"] = [{"id": 0, "box": [1, 2, 3, 4]}]
    gt["frames"][0]["boxes"][0]["visible_2d"] = [1, 2, 3, 4]
    path.write_text(json.dumps(gt))
    rec = Recording.open(tmp_path / "r")
    assert rec.meta["T_cam_lidar"] == np.eye(4).tolist() and rec.meta["lidar"] == "mid70"
    assert rec.gt_entry(0)["boxes_2d"] == [{"id": 0, "box": [1, 2, 3, 4]}]
    assert rec.ground_truth(0)[0].label == "box"
