"""The ONNX runner on the real COCO detectors, against reference decodes written here;
KITTI recall/precision; Detections2D, NMS, class names and the deployed message form."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from workbench import Detections2D, ShapeError, WorkbenchError
from workbench.detect import (
    ClassNamesError,
    Detector,
    ImageError,
    box_iou,
    from_detection_msgs,
    nms,
    read_class_names,
    read_image,
    to_detection_msgs,
)

cv2 = pytest.importorskip("cv2")
ort = pytest.importorskip("onnxruntime")


# ------------------------------------------------------------------------ reference decodes
def _session(path):
    so = ort.SessionOptions()
    so.log_severity_level = 3
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def _nms_ref(xyxy, scores, ids, conf=0.25, iou=0.45):
    """OpenCV's class-wise NMS on (x, y, w, h) boxes."""
    if len(xyxy) == 0:
        return np.zeros(0, int)
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    keep = cv2.dnn.NMSBoxesBatched(xywh.tolist(), scores.tolist(), ids.tolist(), conf, iou)
    return np.asarray(keep, dtype=int).reshape(-1)


def yolox_reference(model, image):
    """YOLOX's documented decode in plain numpy: top-left letterbox with 114, BGR, no
    scaling; xy = (xy + grid) * stride, wh = exp(wh) * stride; score = obj x class."""
    h, w = image.shape[:2]
    r = min(416 / h, 416 / w)
    nw, nh = int(w * r), int(h * r)
    padded = np.full((416, 416, 3), 114, np.uint8)
    padded[:nh, :nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    x = padded.transpose(2, 0, 1)[None].astype(np.float32)
    out = _session(model).run(None, {"images": x})[0][0].astype(np.float64)
    grids, strides = [], []
    for s in (8, 16, 32):
        xv, yv = np.meshgrid(np.arange(416 // s), np.arange(416 // s))
        grids.append(np.stack([xv, yv], axis=2).reshape(-1, 2))
        strides.append(np.full((grids[-1].shape[0], 1), s))
    grids, strides = np.concatenate(grids), np.concatenate(strides)
    xy = (out[:, :2] + grids) * strides
    wh = np.exp(out[:, 2:4]) * strides
    xyxy = np.concatenate([xy - wh / 2, xy + wh / 2], axis=1) / r
    scores_all = out[:, 4:5] * out[:, 5:]
    ids = scores_all.argmax(axis=1)
    scores = scores_all.max(axis=1)
    m = scores > 0.25
    xyxy, scores, ids = xyxy[m], scores[m], ids[m]
    keep = _nms_ref(xyxy, scores, ids)
    return xyxy[keep], scores[keep], ids[keep]


def nanodet_reference(model, image):
    """NanoDet-m: centred letterbox padded with 0, BGR, (x - mean) / std; outputs 0..2 are
    the class scores (sigmoid) of strides 8/16/32 and 3..5 the 4 x 8 distribution bins;
    centre prior ((x + 0.5) s, (y + 0.5) s), distance = softmax . [0..7] x s."""
    h, w = image.shape[:2]
    r = min(416 / h, 416 / w)
    nw, nh = int(round(w * r)), int(round(h * r))
    top, left = (416 - nh) // 2, (416 - nw) // 2
    padded = np.zeros((416, 416, 3), np.uint8)
    padded[top:top + nh, left:left + nw] = cv2.resize(image, (nw, nh))  # fmt: skip
    x = (padded.astype(np.float32) - [103.53, 116.28, 123.675]) / [57.375, 57.12, 58.395]
    sess = _session(model)
    outs = sess.run(None, {sess.get_inputs()[0].name: x.transpose(2, 0, 1)[None].astype(np.float32)})
    boxes, scores, ids = [], [], []
    for k, s in enumerate((8, 16, 32)):
        cls, reg = outs[k][0].astype(np.float64), outs[k + 3][0].astype(np.float64)
        n = 416 // s
        yv, xv = np.mgrid[0:n, 0:n]
        cx, cy = (xv.ravel() + 0.5) * s, (yv.ravel() + 0.5) * s
        e = np.exp(reg.reshape(-1, 4, 8) - reg.reshape(-1, 4, 8).max(axis=2, keepdims=True))
        d = (e / e.sum(axis=2, keepdims=True) * np.arange(8)).sum(axis=2) * s
        boxes.append(np.stack([cx - d[:, 0], cy - d[:, 1], cx + d[:, 2], cy + d[:, 3]], axis=1))
        scores.append(cls.max(axis=1))
        ids.append(cls.argmax(axis=1))
    xyxy, scores, ids = np.concatenate(boxes), np.concatenate(scores), np.concatenate(ids)
    xyxy = (xyxy - [left, top, left, top]) / r
    xyxy = np.clip(xyxy, 0, [w, h, w, h])
    m = scores > 0.25
    xyxy, scores, ids = xyxy[m], scores[m], ids[m]
    keep = _nms_ref(xyxy, scores, ids)
    return xyxy[keep], scores[keep], ids[keep]


def _compare(dets, ref, names):
    """Same detections (class, score) in both, boxes within 2 px; returns the rows."""
    rxyxy, rscores, rids = ref
    assert len(dets) == len(rscores), (dets.to_dicts(), rscores)
    rows = []
    used = set()
    for box, s, c in zip(dets.xyxy, dets.scores, dets.class_ids, strict=True):
        cand = [j for j in range(len(rids)) if rids[j] == c and j not in used]
        assert cand, f"no reference {names[c]}"
        j = max(cand, key=lambda j: box_iou(box[None], rxyxy[j][None])[0, 0])
        used.add(j)
        diff = float(np.abs(box - rxyxy[j]).max())
        rows.append((names[c], float(s), float(rscores[j]), diff))
        assert diff <= 2.0, (names[c], box, rxyxy[j])
        assert abs(s - rscores[j]) < 0.02
    return rows


def test_yolox_nano_dog(shared_file):
    model = shared_file("detectors/yolox_nano.onnx")
    names = read_class_names(shared_file("detectors/coco.names"))
    image = read_image(shared_file("detectors/dog.jpg"))
    det = Detector(model, names=names)
    assert det.layout == "yolox" and det.preset == "yolox" and det.input_hw == (416, 416)
    d = det.detect(image)
    labels = set(d.labels)
    assert {"dog", "bicycle"} <= labels and labels & {"car", "truck"}
    rows = _compare(d, yolox_reference(model, image), names)
    print("\nyolox_nano on dog.jpg: class, score, reference score, max box difference (px)")
    for r in rows:
        print(f"  {r[0]:<8} {r[1]:.4f} {r[2]:.4f} {r[3]:.4f}")


def test_nanodet_m_dog(shared_file):
    model = shared_file("detectors/nanodet_m_416.onnx")
    names = read_class_names(shared_file("detectors/coco.names"))
    image = read_image(shared_file("detectors/dog.jpg"))
    det = Detector(model, names=names)
    assert det.layout == "nanodet" and det.info.strides == (8, 16, 32)
    d = det.detect(image)
    labels = set(d.labels)
    assert {"dog", "bicycle"} <= labels and labels & {"car", "truck"}
    rows = _compare(d, nanodet_reference(model, image), names)
    print("\nnanodet_m_416 on dog.jpg: class, score, reference score, max box difference (px)")
    for r in rows:
        print(f"  {r[0]:<8} {r[1]:.4f} {r[2]:.4f} {r[3]:.4f}")


def test_session_created_once_per_model(shared_file):
    model = shared_file("detectors/yolox_nano.onnx")
    a, b = Detector(model, conf=0.3), Detector(model, conf=0.5)
    assert a.session is b.session
    assert a.with_thresholds(conf=0.9).session is a.session


# ------------------------------------------------------------------------ KITTI
KITTI_CLASSES = {"Car": "car", "Van": "car", "Pedestrian": "person", "Person_sitting": "person"}


def _match(dets: np.ndarray, scores: np.ndarray, gts: np.ndarray, thr: float = 0.5):
    """Greedy one-to-one matching by decreasing score at IoU >= thr; matched flags."""
    matched = np.zeros(len(dets), bool)
    taken = np.zeros(len(gts), bool)
    for i in np.argsort(-scores):
        if len(gts) == 0:
            break
        iou = box_iou(dets[i][None], gts)[0]
        iou[taken] = -1
        j = int(iou.argmax())
        if iou[j] >= thr:
            matched[i] = taken[j] = True
    return matched, taken


def test_yolox_on_kitti_recall_precision(shared_file):
    from workbench.io.kitti import read_kitti_frame

    model = shared_file("detectors/yolox_nano.onnx")
    names = read_class_names(shared_file("detectors/coco.names"))
    for f in ("000000", "000001", "000002"):
        shared_file(f"kitti/training/image_2/{f}.png")
        shared_file(f"kitti/training/label_2/{f}.txt")
    root = shared_file("kitti/training")
    det = Detector(model, names=names)
    tp = {"car": 0, "person": 0}
    n_gt = {"car": 0, "person": 0}
    n_det = {"car": 0, "person": 0}
    for f in ("000000", "000001", "000002"):
        frame = read_kitti_frame(root, f)
        d = det.detect(frame.image)
        dontcare = np.array([o.box2d for o in frame.objects if o.is_dontcare]).reshape(-1, 4)
        for cls in ("car", "person"):
            gts = np.array([o.box2d for o in frame.objects if KITTI_CLASSES.get(o.type) == cls])
            gts = gts.reshape(-1, 4)
            sel = d.select(np.array(d.labels) == cls) if len(d) else d
            matched, _ = _match(sel.xyxy, sel.scores, gts)
            # an unmatched detection mostly (>= 50 % of its area) inside a DontCare region
            # is not counted (KITTI's rule for DontCare)
            area = np.prod(sel.xyxy[:, 2:] - sel.xyxy[:, :2], axis=1)
            if len(dontcare) and len(sel):
                lt = np.maximum(sel.xyxy[:, None, :2], dontcare[None, :, :2])
                rb = np.minimum(sel.xyxy[:, None, 2:], dontcare[None, :, 2:])
                inter = np.prod(np.clip(rb - lt, 0, None), axis=2).max(axis=1)
                ignored = ~matched & (inter >= 0.5 * np.maximum(area, 1e-9))
            else:
                ignored = np.zeros(len(sel), bool)
            tp[cls] += int(matched.sum())
            n_gt[cls] += len(gts)
            n_det[cls] += int((~ignored).sum())
    print("\nYOLOX-Nano on KITTI 000000-000002 at IoU 0.5 (conf 0.25):")
    for cls in ("car", "person"):
        rec = tp[cls] / n_gt[cls] if n_gt[cls] else float("nan")
        prec = tp[cls] / n_det[cls] if n_det[cls] else float("nan")
        print(f"  {cls:<7} gt {n_gt[cls]:2d}  detections {n_det[cls]:2d}  tp {tp[cls]:2d}  "
              f"recall {rec:.3f}  precision {prec:.3f}")  # fmt: skip
    all_tp, all_gt, all_det = sum(tp.values()), sum(n_gt.values()), sum(n_det.values())
    assert all_gt > 0
    assert all_tp / all_gt >= 0.4
    assert all_tp / all_det >= 0.6


# ------------------------------------------------------------------------ Detections2D
def test_detections2d_fields_and_methods():
    d = Detections2D([[0, 0, 10, 10], [5, 5, 8, 9]], [0.9, 0.4], [1, 0], ("a", "b"), source="m")
    assert len(d) == 2 and d.labels == ["b", "a"] and d.xyxy.dtype == np.float64
    assert d.class_ids.dtype == np.int64
    assert d.to_dicts() == [{"class": "b", "score": 0.9, "xyxy": [0.0, 0.0, 10.0, 10.0]},
                            {"class": "a", "score": 0.4, "xyxy": [5.0, 5.0, 8.0, 9.0]}]  # fmt: skip
    assert d.select(d.scores > 0.5).labels == ["b"]
    assert d.select([1, 0]).labels == ["a", "b"]
    e = Detections2D.empty(("a", "b"), "m")
    assert len(e) == 0 and e.xyxy.shape == (0, 4) and e.to_dicts() == []
    c = Detections2D.concat([d, e, d])
    assert len(c) == 4 and c.source == "m" and c.names == ("a", "b")
    with pytest.raises(ShapeError, match="Detections2D.xyxy"):
        Detections2D([[0, 0, 1]], [0.5], [0])
    with pytest.raises(ShapeError, match="Detections2D.scores"):
        Detections2D([[0, 0, 1, 1]], [0.5, 0.2], [0])
    with pytest.raises(ShapeError, match="Detections2D.class_ids"):
        Detections2D([[0, 0, 1, 1]], [0.5], [2], ("a", "b"))
    with pytest.raises(ShapeError, match="x2 >= x1"):
        Detections2D([[5, 0, 1, 1]], [0.5], [0])
    with pytest.raises(ShapeError, match="Detections2D.masks"):
        Detections2D([[0, 0, 1, 1]], [0.5], [0], masks=np.zeros((2, 4, 4), bool))
    with pytest.raises(ShapeError, match="names differ"):
        Detections2D.concat([d, Detections2D.empty(("x",))])
    # arrays are not shared with the caller's lists and the dataclass is frozen
    with pytest.raises(AttributeError):
        d.scores = np.zeros(2)


# ------------------------------------------------------------------------ NMS
def _iou_scalar(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _nms_brute(boxes, scores, thr, ids=None):
    order = sorted(range(len(boxes)), key=lambda i: (-scores[i], i))
    keep = []
    for i in order:
        if all(
            (ids is not None and ids[i] != ids[k]) or _iou_scalar(boxes[i], boxes[k]) <= thr
            for k in keep
        ):
            keep.append(i)
    return keep


def test_box_iou_against_scalar_formula():
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 50, (7, 2))
    a = np.concatenate([a, a + rng.uniform(1, 30, (7, 2))], axis=1)
    b = rng.uniform(0, 50, (5, 2))
    b = np.concatenate([b, b + rng.uniform(1, 30, (5, 2))], axis=1)
    want = np.array([[_iou_scalar(x, y) for y in b] for x in a])
    np.testing.assert_allclose(box_iou(a, b), want, atol=1e-12)
    assert box_iou(np.zeros((0, 4)), b).shape == (0, 5)


@pytest.mark.parametrize("seed,thr,n", [(s, t, 60) for s, t in itertools.product(range(6), (0.3, 0.5, 0.7))]
                         + [(7, 0.5, 700)])  # fmt: skip
def test_nms_matches_brute_force(seed, thr, n):
    # n = 700 takes the row-by-row path, 60 the IoU-matrix path
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 100, (n, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(5, 40, (n, 2))], axis=1)
    scores = rng.uniform(0, 1, n).round(2)  # ties happen: the lower index wins
    ids = rng.integers(0, 3, n)
    for method in ("opencv", "numpy"):
        assert nms(boxes, scores, thr, method=method).tolist() == _nms_brute(boxes, scores, thr)
        assert nms(boxes, scores, thr, ids, method=method).tolist() == _nms_brute(
            boxes, scores, thr, ids
        )
        assert nms(boxes, scores, thr, ids, max_det=4, method=method).tolist() == _nms_brute(
            boxes, scores, thr, ids
        )[:4]


def test_nms_errors_and_empty():
    assert nms(np.zeros((0, 4)), np.zeros(0)).shape == (0,)
    with pytest.raises(ShapeError, match="nms scores"):
        nms(np.zeros((2, 4)), np.zeros(3))


# ------------------------------------------------------------------------ names
def test_read_class_names_forms(tmp_path):
    (tmp_path / "a.names").write_text("person\nbicycle\ncar\n\n")
    (tmp_path / "b.txt").write_text("x\ny\n")
    (tmp_path / "c.yaml").write_text("path: data\nnames:\n  0: cat\n  1: dog\n")
    (tmp_path / "d.yml").write_text("names: [red, green]\nnc: 2\n")
    (tmp_path / "e.yaml").write_text("names:\n  0: a\n  2: c\n")
    (tmp_path / "f.names").write_text("a\n\nb\n")
    assert read_class_names(tmp_path / "a.names") == ("person", "bicycle", "car")
    assert read_class_names(tmp_path / "b.txt") == ("x", "y")
    assert read_class_names(tmp_path / "c.yaml") == ("cat", "dog")
    assert read_class_names(tmp_path / "d.yml") == ("red", "green")
    with pytest.raises(ClassNamesError, match="e.yaml.*0..1"):
        read_class_names(tmp_path / "e.yaml")
    with pytest.raises(ClassNamesError, match="f.names:2: empty"):
        read_class_names(tmp_path / "f.names")
    with pytest.raises(ClassNamesError, match="not found"):
        read_class_names(tmp_path / "none.names")


def test_class_names_yaml_with_an_id_twice(tmp_path):
    """PyYAML kept the last of two names of one id; now both lines are named."""
    path = tmp_path / "data.yaml"
    path.write_text("names:\n  0: cat\n  1: dog\n  0: bird\n")
    with pytest.raises(ClassNamesError,
                       match=r"data\.yaml:4: duplicate key '0' \(first at line 2\)"):
        read_class_names(path)
    path.write_text("names: [yes, no, on]\n")  # YAML 1.2: words, not booleans
    assert read_class_names(path) == ("yes", "no", "on")


def test_coco_names_file(shared_file):
    names = read_class_names(shared_file("detectors/coco.names"))
    assert len(names) == 80 and names[0] == "person" and names[16] == "dog"


def test_image_that_does_not_decode(tmp_path):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8 not really a jpeg")
    with pytest.raises(ImageError, match="broken.jpg: not an image"):
        read_image(bad)
    with pytest.raises(ImageError, match="not found"):
        read_image(tmp_path / "none.png")


# ------------------------------------------------------------------------ deployed message
def test_detection_msgs_round_trip():
    d = Detections2D([[10, 20, 50, 80], [0, 0, 3, 5]], [0.9, 0.3], [1, 0], ("car", "person"))
    msg = to_detection_msgs(d, frame_id="camera_front", stamp=12.25)
    assert msg["header"] == {"stamp": {"sec": 12, "nanosec": 250000000}, "frame_id": "camera_front"}
    first = msg["detections"][0]
    assert first["results"][0]["hypothesis"] == {"class_id": "person", "score": 0.9}
    assert first["bbox"] == {"center": {"position": {"x": 30.0, "y": 50.0}, "theta": 0.0},
                             "size_x": 40.0, "size_y": 60.0}  # fmt: skip
    back = from_detection_msgs(msg, names=("car", "person"))
    np.testing.assert_allclose(back.xyxy, d.xyxy)
    assert back.labels == d.labels and np.allclose(back.scores, d.scores)
    idx = to_detection_msgs(d, class_id="index")
    assert idx["detections"][1]["results"][0]["hypothesis"]["class_id"] == "0"
    assert from_detection_msgs(idx).class_ids.tolist() == [1, 0]


def test_yolox_nano_with_the_nanodet_layout_is_an_error(shared_file):
    """It gave 300 boxes with scores up to 3.61 (YOLOX box columns read as class scores)."""
    model = shared_file("detectors/yolox_nano.onnx")
    det = Detector(model, layout="nanodet")
    with pytest.raises(WorkbenchError, match=r"outputs do not look like layout 'nanodet'.*"
                                             r"the output shapes fit layout 'yolox'"):
        det.detect(read_image(shared_file("detectors/dog.jpg")))


def test_input_size_on_a_static_model(shared_file):
    model = shared_file("detectors/yolox_nano.onnx")
    with pytest.raises(WorkbenchError, match=r"fixed at 416x416"):
        Detector(model, input_size=(320, 320))
    assert Detector(model, input_size=(416, 416)).input_hw == (416, 416)
