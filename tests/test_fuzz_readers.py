"""Seeded mutation fuzzing of every file reader: bad bytes end in a WorkbenchError, never a crash.

Each reader starts from small valid seed files written here (with the package's own writers or
as literal text) and reads ``N_MUTANTS`` mutants of them, drawn with a seeded numpy Generator:
byte flips, truncation at a random offset, a line deleted or duplicated, and a number replaced
by a special value (nan, inf, -inf, 1e308, -0, 99999999999999999999, nothing, a huge count).
A mutant that parses or raises :class:`workbench.errors.WorkbenchError` (any subclass) passes;
any other exception fails the test, listing the mutation and the exception. The per-reader
counts (parsed / rejected / other) are printed at the end of the module.
"""

from __future__ import annotations

import functools
import re
import shutil
import traceback
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from workbench.errors import WorkbenchError

#: Mutants per reader.
N_MUTANTS = 1000

SPECIALS = (b"nan", b"inf", b"-inf", b"1e308", b"-0", b"99999999999999999999", b"",
            b"2147483648", b"1000000000", b"-1", b".nan", b"0")
NUMBER = re.compile(rb"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")
KINDS = ("flip", "truncate", "delete_line", "duplicate_line", "special_number", "two")


# ------------------------------------------------------------------------------ mutations


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [b""]


def mutate(data: bytes, rng: np.random.Generator, kind: str | None = None) -> tuple[bytes, str]:
    """One mutant of ``data`` and a description of what was done."""
    kind = kind or str(rng.choice(KINDS))
    n = len(data)
    if kind == "two":
        first, d1 = mutate(data, rng, str(rng.choice(KINDS[:-1])))
        second, d2 = mutate(first, rng, str(rng.choice(KINDS[:-1])))
        return second, f"{d1} + {d2}"
    if kind == "flip" and n:
        buf = bytearray(data)
        where = sorted(int(i) for i in rng.integers(0, n, int(rng.integers(1, 5))))
        for i in where:
            buf[i] ^= int(rng.integers(1, 256))
        return bytes(buf), f"flip bytes at {where}"
    if kind == "truncate" and n:
        k = int(rng.integers(0, n))
        return data[:k], f"truncate at {k} of {n}"
    if kind in ("delete_line", "duplicate_line"):
        lines = _lines(data)
        i = int(rng.integers(0, len(lines)))
        if kind == "delete_line":
            return b"".join(lines[:i] + lines[i + 1:]), f"delete line {i + 1}"
        return b"".join(lines[: i + 1] + lines[i:]), f"duplicate line {i + 1}"
    if kind == "special_number":
        spans = [m.span() for m in NUMBER.finditer(data)]
        if spans:
            a, b = spans[int(rng.integers(0, len(spans)))]
            value = SPECIALS[int(rng.integers(0, len(SPECIALS)))]
            return (data[:a] + value + data[b:],
                    f"number {data[a:b][:20]!r} at byte {a} -> {value!r}")
    return mutate(data, rng, "flip" if n else "duplicate_line")


# ------------------------------------------------------------------------------ the harness


@dataclass
class Reader:
    """A reader under fuzzing: seed folders (file name -> bytes) and how to read one."""

    name: str
    seeds: Callable[[Path], list[dict[str, bytes]]]
    read: Callable[[Path], object]
    targets: tuple[str, ...] | None = None  # the files to mutate (default every file)


@pytest.fixture(scope="module")
def fuzz_counts(request):
    counts: dict[str, dict[str, int]] = {}
    yield counts
    if not counts:
        return
    lines = ["", "fuzz counts (inputs / parsed / rejected / other):"]
    for name, c in counts.items():
        lines.append(f"  {name:<20} {c['inputs']:>5} {c['parsed']:>7} {c['rejected']:>9} "
                     f"{c['other']:>6}")
    text = "\n".join(lines)
    capture = request.config.pluginmanager.getplugin("capturemanager")
    if capture is not None:
        with capture.global_and_fixture_disabled():
            print(text, flush=True)
    else:  # pragma: no cover
        print(text)


def run_fuzz(reader: Reader, folder: Path, counts: dict, n: int = N_MUTANTS) -> None:
    rng = np.random.default_rng(zlib.crc32(reader.name.encode()))
    seeds = reader.seeds(folder / "seeds")
    for seed in seeds:  # every seed parses: else the fuzzing starts from a broken file
        work = _write(folder / "work", seed)
        reader.read(work)
    c = {"inputs": 0, "parsed": 0, "rejected": 0, "other": 0}
    failures = []
    for i in range(n):
        s = int(rng.integers(0, len(seeds)))
        files = dict(seeds[s])
        names = [t for t in (reader.targets or tuple(files)) if t in files]
        target = names[int(rng.integers(0, len(names)))]
        files[target], how = mutate(files[target], rng)
        work = _write(folder / "work", files)
        c["inputs"] += 1
        try:
            reader.read(work)
        except WorkbenchError:
            c["rejected"] += 1
        except Exception as exc:  # noqa: BLE001 - the point of the test
            c["other"] += 1
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            failures.append(f"#{i} seed {s} {target}: {how}: {type(exc).__name__}: "
                            f"{str(exc)[:160]} (at {Path(tb.filename).name}:{tb.lineno})")
        else:
            c["parsed"] += 1
    counts[reader.name] = c
    assert not failures, (f"{reader.name}: {len(failures)} of {n} mutants raised "
                          "something other than a WorkbenchError:\n" + "\n".join(failures[:40]))


def _write(folder: Path, files: dict[str, bytes]) -> Path:
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name, data in files.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    return folder


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# ------------------------------------------------------------------------------ seeds


def _pcd_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.pcd import write_pcd
    from workbench.types import Cloud

    rng = np.random.default_rng(1)
    cloud = Cloud(points=rng.uniform(-5, 5, (12, 3)).astype(np.float32),
                  fields={"intensity": rng.uniform(0, 255, 12).astype(np.float32),
                          "ring": rng.integers(0, 16, 12).astype(np.uint16)})
    out = []
    for enc in ("ascii", "binary", "binary_compressed"):
        folder.mkdir(parents=True, exist_ok=True)
        write_pcd(folder / f"{enc}.pcd", cloud, encoding=enc)
        out.append({"c.pcd": (folder / f"{enc}.pcd").read_bytes()})
    return out


def _read_pcd(work: Path) -> object:
    from workbench.io.pcd import read_pcd

    return read_pcd(work / "c.pcd")


PARAMS_TEXT = b"""/loki_1/clustering_node:
  ros__parameters:
    tresh: 0.5
    step: 30
    min_cluster: 10
    max_cluster: 25000
    topics: [/points, /boxes]
    use_sim_time: false
/loki_1/projection_node:
  ros__parameters:
    time_toll: 0.05
    K: [410.0, 0.0, 320.5, 0.0, 412.0, 240.5, 0.0, 0.0, 1.0]
"""


def _read_params(work: Path) -> object:
    from workbench.params.rosyaml import ParamsFile

    pf = ParamsFile.from_bytes((work / "p.yaml").read_bytes(), "p.yaml")
    return pf.nodes()


def _camera() -> object:
    from workbench.camera import CameraModel

    K = np.array([[410.0, 0.0, 320.5], [0.0, 412.0, 240.5], [0.0, 0.0, 1.0]])
    return CameraModel(K=K, D=np.array([-0.12, 0.03, 0.001, -0.002, 0.0]), width=640,
                       height=480, name="cam")


def _camera_info_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.calibration import camera_info_text

    return [{"c.yaml": camera_info_text(_camera()).encode()}]


def _read_camera_info(work: Path) -> object:
    from workbench.io.calibration import read_camera_info

    return read_camera_info(work / "c.yaml")


def _opencv_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.calibration import opencv_yaml_text

    return [{"c.yaml": opencv_yaml_text(_camera()).encode()}]


def _read_opencv(work: Path) -> object:
    from workbench.io.calibration import read_opencv_yaml

    return read_opencv_yaml(work / "c.yaml")


MOT_RESULT = b"""1,1,10.5,20,30,60,-1,-1,-1,-1
1,2,100,20,30.25,60,-1,-1,-1,-1
2,1,12,21,30,60,-1,-1,-1,-1
2,2,101,22,31,61,-1,-1,-1,-1
3,1,14,22,30,60,-1,-1,-1,-1
"""
MOT_GT = b"""1,1,10,20,30,60,1,1,0.9
1,2,100,20,30,60,1,1,1.0
2,1,12,21,30,60,0,1,0.5
3,2,104,22,31,61,1,1,0.25
"""
MOT_DET = b"""1,-1,10,20,30,60,0.9,-1,-1,-1
1,-1,11,21,30,60,0.4,-1,-1,-1
2,-1,12,21,30,60,0.8,-1,-1,-1
"""


def _read_mot(work: Path) -> object:
    from workbench.io.mot import read_mot

    return read_mot(work / "m.txt")


def _poses_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.poses import Poses, format_poses

    rng = np.random.default_rng(2)
    q = rng.normal(size=(4, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    stamps = np.array([100_000_000_000 + k * 100_000_000 for k in range(4)], dtype=np.int64)
    poses = Poses.from_xyz_quat(stamps, rng.uniform(-3, 3, (4, 3)), q)
    return [{"poses.csv": format_poses(poses).encode()}]


def _read_poses(work: Path) -> object:
    from workbench.io.poses import read_poses

    return read_poses(work / "poses.csv")


def _map_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.maps import OccupancyMap, write_nav2_map

    data = np.array([[0, 100, -1], [0, 0, 100]], dtype=np.int8)
    out = []
    for mode in ("trinary", "raw"):
        sub = folder / mode
        sub.mkdir(parents=True, exist_ok=True)
        write_nav2_map(sub / "map.yaml", OccupancyMap(data, 0.05, np.array([-1.0, 2.0, 0.0]),
                                                      mode=mode))
        out.append(_files(sub))
    out.append({"map.yaml": b"image: map.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\n"
                            b"occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 1\n"
                            b"mode: scale\n",
                "map.pgm": b"P2\n# ascii\n3 2\n255\n0 254 205\n100 30 254\n"})
    return out


def _read_map(work: Path) -> object:
    from workbench.io.maps import read_nav2_map

    return read_nav2_map(work / "map.yaml")


KITTI_CALIB = b"""P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_to_velo: 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
"""
KITTI_LABELS = b"""Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59
Pedestrian 0.00 1 0.21 423.17 173.67 433.17 224.03 1.87 0.50 0.90 -5.87 1.63 23.11 -0.03
Cyclist 0.50 2 1.05 100.00 150.00 180.00 250.00 1.70 0.60 1.80 -9.10 1.70 15.20 1.20
DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10
"""
KITTI_RESULTS = b"""Car -1 -1 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59 0.93
Van -1 -1 0.5 10 20 30 40 2.1 1.9 4.8 3.0 1.6 20.0 0.3 0.41
"""


@functools.cache
def _kitti_calib():
    import tempfile

    from workbench.io.kitti import read_kitti_calib

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calib.txt"
        p.write_bytes(KITTI_CALIB)
        return read_kitti_calib(p)


def _read_kitti_calib(work: Path) -> object:
    from workbench.io.kitti import read_kitti_calib

    return read_kitti_calib(work / "calib.txt")


def _kitti_labels_reader() -> Callable[[Path], object]:
    calib = _kitti_calib()

    def read(work: Path) -> object:
        from workbench.io.kitti import read_kitti_labels

        return read_kitti_labels(work / "label.txt", calib)

    return read


def _velodyne_seeds(folder: Path) -> list[dict[str, bytes]]:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30, 30, (40, 4)).astype("<f4")
    return [{"v.bin": pts.tobytes()}]


def _read_velodyne(work: Path) -> object:
    from workbench.io.kitti import read_kitti_velodyne

    return read_kitti_velodyne(work / "v.bin")


def _timestamps_seeds(folder: Path) -> list[dict[str, bytes]]:
    from workbench.io.recording import format_timestamps

    rows = [((1_700_000_000 + k, 123_456_789 * k % 1_000_000_000), k) for k in range(6)]
    return [{"timestamps.csv": format_timestamps(rows).encode()}]


def _read_timestamps(work: Path) -> object:
    from workbench.io.recording import read_timestamps

    return read_timestamps(work / "timestamps.csv")


PICK_LIST = b"""object_list:
  - name: biscuits
    group: red
  - name: soap
    group: green
  - name: glue
    group: red
"""
DROPBOX = b"""dropbox:
  - name: left
    group: red
    position: [0.0, 0.71, 0.605]
  - name: right
    group: green
    position: [0.0, -0.71, 0.605]
"""


def _read_pick(work: Path) -> object:
    from workbench.recognize.pick import read_dropbox, read_pick_list

    if (work / "dropbox.yaml").exists():
        return read_dropbox(work / "dropbox.yaml")
    return read_pick_list(work / "pick_list.yaml")


COLOR_RANGES = b"""# HSV ranges of the coloured blocks
red: [0, 10, 175, 255, 70, 255]
green: [40, 80, 100, 255, 50, 255]
blue: [100, 130, 150, 255, 40, 255]
"""
COLOR_LABELS = b"""red: 1
green: [2, 3]
blue: 4
"""


def _read_color(work: Path) -> object:
    from workbench.detect.color import read_color_config

    labels = work / "labels.yaml"
    return read_color_config(work / "ranges.yaml", labels if labels.exists() else None)


NAMES_YAML = b"""path: data
nc: 3
names:
  0: person
  1: bicycle
  2: car
"""


def _read_class_names(work: Path) -> object:
    from workbench.detect import read_class_names

    return read_class_names(next(p for p in work.iterdir() if p.stem == "names"))


# -------------------------------------------------------------- ONNX: small models built here


def _onnx_model(folder: Path, outputs: list[tuple[str, np.ndarray]],
                metadata: dict | None = None) -> bytes:
    """The bytes of a 64 x 64 model built by the layout tests' builder (skips without onnx)."""
    from test_detect_layouts import make_model

    folder.mkdir(parents=True, exist_ok=True)
    return make_model(folder / "seed.onnx", outputs, (1, 3, 64, 64),
                      metadata=metadata).read_bytes()


def _onnx_seeds(folder: Path) -> list[dict[str, bytes]]:
    rng = np.random.default_rng(4)
    n = 8 * 8 + 4 * 4 + 2 * 2  # 64x64 input, strides 8 / 16 / 32
    v8 = np.zeros((1, 6, n), np.float32)  # x y w h + 2 classes
    v8[0, :2] = rng.uniform(8, 56, (2, n))
    v8[0, 2:4] = rng.uniform(4, 20, (2, n))
    v8[0, 4:] = rng.uniform(0, 1, (2, n))
    yolox = np.zeros((1, n, 7), np.float32)  # x y w h obj + 2 classes (raw, grid units)
    yolox[0, :, :2] = rng.uniform(0, 1, (n, 2))
    yolox[0, :, 2:4] = rng.uniform(-1, 1, (n, 2))
    yolox[0, :, 4:] = rng.uniform(0, 1, (n, 3))
    return [{"m.onnx": _onnx_model(folder, [("output0", v8)],
                                   metadata={"names": "{0: 'a', 1: 'b'}"})},
            {"m.onnx": _onnx_model(folder, [("output", yolox)])}]


_IMAGE = np.random.default_rng(5).integers(0, 256, (48, 40, 3), dtype=np.uint8)


def _read_onnx(work: Path) -> object:
    from workbench.detect import Detector

    det = Detector(work / "m.onnx", threads=1)
    return det.detect(_IMAGE)


# ------------------------------------------------------------------------------ bags


def _bag_seeds(folder: Path) -> list[dict[str, bytes]]:
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import StoragePlugin
    from test_bag import TS as ts
    from test_bag import write as write_bag

    T = ts.types
    rng = np.random.default_rng(6)

    def header(t_ns: int, frame: str):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id=frame)

    def cloud(t_ns: int):
        pts = rng.uniform(-5, 5, (6, 4)).astype("<f4")
        fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=7, count=1)
                  for k, n in enumerate(("x", "y", "z", "intensity"))]
        return T["sensor_msgs/msg/PointCloud2"](
            header=header(t_ns, "lidar"), height=1, width=6, fields=fields, is_bigendian=False,
            point_step=16, row_step=96, data=np.frombuffer(pts.tobytes(), np.uint8).copy(),
            is_dense=True)

    def image(t_ns: int):
        img = rng.integers(0, 256, (4, 5), dtype=np.uint8)
        return T["sensor_msgs/msg/Image"](header=header(t_ns, "cam"), height=4, width=5,
                                          encoding="mono8", is_bigendian=False, step=5,
                                          data=img.reshape(-1))

    def info(t_ns: int):
        return T["sensor_msgs/msg/CameraInfo"](
            header=header(t_ns, "cam"), height=4, width=5, distortion_model="plumb_bob",
            d=np.zeros(5), k=np.array([4.0, 0, 2.5, 0, 4.0, 2.0, 0, 0, 1]), r=np.eye(3).ravel(),
            p=np.array([4.0, 0, 2.5, 0, 0, 4.0, 2.0, 0, 0, 0, 1, 0]), binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                      width=0, do_rectify=False))

    def tf(t_ns: int):
        tr = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.1 * t_ns / 1e9, y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        ts_msg = T["geometry_msgs/msg/TransformStamped"](header=header(t_ns, "map"),
                                                         child_frame_id="lidar", transform=tr)
        return T["tf2_msgs/msg/TFMessage"](transforms=[ts_msg])

    t0 = 100 * 10**9
    messages = []
    for k in range(3):
        t = t0 + k * 100_000_000
        messages += [("/points", "sensor_msgs/msg/PointCloud2", t, cloud(t)),
                     ("/image", "sensor_msgs/msg/Image", t + 1000, image(t + 1000)),
                     ("/tf", "tf2_msgs/msg/TFMessage", t, tf(t))]
    messages.append(("/camera_info", "sensor_msgs/msg/CameraInfo", t0, info(t0)))
    out = []
    for plugin in (StoragePlugin.SQLITE3, StoragePlugin.MCAP):
        path = folder / plugin.name.lower()
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bag(path, plugin, messages)  # the bag tests' writer (typestore ROS2_HUMBLE)
        out.append({f"bag/{k}": v for k, v in _files(path).items()})
    return out


def _read_bag(work: Path) -> object:
    from workbench.io.bag import Bag

    with Bag.open(work / "bag") as bag:
        clouds = [bag.cloud(i) for i in range(len(bag))]
        images = [bag.image(i) for i in range(bag.n_images)]
        cam = bag.camera()
        T = bag.tf.lookup("map", "lidar", np.array([100 * 10**9 + 50_000_000]))
        return clouds, images, cam, T


def _bag_targets() -> tuple[str, ...]:
    # the storage file twice: mostly its bytes, sometimes rosbags' metadata.yaml
    return ("bag/sqlite3.db3", "bag/mcap.mcap", "bag/sqlite3.db3", "bag/mcap.mcap",
            "bag/metadata.yaml")


# ------------------------------------------------------------------------------ the readers


def _literal(*seeds: dict[str, bytes]) -> Callable[[Path], list[dict[str, bytes]]]:
    return lambda folder: list(seeds)


READERS = [
    Reader("pcd", _pcd_seeds, _read_pcd),
    Reader("params", _literal({"p.yaml": PARAMS_TEXT}), _read_params),
    Reader("camera_info", _camera_info_seeds, _read_camera_info),
    Reader("opencv_yaml", _opencv_seeds, _read_opencv),
    Reader("mot", _literal({"m.txt": MOT_RESULT}, {"m.txt": MOT_GT}, {"m.txt": MOT_DET}),
           _read_mot),
    Reader("poses", _poses_seeds, _read_poses),
    Reader("nav2_map", _map_seeds, _read_map),
    Reader("kitti_calib", _literal({"calib.txt": KITTI_CALIB}), _read_kitti_calib),
    Reader("kitti_labels", _literal({"label.txt": KITTI_LABELS}, {"label.txt": KITTI_RESULTS}),
           lambda work: _kitti_labels_reader()(work)),
    Reader("kitti_velodyne", _velodyne_seeds, _read_velodyne),
    Reader("timestamps", _timestamps_seeds, _read_timestamps),
    Reader("pick_list", _literal({"pick_list.yaml": PICK_LIST}, {"dropbox.yaml": DROPBOX}),
           _read_pick),
    Reader("color_config", _literal({"ranges.yaml": COLOR_RANGES, "labels.yaml": COLOR_LABELS},
                                    {"ranges.yaml": COLOR_RANGES}), _read_color),
    Reader("class_names", _literal({"names.yaml": NAMES_YAML},
                                   {"names.names": b"person\nbicycle\ncar\n"}), _read_class_names),
    Reader("onnx", _onnx_seeds, _read_onnx),
    Reader("bag", _bag_seeds, _read_bag, targets=_bag_targets()),
]


@pytest.mark.parametrize("reader", READERS, ids=[r.name for r in READERS])
def test_fuzz_reader(reader: Reader, tmp_path: Path, fuzz_counts: dict) -> None:
    run_fuzz(reader, tmp_path, fuzz_counts)


#: Real files of ../shared/data as extra seeds: (reader, seed files {name: shared path}).
SHARED_SEEDS = [
    ("pcd", {"c.pcd": "pcl/bunny.pcd"}),
    ("kitti_calib", {"calib.txt": "kitti/training/calib/000001.txt"}),
    ("kitti_labels", {"label.txt": "kitti/training/label_2/000001.txt"}),
    ("mot", {"m.txt": "mot/gt/TUD-Campus/test.txt"}),
    ("opencv_yaml", {"c.yaml": "opencv_calib/chessboard/left_intrinsics.yml"}),
]


@pytest.mark.parametrize("name, files", SHARED_SEEDS, ids=[n for n, _ in SHARED_SEEDS])
def test_fuzz_reader_on_real_files(name: str, files: dict[str, str], shared_file,
                                   tmp_path: Path, fuzz_counts: dict) -> None:
    """The same mutations of real public files (skipped when ../shared/data lacks them)."""
    base = next(r for r in READERS if r.name == name)
    seed = {k: shared_file(v).read_bytes() for k, v in files.items()}
    reader = Reader(f"{name} (real)", lambda folder: [seed], base.read)
    run_fuzz(reader, tmp_path, fuzz_counts, n=N_MUTANTS // 2)


def test_mutations_are_seeded_and_varied() -> None:
    data = b"a: 1\nb: [2.5, -3]\nc: x\n"
    a = [mutate(data, np.random.default_rng(9)) for _ in range(1)]
    b = [mutate(data, np.random.default_rng(9)) for _ in range(1)]
    assert a == b
    rng = np.random.default_rng(10)
    kinds = {mutate(data, rng)[1].split(" ")[0] for _ in range(200)}
    assert {"flip", "truncate", "delete", "duplicate", "number"} <= kinds
