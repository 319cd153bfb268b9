"""ROS 2 bags (sqlite3 ``.db3`` and ``.mcap``) read through the ``rosbags`` library.

(``rosbags`` also reads ROS 1 ``.bag`` files; they work the same way, decoded message by
message.)

:class:`Bag` gives a bag the frame API of :class:`~workbench.io.recording.Recording`:
``len``, :meth:`Bag.cloud`, :meth:`Bag.stamp`, ``timestamps``, :meth:`Bag.image`,
``image_timestamps``, :meth:`Bag.pair_frames` (the same :func:`pair_by_stamp`), plus
:meth:`Bag.camera` (a ``CameraInfo`` topic) and :meth:`Bag.poses` (``/tf`` + ``/tf_static``
chained into :class:`~workbench.io.poses.Poses`). Index ``i`` runs over the messages of the
cloud topic in bag order (receive time), as ``ros2 bag play`` publishes them; a frame's stamp
is its ``header.stamp`` (what the deployed writer node saves and what TF and message_filters
use), or the bag's receive time with ``stamps="receive"``.

The message decoders are plain functions on deserialised messages (any object with the ROS 2
field names), so they also serve messages that did not come from a bag:

* :func:`cloud_from_pointcloud2`: any field layout (``PointField`` offsets, datatypes and
  counts, ``point_step`` with padding, ``row_step`` with row padding, ``is_bigendian``),
  e.g. the Livox driver's ``x y z intensity tag line`` (float32 x3, float32, uint8, uint8,
  ``point_step`` 18).
* :func:`cloud_from_livox_custom`: the Livox driver's own ``CustomMsg`` (``xfer_format`` 1 of
  ``livox_ros_driver2`` / ``livox_ros_driver``), decoded from its CDR bytes in one numpy view.
* :func:`image_from_msg`: ``sensor_msgs/Image`` in ``rgb8 bgr8 rgba8 bgra8 mono8 8UC1 8UC3
  mono16 16UC1 32FC1``, honouring ``step`` (row padding) and ``is_bigendian``.
* :func:`image_from_compressed`: ``sensor_msgs/CompressedImage`` (``cv2.imdecode``; the
  ``compressedDepth`` PNG of ``compressed_depth_image_transport`` for 16UC1 and 32FC1).
* :func:`camera_from_camera_info`: ``sensor_msgs/CameraInfo`` -> :class:`CameraModel`.
* :class:`TfTree`: the transforms of ``tf2_msgs/TFMessage`` messages, looked up between any
  two connected frames as tf2 does (dynamic edges interpolated, static edges constant,
  never extrapolated).

Colour images come back BGR (OpenCV order), as :meth:`Recording.image` returns them.
Nothing is silently realigned: a frame whose pose cannot be looked up is an error (or,
asked for, a skip that is reported); clouds and images are paired by stamp within a slop,
with the leftovers listed.
"""

from __future__ import annotations

import numbers
import os
import warnings
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera_model import CameraModel
from ..errors import DataMissingError, WorkbenchError
from ..types import Cloud
from .poses import QUATERNION_TOLERANCE, Poses, PosesError, matrix_from_quaternion
from .recording import Pairing, pair_by_stamp, stamp_to_seconds

__all__ = [
    "POINTCLOUD2",
    "IMAGE",
    "COMPRESSED_IMAGE",
    "CAMERA_INFO",
    "TF_MESSAGE",
    "POINTFIELD_DTYPES",
    "BagError",
    "Bag",
    "TfTree",
    "cloud_from_pointcloud2",
    "cloud_from_livox_custom",
    "image_from_msg",
    "image_from_compressed",
    "camera_from_camera_info",
    "bag_topics",
    "export_recording",
]

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
#: The Livox drivers' own point-cloud messages (``xfer_format`` 1).
LIVOX_CUSTOM = ("livox_ros_driver2/msg/CustomMsg", "livox_ros_driver/msg/CustomMsg")
CLOUD_TYPES = (POINTCLOUD2, *LIVOX_CUSTOM)
#: Types whose first field is a ``std_msgs/Header`` (their stamp is read without decoding).
_HEADER_FIRST = (*CLOUD_TYPES, *IMAGE_TYPES, CAMERA_INFO)

#: ``sensor_msgs/PointField`` datatype constant -> numpy type (byte order set per message).
POINTFIELD_DTYPES: dict[int, str] = {
    1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8",
}
_POINTFIELD_NAMES = {1: "INT8", 2: "UINT8", 3: "INT16", 4: "UINT16", 5: "INT32", 6: "UINT32",
                     7: "FLOAT32", 8: "FLOAT64"}

#: ``sensor_msgs/Image`` encoding -> (numpy type, channels).
IMAGE_ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3), "bgr8": ("u1", 3), "rgba8": ("u1", 4), "bgra8": ("u1", 4),
    "mono8": ("u1", 1), "8UC1": ("u1", 1), "8UC3": ("u1", 3),
    "mono16": ("u2", 1), "16UC1": ("u2", 1), "32FC1": ("f4", 1),
}

_NS = 1_000_000_000


class BagError(WorkbenchError):
    """A bag, topic or message that cannot be read; the message names it and what is wrong."""


def _where(source: str) -> str:
    return f"{source}: " if source else ""


def _stamp_of(msg: object) -> tuple[int, int]:
    st = msg.header.stamp
    return int(st.sec), int(st.nanosec)


def _frame_id(msg: object) -> str:
    return str(msg.header.frame_id).lstrip("/")


# --------------------------------------------------------------------------- PointCloud2


def cloud_from_pointcloud2(msg: object, source: str = "") -> Cloud:
    """Decode a ``sensor_msgs/PointCloud2`` into a :class:`Cloud`, whatever its field layout.

    Each ``PointField`` is read at its ``offset`` inside a record of ``point_step`` bytes
    (bytes no field covers are padding), records of a row are ``point_step`` apart and rows
    ``row_step`` apart (row padding allowed), in the byte order ``is_bigendian`` says. ``x``,
    ``y``, ``z`` become ``points`` (float32 when all three are FLOAT32, float64 otherwise);
    every other field goes to ``fields`` in message order with its own type in native byte
    order, ``(N,)`` or ``(N, count)``. Fields named ``_`` or ``""`` (padding) are dropped; a
    ``count`` of 0 is read as 1 (as ``sensor_msgs``' point-cloud iterators do). An organized
    cloud (``height > 1``) keeps its width, height and NaN points.

    Parameters
    ----------
    msg : sensor_msgs/msg/PointCloud2
        A deserialised message (any object with its field names).
    source : str
        Named in error messages (e.g. ``"bag.mcap /points #3"``).

    Returns
    -------
    Cloud
        ``frame`` is ``header.frame_id`` (``"lidar"`` when empty).

    Raises
    ------
    BagError
        A field with an unknown datatype, beyond ``point_step`` or twice; no x, y or z;
        ``row_step < width * point_step``; ``data`` shorter than the layout needs.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> rec = np.zeros(2, np.dtype({"names": ["x", "y", "z", "tag"], "formats": ["<f4"] * 3
    ...                             + ["u1"], "offsets": [0, 4, 8, 12], "itemsize": 16}))
    >>> rec["x"], rec["tag"] = [1.5, 2.5], [7, 9]
    >>> f = [NS(name=n, offset=o, datatype=t, count=1)
    ...      for n, o, t in [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("tag", 12, 2)]]
    >>> msg = NS(header=NS(frame_id="livox", stamp=NS(sec=0, nanosec=0)), height=1, width=2,
    ...          fields=f, is_bigendian=False, point_step=16, row_step=32,
    ...          data=np.frombuffer(rec.tobytes(), np.uint8))
    >>> c = cloud_from_pointcloud2(msg)
    >>> c.points[:, 0].tolist(), c.fields["tag"].tolist(), c.frame
    ([1.5, 2.5], [7, 9], 'livox')
    """
    where = _where(source)
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    order = ">" if bool(msg.is_bigendian) else "<"
    names, formats, offsets = [], [], []
    for k, f in enumerate(msg.fields):
        name = str(f.name)
        dt_code = int(f.datatype)
        if dt_code not in POINTFIELD_DTYPES:
            raise BagError(f"{where}PointField {k} {name!r}: unknown datatype {dt_code} (expected "
                           f"1..8: {', '.join(f'{v}={n}' for v, n in _POINTFIELD_NAMES.items())})")
        count = max(int(f.count), 1)
        base = np.dtype(order + POINTFIELD_DTYPES[dt_code])
        offset = int(f.offset)
        end = offset + base.itemsize * count
        if offset < 0 or end > point_step:
            raise BagError(f"{where}PointField {name!r}: bytes {offset}..{end} lie beyond "
                           f"point_step {point_step}")
        if name in ("", "_"):
            continue
        if name in names:
            raise BagError(f"{where}PointField {name!r} appears twice")
        names.append(name)
        formats.append((base, (count,)) if count > 1 else base)
        offsets.append(offset)
    missing = [a for a in "xyz" if a not in names]
    if missing:
        raise BagError(f"{where}PointCloud2 has no field {', '.join(missing)} (fields: "
                       f"{', '.join(names) or 'none'})")
    n = width * height
    data = np.asarray(msg.data)
    if data.dtype != np.uint8:
        data = np.frombuffer(bytes(data), np.uint8)
    data = data.reshape(-1)
    if n:
        if row_step < width * point_step:
            raise BagError(f"{where}row_step {row_step} < width {width} * point_step "
                           f"{point_step}")
        need = row_step * (height - 1) + width * point_step
        if data.size < need:
            raise BagError(f"{where}data holds {data.size} bytes but {width}x{height} points of "
                           f"point_step {point_step}, row_step {row_step} need {need} (truncated "
                           "message?)")
    record = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                       "itemsize": max(point_step, 1)})
    if n:
        rows = np.ndarray((height, width), dtype=record, buffer=data,
                          strides=(row_step, point_step))
        flat = rows.reshape(-1) if rows.flags.c_contiguous else rows.ravel()
    else:
        flat = np.zeros(0, dtype=record)
    cols = {}
    for name in names:
        col = flat[name]
        cols[name] = np.ascontiguousarray(col, dtype=col.dtype.newbyteorder("="))
    xyz_dtype = (np.float32 if all(cols[a].dtype == np.float32 and cols[a].ndim == 1
                                   for a in "xyz") else np.float64)
    for a in "xyz":
        if cols[a].ndim != 1:
            raise BagError(f"{where}PointField {a!r} has count {cols[a].shape[1]}, expected 1")
    points = np.empty((n, 3), dtype=xyz_dtype)
    for axis, a in enumerate("xyz"):
        points[:, axis] = cols[a]
    fields = {k: v for k, v in cols.items() if k not in ("x", "y", "z")}
    return Cloud(points=points, fields=fields, width=width if height > 1 else n,
                 height=height if height > 1 else 1, frame=_frame_id(msg) or "lidar")


# --------------------------------------------------------------------------- CDR peeks


def _cdr_header(raw: bytes | memoryview) -> tuple[str, tuple[int, int], str, int] | None:
    """Byte order, stamp, frame id and end offset (in the payload) of a leading Header.

    ROS 2 messages are CDR (XCDR1) behind a 4-byte encapsulation header (``00 01``
    little-endian, ``00 00`` big-endian); a ``std_msgs/Header`` is ``int32 sec, uint32
    nanosec, uint32 length, chars``. Returns None for another encapsulation.
    """
    b = bytes(raw[:16])
    if len(b) < 16 or b[0] != 0 or b[1] not in (0, 1):
        return None
    order = "<" if b[1] == 1 else ">"
    sec, nsec, length = np.frombuffer(b[4:16], np.dtype([("s", order + "i4"), ("n", order + "u4"),
                                                          ("l", order + "u4")]))[0].tolist()
    end = 12 + length
    if len(raw) < 4 + end or length < 1:
        return None
    frame = bytes(raw[16:16 + length - 1]).decode("utf-8", errors="replace")
    return order, (int(sec), int(nsec)), frame, end


def cloud_from_livox_custom(raw: bytes | memoryview, source: str = "") -> Cloud:
    """Decode a Livox ``CustomMsg`` (``livox_ros_driver2`` / ``livox_ros_driver``) from CDR.

    The message is ``Header header, uint64 timebase, uint32 point_num, uint8 lidar_id,
    uint8[3] rsvd, CustomPoint[] points`` with ``CustomPoint`` = ``uint32 offset_time,
    float32 x y z, uint8 reflectivity tag line``; in CDR each point takes 20 bytes (19 and
    the padding that aligns the next ``offset_time``), read here as one strided numpy view.

    Parameters
    ----------
    raw : bytes
        The serialised message as stored in the bag (with its encapsulation header).
    source : str
        Named in error messages.

    Returns
    -------
    Cloud
        float32 points; fields ``intensity`` (float32, the reflectivity, as the driver's
        PointCloud2 output has it), ``tag``, ``line`` (uint8), ``offset_time`` (uint32, ns
        after ``timebase``); ``frame`` = ``header.frame_id``.

    Raises
    ------
    BagError
        When the bytes are not a CDR CustomMsg or are shorter than ``points`` needs.
    """
    where = _where(source)
    head = _cdr_header(raw)
    if head is None:
        raise BagError(f"{where}not a CDR message with a std_msgs/Header")
    order, _stamp, frame, pos = head
    buf = np.frombuffer(raw, np.uint8)[4:]
    pos = (pos + 7) // 8 * 8 + 8  # timebase (uint64, 8-aligned)
    pos += 4 + 1 + 3  # point_num, lidar_id, rsvd[3]
    pos = (pos + 3) // 4 * 4
    if buf.size < pos + 4:
        raise BagError(f"{where}CustomMsg of {buf.size} bytes ends before its points")
    n = int(np.frombuffer(buf[pos:pos + 4].tobytes(), order + "u4")[0])
    pos += 4
    need = 20 * (n - 1) + 19 if n else 0
    if buf.size < pos + need:
        raise BagError(f"{where}CustomMsg holds {buf.size - pos} bytes of points but {n} points "
                       f"need {need} (truncated message?)")
    rec = np.dtype({"names": ["offset_time", "x", "y", "z", "reflectivity", "tag", "line"],
                    "formats": [order + "u4"] + [order + "f4"] * 3 + ["u1"] * 3,
                    "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 19})
    pts = (np.ndarray((n,), rec, buffer=buf[pos:], strides=(20,)) if n
           else np.zeros(0, rec))
    points = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(np.float32)
    fields = {"intensity": pts["reflectivity"].astype(np.float32),
              "tag": pts["tag"].copy(), "line": pts["line"].copy(),
              "offset_time": pts["offset_time"].astype(np.uint32)}
    return Cloud(points=points, fields=fields, frame=frame.lstrip("/") or "lidar")


# --------------------------------------------------------------------------- images


def image_from_msg(msg: object, source: str = "") -> np.ndarray:
    """Decode a ``sensor_msgs/Image``.

    Parameters
    ----------
    msg : sensor_msgs/msg/Image
        ``encoding`` one of ``rgb8 bgr8 rgba8 bgra8 8UC3`` (colour), ``mono8 8UC1``,
        ``mono16 16UC1`` (depth in millimetres by convention), ``32FC1`` (depth in metres);
        rows are ``step`` bytes apart (padding allowed), multi-byte values in the byte
        order ``is_bigendian`` says.
    source : str
        Named in error messages.

    Returns
    -------
    ndarray
        Colour: ``(H, W, 3)`` uint8 **BGR** (alpha dropped); mono8: ``(H, W)`` uint8;
        16-bit: ``(H, W)`` uint16; 32FC1: ``(H, W)`` float32. Always a new array.

    Raises
    ------
    BagError
        An unknown encoding, ``step < width * bytes per pixel`` or ``data`` too short.
    """
    import cv2

    where = _where(source)
    enc = str(msg.encoding)
    if enc not in IMAGE_ENCODINGS:
        raise BagError(f"{where}image encoding {enc!r} not supported (expected one of "
                       f"{', '.join(IMAGE_ENCODINGS)})")
    code, ch = IMAGE_ENCODINGS[enc]
    dt = np.dtype((">" if bool(msg.is_bigendian) else "<") + code)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * ch * dt.itemsize
    if step < row:
        raise BagError(f"{where}step {step} < width {w} * {ch * dt.itemsize} bytes per pixel "
                       f"({enc})")
    data = np.asarray(msg.data)
    if data.dtype != np.uint8:
        data = np.frombuffer(bytes(data), np.uint8)
    data = data.reshape(-1)
    need = step * (h - 1) + row if h else 0
    if data.size < need:
        raise BagError(f"{where}data holds {data.size} bytes but a {w}x{h} {enc} image with "
                       f"step {step} needs {need} (truncated message?)")
    if h == 0 or w == 0:
        raise BagError(f"{where}empty image {w}x{h}")
    shape = (h, w) if ch == 1 else (h, w, ch)
    strides = (step, ch * dt.itemsize) if ch == 1 else (step, ch * dt.itemsize, dt.itemsize)
    img = np.ndarray(shape, dtype=dt, buffer=data, strides=strides)
    img = np.ascontiguousarray(img, dtype=dt.newbyteorder("="))
    if enc == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def image_from_compressed(msg: object, source: str = "") -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` with ``cv2.imdecode``.

    ``format`` as image_transport writes it: ``"jpeg"``, ``"png"``, ``"bgr8; jpeg compressed
    bgr8"``... decode to BGR (colour) or grey; ``"16UC1; compressedDepth png"`` and
    ``"32FC1; compressedDepth png"`` (``compressed_depth_image_transport``: a 12-byte header,
    int32 format and float32 ``depthQuantA, depthQuantB``, before the PNG) decode to uint16
    millimetres or float32 metres, the latter as ``depthQuantA / (v - depthQuantB)`` of the
    stored inverse depth ``v`` (0 = no depth -> NaN).

    Returns
    -------
    ndarray
        ``(H, W, 3)`` uint8 BGR, ``(H, W)`` uint8 grey, ``(H, W)`` uint16 or float32 depth.

    Raises
    ------
    BagError
        When the data does not decode.
    """
    import cv2

    where = _where(source)
    fmt = str(msg.format)
    buf = np.asarray(msg.data)
    if buf.dtype != np.uint8:
        buf = np.frombuffer(bytes(buf), np.uint8)
    buf = buf.reshape(-1)
    if "compresseddepth" in fmt.lower():
        if buf.size <= 12:
            raise BagError(f"{where}compressedDepth image of {buf.size} bytes: expected a "
                           "12-byte header and a PNG")
        quant = np.frombuffer(buf[4:12].tobytes(), "<f4").astype(np.float64)
        raw = cv2.imdecode(buf[12:], cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise BagError(f"{where}compressedDepth data is not a 16-bit grey PNG "
                           f"(format {fmt!r})")
        if fmt.split(";")[0].strip() == "32FC1":
            with np.errstate(divide="ignore", invalid="ignore"):
                depth = quant[0] / (raw.astype(np.float64) - quant[1])
            depth[raw == 0] = np.nan
            return depth.astype(np.float32)
        return raw
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BagError(f"{where}compressed image ({fmt!r}, {buf.size} bytes) does not decode "
                       "(corrupt or not JPEG/PNG?)")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def _as_bgr(img: np.ndarray, source: str) -> np.ndarray:
    import cv2

    if img.dtype == np.uint8 and img.ndim == 3:
        return img
    if img.dtype == np.uint8 and img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    raise BagError(f"{_where(source)}a {img.dtype} {img.shape} image (depth?) is not a colour "
                   "image: read it with Bag.read(topic, i)")


# --------------------------------------------------------------------------- CameraInfo


def camera_from_camera_info(msg: object, source: str = "") -> CameraModel:
    """A :class:`CameraModel` from a ``sensor_msgs/CameraInfo`` message.

    ``k``, ``d``, ``r``, ``p``, ``width``, ``height`` and ``distortion_model`` as published
    (``plumb_bob`` with 0, 4, 5 or 8 coefficients, ``rational_polynomial``, ``equidistant``);
    the camera is named by ``header.frame_id``.

    Raises
    ------
    BagError
        An uncalibrated camera (``K`` all zero), a size of 0 or values the model refuses.
    """
    where = _where(source)
    K = np.asarray(msg.k, dtype=np.float64).reshape(-1)
    if K.size != 9 or not np.any(K):
        raise BagError(f"{where}CameraInfo K is {K.tolist()}: the camera is not calibrated")
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise BagError(f"{where}CameraInfo size {w}x{h}: expected width and height > 0")
    P = np.asarray(msg.p, dtype=np.float64).reshape(-1)
    R = np.asarray(msg.r, dtype=np.float64).reshape(-1)
    model = str(msg.distortion_model) or "plumb_bob"
    try:
        return CameraModel(K=K.reshape(3, 3), D=np.asarray(msg.d, dtype=np.float64), width=w,
                           height=h, distortion_model=model,
                           name=_frame_id(msg) or "camera",
                           R=R.reshape(3, 3) if R.size == 9 and np.any(R) else np.eye(3),
                           P=P.reshape(3, 4) if P.size == 12 and np.any(P) else None)
    except WorkbenchError as exc:
        raise BagError(f"{where}CameraInfo: {exc}") from None


# --------------------------------------------------------------------------- TF


def _transform_matrix(tr: object) -> np.ndarray:
    t, q = tr.translation, tr.rotation
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion([float(q.x), float(q.y), float(q.z), float(q.w)])
    T[:3, 3] = [float(t.x), float(t.y), float(t.z)]
    return T


class TfTree:
    """The transform tree of a bag's ``/tf`` and ``/tf_static``, looked up as tf2 does.

    Every ``TransformStamped`` is an edge ``parent -> child`` holding ``T_parent_child``.
    A static edge has one transform valid at all times (the last one received wins, as in
    tf2's static buffer); a dynamic edge is a :class:`~workbench.io.poses.Poses` of its
    stamps (a repeated stamp keeps the last transform received), interpolated between them
    (slerp) and never extrapolated beyond ``slop``. As in tf2, a frame has one parent; leading
    slashes of frame ids are dropped.

    Parameters
    ----------
    source : str
        Named in messages (the bag).
    """

    def __init__(self, source: str = "") -> None:
        self.source = source
        self._static: dict[str, tuple[str, np.ndarray]] = {}
        self._dynamic: dict[str, tuple[str, dict[int, np.ndarray]]] = {}
        self._poses: dict[str, Poses] = {}

    def add(self, transform: object, static: bool) -> None:
        """Add one ``geometry_msgs/TransformStamped``."""
        parent = str(transform.header.frame_id).lstrip("/")
        child = str(transform.child_frame_id).lstrip("/")
        if not parent or not child or parent == child:
            raise BagError(f"{_where(self.source)}transform {parent!r} -> {child!r}: expected two "
                           "different, non-empty frame ids")
        for table in (self._static, self._dynamic):
            if child in table and table[child][0] != parent:
                raise BagError(f"{_where(self.source)}frame {child!r} has two parents, "
                               f"{table[child][0]!r} and {parent!r} (tf2 keeps one parent per "
                               "frame)")
        if (child in self._dynamic) if static else (child in self._static):
            kind = "dynamic (/tf)" if static else "static (/tf_static)"
            raise BagError(f"{_where(self.source)}edge {parent!r} -> {child!r} is both static "
                           f"and {kind}")
        r = transform.transform.rotation
        n2 = float(r.x) ** 2 + float(r.y) ** 2 + float(r.z) ** 2 + float(r.w) ** 2
        if not abs(n2 - 1.0) <= QUATERNION_TOLERANCE:  # tf2's TF_DENORMALIZED_QUATERNION
            st = transform.header.stamp
            raise BagError(f"{_where(self.source)}transform {parent!r} -> {child!r} at "
                           f"{int(st.sec)}.{int(st.nanosec)}: quaternion has squared norm "
                           f"{n2:.6g}, expected 1 within {QUATERNION_TOLERANCE} (tf2 rejects it)")
        T = _transform_matrix(transform.transform)
        if static:
            self._static[child] = (parent, T)
        else:
            st = transform.header.stamp
            self._dynamic.setdefault(child, (parent, {}))[1][int(st.sec) * _NS +
                                                             int(st.nanosec)] = T
            self._poses.pop(child, None)

    @property
    def frames(self) -> list[str]:
        """Every frame named by an edge, sorted."""
        out = set()
        for child, (parent, _) in (*self._static.items(), *self._dynamic.items()):
            out.update((child, parent))
        return sorted(out)

    @property
    def edges(self) -> list[tuple[str, str, bool]]:
        """``(parent, child, static)`` of every edge."""
        return sorted([(p, c, True) for c, (p, _) in self._static.items()]
                      + [(p, c, False) for c, (p, _) in self._dynamic.items()])

    def __len__(self) -> int:
        return len(self._static) + len(self._dynamic)

    def _parent(self, frame: str) -> str | None:
        if frame in self._static:
            return self._static[frame][0]
        if frame in self._dynamic:
            return self._dynamic[frame][0]
        return None

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while (p := self._parent(chain[-1])) is not None:
            if p in chain:
                raise BagError(f"{_where(self.source)}the transforms form a loop through "
                               f"{' -> '.join(chain + [p])}")
            chain.append(p)
        return chain

    def _edge(self, child: str) -> Poses:
        parent = self._parent(child)
        if child in self._static:
            return Poses.fixed(self._static[child][1], frame=parent, child_frame=child,
                               source=f"static {parent} -> {child}")
        if child not in self._poses:
            table = self._dynamic[child][1]
            ns = np.fromiter(table, dtype=np.int64, count=len(table))
            self._poses[child] = Poses(ns, np.stack([table[k] for k in table.keys()]),
                                       frame=parent, child_frame=child,
                                       source=f"{_where(self.source)}/tf {parent} -> {child}")
        return self._poses[child]

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        known = self.frames
        for name, fr in (("target", target), ("source", source)):
            if fr not in known:
                raise BagError(f"{_where(self.source)}{name} frame {fr!r} is in no transform "
                               f"(frames: {', '.join(known) or 'none: the bag has no TF'})")
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise BagError(f"{_where(self.source)}frames {target!r} and {source!r} are not "
                           f"connected (their roots are {up_t[-1]!r} and {up_s[-1]!r})")
        return up_s[: up_s.index(common)], up_t[: up_t.index(common)]

    def covers(self, target: str, source: str, stamps: object, *, slop: float = 0.0
               ) -> np.ndarray:
        """``(M,)`` bool: the stamps at which :meth:`lookup` can answer."""
        ns = np.asarray(_ns_array(stamps))
        ok = np.ones(len(ns), bool)
        s_edges, t_edges = self._path(target, source)
        for child in (*s_edges, *t_edges):
            ok &= self._edge(child).covers(ns, slop=slop)
        return ok

    def lookup(self, target: str, source: str, stamps: object, *, slop: float = 0.0
               ) -> np.ndarray:
        """``T_target_source`` at each stamp, chaining the edges between the two frames.

        Parameters
        ----------
        target, source : str
            Frame ids (``p_target = T @ p_source``).
        stamps : sequence of (int, int), or (M,) int ndarray of nanoseconds
        slop : float
            Seconds a stamp may lie before the first / after the last transform of a dynamic
            edge (answered with that end transform); 0 by default, like tf2.

        Returns
        -------
        (M, 4, 4) ndarray

        Raises
        ------
        BagError
            An unknown or unconnected frame, or a stamp that some dynamic edge on the path
            does not cover (named with the edge's range; nothing is extrapolated).
        """
        ns = _ns_array(stamps)
        s_edges, t_edges = self._path(target, source)
        T_c_source = np.tile(np.eye(4), (len(ns), 1, 1))
        T_c_target = T_c_source.copy()
        try:
            for child in s_edges:  # walk up from source to the common ancestor
                T_c_source = self._edge(child).lookup(ns, slop=slop) @ T_c_source
            for child in t_edges:
                T_c_target = self._edge(child).lookup(ns, slop=slop) @ T_c_target
        except PosesError as exc:
            raise BagError(f"{target} <- {source}: {exc}") from None
        R = np.swapaxes(T_c_target[:, :3, :3], 1, 2)
        inv = np.tile(np.eye(4), (len(ns), 1, 1))
        inv[:, :3, :3] = R
        inv[:, :3, 3] = -(R @ T_c_target[:, :3, 3, None])[..., 0]
        return inv @ T_c_source


def _ns_array(stamps: object) -> np.ndarray:
    if isinstance(stamps, np.ndarray) and stamps.ndim == 1 and stamps.dtype.kind in "iu":
        return stamps.astype(np.int64)
    return np.array([int(s) * _NS + int(n) for s, n in stamps], dtype=np.int64).reshape(-1)


# --------------------------------------------------------------------------- the bag


@dataclass(frozen=True)
class _Entry:
    """Where one message of a topic is: its connection, receive time and rank at that time."""

    conn: object
    receive_ns: int
    rank: int
    stamp: tuple[int, int]


def _default_typestore(msg_dirs: Sequence[str | os.PathLike] = ()):
    """ROS 2 Humble's types with ``vision_msgs`` and the ``.msg`` folders given."""
    from .rosmsgs import typestore

    return typestore(msg_dirs)


def _any_reader(path: Path, ts):
    from rosbags.highlevel import AnyReader

    reader = AnyReader([path], default_typestore=ts)
    if path.is_dir() and not reader.is2:
        # a rosbag2 folder named "*.bag": rosbags goes by the suffix and would read it as a
        # ROS 1 file
        from rosbags.rosbag2 import Reader as Reader2

        reader.is2, reader.readers = True, [Reader2(path)]
    return reader


def _add_known_types(reader, ts) -> None:
    """Give the reader the types it lacks from ``ts``: rosbags reads the definitions a bag
    carries and then ignores its default typestore, so a type the bag does not define (a
    Humble bag's, or a deployment's own registered from ``.msg`` files) would not decode."""
    have = reader.typestore.fielddefs
    missing = {k: v for k, v in ts.fielddefs.items() if k not in have}
    if missing:
        reader.typestore.register(missing)


def bag_topics(path: str | os.PathLike, *, msg_dirs: Sequence[str | os.PathLike] = ()
               ) -> dict[str, str]:
    """Every topic of a bag and its type, without indexing any (:meth:`Bag.open` chooses
    topics; this only lists them)."""
    path = Path(path)
    if not path.exists():
        raise DataMissingError(f"{path}: bag does not exist")
    try:
        reader = _any_reader(path, _default_typestore(msg_dirs))
        reader.open()
    except Exception as exc:
        raise BagError(f"{path}: not a ROS 2 bag rosbags can read "
                       f"({type(exc).__name__}: {exc})") from None
    try:
        return dict(sorted({c.topic: c.msgtype for c in reader.connections}.items()))
    finally:
        reader.close()


class Bag:
    """A ROS 2 bag opened for reading, with the frame API of a :class:`Recording`.

    Use :meth:`open`. ``len(bag)`` is the number of messages of the cloud topic; index ``i``
    runs over them in bag order. The reader stays open until :meth:`close` (or the end of a
    ``with`` block); messages are read on demand, one at a time.

    Attributes
    ----------
    path : Path
    topics : dict of str to str
        Every topic of the bag and its message type.
    counts : dict of str to int
        Messages per topic.
    cloud_topic, image_topic, camera_info_topic : str or None
        The topics behind :meth:`cloud`, :meth:`image` and :meth:`camera`.
    timestamps : list of (int, int)
        ``(sec, nanosec)`` of each cloud (header stamps, or receive times with
        ``stamps="receive"``).
    image_timestamps : list of (int, int)
        The same for each image.
    frame_id : str or None
        ``header.frame_id`` of the first cloud (the LiDAR frame for :meth:`poses`).
    """

    def __init__(self, path: Path, reader: object, topics: dict[str, str],
                 counts: dict[str, int], stamps: str) -> None:
        self.path = path
        self._reader = reader
        self.topics = topics
        self.counts = counts
        self._stamps_kind = stamps
        self._cdr = bool(getattr(reader, "is2", True))  # ROS 2 (CDR); ROS 1 bags decode only
        self._index: dict[str, list[_Entry]] = {}
        self.cloud_topic: str | None = None
        self.image_topic: str | None = None
        self.camera_info_topic: str | None = None
        self.frame_id: str | None = None
        self._tf: TfTree | None = None
        self._tf_topics: tuple[str, ...] = ()
        self._tf_static_topics: tuple[str, ...] = ()

    # -- opening ----------------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | os.PathLike, *, cloud_topic: str | None = None,
             image_topic: str | None = None, camera_info_topic: str | None = None,
             tf_topics: Sequence[str] = ("/tf",), tf_static_topics: Sequence[str] = ("/tf_static",),
             stamps: str = "header", progress: bool = False,
             msg_dirs: Sequence[str | os.PathLike] = ()) -> Bag:
        """Open a bag folder (with ``metadata.yaml``) or a single ``.db3`` / ``.mcap`` file.

        Parameters
        ----------
        path : path-like
        cloud_topic, image_topic, camera_info_topic : str, optional
            Default: the bag's only topic of that type (PointCloud2 or Livox CustomMsg; Image
            or CompressedImage; CameraInfo), none when it has none; an error when it has
            several (they are listed).
        tf_topics, tf_static_topics : sequence of str
            Topics of ``tf2_msgs/TFMessage`` read by :attr:`tf`.
        stamps : {"header", "receive"}
            The stamp of a frame: its ``header.stamp`` or the bag's receive time.
        progress : bool
            Show a progress bar while the bag is indexed.
        msg_dirs : sequence of path-like
            Folders of ``<package>/msg/*.msg`` definitions of the deployment's own message
            types (``vision_msgs`` is known already).

        Raises
        ------
        DataMissingError
            When the path does not exist.
        BagError
            When the bag cannot be read, a topic given is not in it or has the wrong type,
            or a default topic is ambiguous.
        """
        path = Path(path)
        if not path.exists():
            raise DataMissingError(f"{path}: bag does not exist")
        if stamps not in ("header", "receive"):
            raise BagError(f"stamps: expected 'header' or 'receive', got {stamps!r}")
        ts = _default_typestore(msg_dirs)
        try:
            reader = _any_reader(path, ts)
            reader.open()
            _add_known_types(reader, ts)
        except Exception as exc:  # rosbags raises its own errors, FileNotFoundError, yaml...
            raise BagError(f"{path}: not a ROS 2 bag rosbags can read "
                           f"({type(exc).__name__}: {exc})") from None
        topics: dict[str, str] = {}
        counts: dict[str, int] = defaultdict(int)
        for c in reader.connections:
            if c.topic in topics and topics[c.topic] != c.msgtype:
                reader.close()
                raise BagError(f"{path}: topic {c.topic} has two types, {topics[c.topic]} and "
                               f"{c.msgtype}")
            topics[c.topic] = c.msgtype
            n = c.msgcount
            if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
                reader.close()
                raise BagError(f"{path}: topic {c.topic}: message count {n!r} (metadata.yaml "
                               "message_count) is not an integer >= 0")
            counts[c.topic] += int(n)
        bag = cls(path, reader, dict(sorted(topics.items())), dict(counts), stamps)
        try:
            bag.cloud_topic = bag._choose(cloud_topic, CLOUD_TYPES, "cloud_topic")
            bag.image_topic = bag._choose(image_topic, IMAGE_TYPES, "image_topic")
            bag.camera_info_topic = bag._choose(camera_info_topic, (CAMERA_INFO,),
                                                "camera_info_topic")
            bag._tf_topics = tuple(tf_topics)
            bag._tf_static_topics = tuple(tf_static_topics)
            wanted = [t for t in (bag.cloud_topic, bag.image_topic) if t is not None]
            bag._build_index(wanted, progress)
        except BaseException:
            bag.close()
            raise
        for topic in wanted:
            bag._warn_repeated_stamps(topic)
        if bag.cloud_topic is not None and bag._index[bag.cloud_topic]:
            head = (_cdr_header(bag._read_entry(bag.cloud_topic, 0, raw=True)) if bag._cdr
                    else None)
            bag.frame_id = (head[2].lstrip("/") if head is not None
                            else _frame_id(bag._read_entry(bag.cloud_topic, 0))) or None
        return bag

    def _warn_repeated_stamps(self, topic: str) -> None:
        ns = np.array([s * _NS + n for s, n in self.topic_timestamps(topic)], dtype=np.int64)
        n_rep = len(ns) - len(np.unique(ns))
        if n_rep:
            hint = (" (a driver that does not stamp its messages? open with stamps='receive')"
                    if self._stamps_kind == "header" else "")
            warnings.warn(f"{self.path}: {topic}: {n_rep} of {len(ns)} messages repeat another "
                          f"message's stamp{hint}; pairing and poses by stamp cannot tell them "
                          "apart", stacklevel=3)

    def _choose(self, given: str | None, types: tuple[str, ...], what: str) -> str | None:
        if given is not None:
            if given not in self.topics:
                raise BagError(f"{self.path}: {what} {given!r} is not in the bag (topics: "
                               f"{self._topic_list()})")
            if self.topics[given] not in types:
                raise BagError(f"{self.path}: {what} {given!r} is a {self.topics[given]}, "
                               f"expected {' or '.join(types)}")
            return given
        found = [t for t, ty in self.topics.items() if ty in types]
        if len(found) > 1:
            found_types = " or ".join(sorted({self.topics[t] for t in found}))
            raise BagError(f"{self.path}: {len(found)} topics of type {found_types} "
                           f"({', '.join(found)}): choose one with {what}=")
        return found[0] if found else None

    def _topic_list(self) -> str:
        return ", ".join(f"{t} [{ty}]" for t, ty in self.topics.items()) or "none"

    def _connections(self, topic: str) -> list:
        return [c for c in self._reader.connections if c.topic == topic]

    def _build_index(self, topics: list[str], progress: bool) -> None:
        from tqdm.auto import tqdm

        for topic in topics:
            self._index[topic] = []
        conns = [c for t in topics for c in self._connections(t)]
        if not conns:
            return
        total = sum(self.counts[t] for t in topics)
        rank: dict[tuple[int, int], int] = defaultdict(int)
        with tqdm(total=total, desc=f"indexing {self.path.name}", unit="msg",
                  disable=not progress) as bar:
            for conn, t_ns, raw in self._storage(connections=conns):
                key = (id(conn), t_ns)
                r = rank[key]
                rank[key] += 1
                if self._stamps_kind == "receive":
                    stamp = divmod(int(t_ns), _NS)
                else:
                    head = (_cdr_header(raw) if self._cdr and conn.msgtype in _HEADER_FIRST
                            else None)
                    stamp = head[1] if head is not None else _stamp_of(
                        self._deserialize(raw, conn, len(self._index[conn.topic])))
                self._index[conn.topic].append(_Entry(conn, int(t_ns), r, stamp))
                bar.update()

    def _storage(self, **kwargs: object) -> Iterator[tuple[object, int, bytes]]:
        """rosbags' ``messages(**kwargs)``; a storage file that breaks while it is read (a
        corrupt sqlite3 page, a bad mcap record) is a :class:`BagError` naming the bag."""
        it = iter(self._reader.messages(**kwargs))
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as exc:  # sqlite3.DatabaseError, rosbags' errors, struct...
                raise BagError(f"{self.path}: the bag's storage is corrupt or truncated "
                               f"({type(exc).__name__}: {exc})") from None
            yield item

    def _deserialize(self, raw: bytes, conn: object, i: int) -> object:
        try:
            return self._reader.deserialize(raw, conn.msgtype)
        except Exception as exc:
            raise BagError(f"{self.path}: {conn.topic} message {i} does not deserialise as "
                           f"{conn.msgtype} ({type(exc).__name__}: {exc})") from None

    def _read_entry(self, topic: str, i: int, raw: bool = False) -> object:
        e = self._index[topic][i]
        for k, (conn, _t, data) in enumerate(self._storage(
                connections=[e.conn], start=e.receive_ns, stop=e.receive_ns + 1)):
            if k == e.rank:
                return data if raw else self._deserialize(data, conn, i)
        raise BagError(f"{self.path}: {topic} message {i} (received at {e.receive_ns} ns) is "
                       "no longer in the bag")

    # -- context ----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the reader (further reads raise)."""
        if self._reader is not None:
            try:
                self._reader.close()
            except Exception:  # already closed
                pass
            self._reader = None

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        img = f", {self.n_images} images on {self.image_topic}" if self.image_topic else ""
        return (f"Bag({str(self.path)!r}: {len(self)} clouds on {self.cloud_topic}{img}, "
                f"{len(self.topics)} topics)")

    # -- generic topic access ------------------------------------------------------------------

    @property
    def typestore(self):
        """The types this bag decodes with (its own definitions, then the known ones)."""
        self._check_open()
        return self._reader.typestore

    def _check_open(self) -> None:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is closed")

    def _entries(self, topic: str) -> list[_Entry]:
        self._check_open()
        if topic not in self.topics:
            raise BagError(f"{self.path}: topic {topic!r} is not in the bag (topics: "
                           f"{self._topic_list()})")
        if topic not in self._index:
            self._build_index([topic], progress=False)
        return self._index[topic]

    def topic_timestamps(self, topic: str) -> list[tuple[int, int]]:
        """``(sec, nanosec)`` of every message of ``topic`` (header or receive stamps)."""
        return [e.stamp for e in self._entries(topic)]

    def message(self, topic: str, i: int, raw: bool = False) -> object:
        """Message ``i`` of ``topic`` (bag order), deserialised by rosbags (``raw``: its bytes)."""
        entries = self._entries(topic)
        n = len(entries)
        if not -n <= i < n:
            raise BagError(f"{self.path}: {topic} message {i} out of range ({n} messages)")
        return self._read_entry(topic, i % n, raw)

    def read(self, topic: str, i: int) -> object:
        """Message ``i`` of ``topic`` decoded by its type.

        PointCloud2 -> :class:`Cloud`; Livox CustomMsg -> :func:`cloud_from_livox_custom`;
        Image -> :func:`image_from_msg`; CompressedImage -> :func:`image_from_compressed`;
        CameraInfo -> :class:`CameraModel`; any other type -> the deserialised message.
        """
        ty = self.topics.get(topic)
        src = f"{self.path.name} {topic} #{i}"
        if ty in LIVOX_CUSTOM and self._cdr:
            return cloud_from_livox_custom(self.message(topic, i, raw=True), src)
        msg = self.message(topic, i)
        if ty == POINTCLOUD2:
            return cloud_from_pointcloud2(msg, src)
        if ty == IMAGE:
            return image_from_msg(msg, src)
        if ty == COMPRESSED_IMAGE:
            return image_from_compressed(msg, src)
        if ty == CAMERA_INFO:
            return camera_from_camera_info(msg, src)
        return msg

    def messages(self, topic: str) -> Iterator[tuple[int, object]]:
        """``(receive time ns, deserialised message)`` of every message of ``topic``."""
        self._check_open()
        conns = self._connections(topic)
        if not conns:
            raise BagError(f"{self.path}: topic {topic!r} is not in the bag (topics: "
                           f"{self._topic_list()})")
        for k, (conn, t_ns, raw) in enumerate(self._storage(connections=conns)):
            yield int(t_ns), self._deserialize(raw, conn, k)

    # -- clouds -------------------------------------------------------------------------------

    def _need(self, topic: str | None, kind: str) -> str:
        if topic is None:
            raise DataMissingError(f"{self.path}: no {kind} topic (topics: {self._topic_list()})")
        return topic

    @property
    def timestamps(self) -> list[tuple[int, int]]:
        """``(sec, nanosec)`` of each cloud (empty without a cloud topic)."""
        if self.cloud_topic is None:
            return []
        return self.topic_timestamps(self.cloud_topic)

    def __len__(self) -> int:
        return 0 if self.cloud_topic is None else len(self._index.get(self.cloud_topic, []))

    def stamp(self, i: int) -> float:
        """Stamp of cloud ``i`` in float seconds."""
        topic = self._need(self.cloud_topic, "PointCloud2 (or Livox CustomMsg)")
        ts = self.topic_timestamps(topic)
        if not -len(ts) <= i < len(ts):
            raise BagError(f"{self.path}: frame {i} out of range (bag has {len(ts)} clouds)")
        return stamp_to_seconds(ts[i])

    def cloud(self, i: int) -> Cloud:
        """Cloud ``i`` (every field of the message, frame = ``header.frame_id``)."""
        return self.read(self._need(self.cloud_topic, "PointCloud2 (or Livox CustomMsg)"), i)

    # -- images -------------------------------------------------------------------------------

    @property
    def n_images(self) -> int:
        """Number of messages on the image topic (0 without one)."""
        return 0 if self.image_topic is None else len(self._entries(self.image_topic))

    @property
    def image_timestamps(self) -> list[tuple[int, int]]:
        """``(sec, nanosec)`` of each image (empty without an image topic)."""
        if self.image_topic is None:
            return []
        return self.topic_timestamps(self.image_topic)

    def image_stamp(self, i: int) -> float:
        """Stamp of image ``i`` in float seconds."""
        ts = self.topic_timestamps(self._need(self.image_topic, "Image / CompressedImage"))
        if not -len(ts) <= i < len(ts):
            raise BagError(f"{self.path}: image {i} out of range (bag has {len(ts)} images)")
        return stamp_to_seconds(ts[i])

    def image(self, i: int) -> np.ndarray:
        """Image ``i`` as ``(H, W, 3)`` uint8 BGR, like :meth:`Recording.image`.

        Grey images are expanded to three channels; a depth image (16-bit, float) raises:
        read it with :meth:`read`.
        """
        topic = self._need(self.image_topic, "Image / CompressedImage")
        return _as_bgr(self.read(topic, i), f"{self.path.name} {topic} #{i}")

    def pair_frames(self, slop: float = 0.05) -> Pairing:
        """Pair each cloud with the nearest image within ``slop`` seconds (:func:`pair_by_stamp`).

        A bag with images but no cloud topic pairs nothing and lists every image in
        ``unpaired_images``.
        """
        return pair_by_stamp(self.timestamps, self.image_timestamps, slop)

    # -- camera ---------------------------------------------------------------------------------

    def camera(self, topic: str | None = None, i: int = 0) -> CameraModel:
        """The camera of CameraInfo message ``i`` of ``topic`` (default :attr:`camera_info_topic`).

        Raises
        ------
        DataMissingError
            When the bag has no CameraInfo topic.
        BagError
            When the topic is not a CameraInfo topic or the camera is not calibrated.
        """
        topic = self._need(topic or self.camera_info_topic, "CameraInfo")
        if self.topics.get(topic) != CAMERA_INFO:
            raise BagError(f"{self.path}: {topic!r} is a {self.topics.get(topic)}, expected "
                           f"{CAMERA_INFO}")
        return self.read(topic, i)

    # -- TF ------------------------------------------------------------------------------------

    @property
    def tf(self) -> TfTree:
        """Every transform of the TF topics (read on first use)."""
        if self._tf is None:
            tree = TfTree(str(self.path))
            for static, names in ((True, self._tf_static_topics), (False, self._tf_topics)):
                for topic in names:
                    if topic not in self.topics:
                        continue
                    if self.topics[topic] != TF_MESSAGE:
                        raise BagError(f"{self.path}: {topic} is a {self.topics[topic]}, "
                                       f"expected {TF_MESSAGE}")
                    for _t, msg in self.messages(topic):
                        for tr in msg.transforms:
                            tree.add(tr, static)
            self._tf = tree
        return self._tf

    def poses(self, target_frame: str = "map", source_frame: str | None = None, *,
              slop: float = 0.0, missing: str = "error") -> Poses:
        """Poses ``T_target_source`` at the cloud stamps, from the bag's TF.

        Parameters
        ----------
        target_frame : str
            The fixed frame (``map``, ``odom``).
        source_frame : str, optional
            The LiDAR frame (default: the clouds' ``header.frame_id``).
        slop : float
            Seconds a cloud may lie before the first / after the last transform of a dynamic
            edge (see :meth:`TfTree.lookup`).
        missing : {"error", "skip"}
            What to do with clouds no transform covers: raise, or leave them out of the
            result with a :class:`UserWarning` naming how many and which.

        Returns
        -------
        Poses
            ``frame = target_frame``, ``child_frame = source_frame``; one pose per cloud
            (per covered cloud with ``missing="skip"``), stamps as :attr:`timestamps`.

        Raises
        ------
        BagError
            No TF in the bag, an unknown or unconnected frame, an uncovered cloud.
        """
        if missing not in ("error", "skip"):
            raise BagError(f"missing: expected 'error' or 'skip', got {missing!r}")
        source = source_frame or self.frame_id
        if source is None:
            raise BagError(f"{self.path}: no source frame (no clouds with a frame_id): give "
                           "source_frame")
        tree = self.tf
        if len(tree) == 0:
            tf_names = ", ".join((*self._tf_topics, *self._tf_static_topics))
            raise BagError(f"{self.path}: the bag has no TF (no messages on {tf_names}; topics: "
                           f"{self._topic_list()}): give poses another way (poses.csv or "
                           "Poses.fixed)")
        ns = _ns_array(self.timestamps)
        if not len(ns):
            raise BagError(f"{self.path}: no clouds to pose")
        ok = tree.covers(target_frame, source, ns, slop=slop)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            if missing == "error" or ok.sum() == 0:
                tree.lookup(target_frame, source, ns[bad[:1]], slop=slop)  # raises, naming why
            warnings.warn(f"{self.path}: {len(bad)} of {len(ns)} clouds have no {target_frame} <- "
                          f"{source} transform and are left out of the poses: "
                          f"{bad[:10].tolist()}{' ...' if len(bad) > 10 else ''}", stacklevel=2)
            ns = ns[ok]
        T = tree.lookup(target_frame, source, ns, slop=slop)
        return Poses(ns, T, frame=target_frame, child_frame=source,
                     source=f"{self.path} TF {target_frame} <- {source}")


# --------------------------------------------------------------------------- export


def export_recording(bag: Bag, out_dir: str | os.PathLike, *, map_frame: str | None = None,
                     pose_slop: float = 0.0, overwrite: bool = False,
                     progress: bool = True) -> Path:
    """Write a bag in the writer-node layout, so every recording tool reads it.

    ``pcl/`` gets every cloud with all its fields and its stamp, ``image/`` every image of
    :attr:`Bag.image_topic` (JPEG, BGR), ``camera_info.yaml`` the first CameraInfo message,
    and, with ``map_frame``, ``poses.csv`` the TF poses of the clouds
    (:meth:`Bag.poses`, raising when one is missing). The folder appears only when complete
    (:class:`~workbench.io.recording.RecordingWriter`).

    Parameters
    ----------
    bag : Bag
    out_dir : path-like
    map_frame : str, optional
        Fixed frame of ``poses.csv`` (``T_map_frame_lidar`` per cloud); none written without.
    pose_slop : float
        Passed to :meth:`Bag.poses`.
    overwrite : bool
        Replace an existing ``out_dir``.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Path
        ``out_dir``.
    """
    from tqdm.auto import tqdm

    from .calibration import camera_info_text
    from .poses import format_poses
    from .recording import RecordingWriter

    poses = bag.poses(map_frame, slop=pose_slop) if map_frame is not None else None
    with RecordingWriter(out_dir, overwrite=overwrite) as w:
        stamps = bag.timestamps
        for i in tqdm(range(len(bag)), desc="clouds", unit="cloud", disable=not progress):
            w.add(bag.cloud(i), stamps[i])
        img_stamps = bag.image_timestamps
        for i in tqdm(range(bag.n_images), desc="images", unit="image", disable=not progress):
            w.add_image(bag.image(i), img_stamps[i])
        if bag.camera_info_topic is not None:
            w.write_file("camera_info.yaml", camera_info_text(bag.camera()).encode())
        if poses is not None:
            w.write_file("poses.csv", format_poses(poses).encode())
        return w.finish()
