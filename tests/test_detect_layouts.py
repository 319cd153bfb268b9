"""Every output layout on small ONNX models built here with the onnx helper API.

Each model's outputs are constants of known values (added to 0 * mean(input), so that
the input is consumed with its declared shape and dtype); the expected boxes are
worked out by hand from those values and the family's documented decode.
"""

from __future__ import annotations

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from workbench.detect import Detector  # noqa: E402
from workbench.detect.layouts import LayoutError  # noqa: E402
from workbench.detect.names import ClassNamesError  # noqa: E402
from workbench.detect.onnx_runner import ModelError  # noqa: E402
from workbench.errors import WorkbenchError  # noqa: E402


def make_model(path, outputs, input_shape, dtype=TensorProto.FLOAT, dynamic_outputs=False,
               metadata=None):  # fmt: skip
    """An ONNX model whose outputs are the given arrays, whatever the input."""
    inp = helper.make_tensor_value_info("images", dtype, list(input_shape))
    nodes = []
    x = "images"
    if dtype != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", [x], ["x32"], to=TensorProto.FLOAT))
        x = "x32"
    nodes.append(helper.make_node("ReduceMean", [x], ["m"], keepdims=0))
    zero = numpy_helper.from_array(np.array(0.0, dtype=np.float32), "zero")
    nodes.append(helper.make_node("Mul", ["m", "zero"], ["z"]))
    outs = []
    for k, (name, arr) in enumerate(outputs):
        arr = np.asarray(arr, dtype=np.float32)
        nodes.append(helper.make_node("Constant", [], [f"c{k}"],
                                      value=numpy_helper.from_array(arr, f"v{k}")))  # fmt: skip
        nodes.append(helper.make_node("Add", [f"c{k}", "z"], [name]))
        dims = [f"d{k}_{i}" for i in range(arr.ndim)] if dynamic_outputs else list(arr.shape)
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, dims))
    graph = helper.make_graph(nodes, "test", [inp], outs, initializer=[zero])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def cells(h, w, strides=(8, 16, 32)):
    return sum((h // s) * (w // s) for s in strides)


def blank(h, w):
    return np.full((h, w, 3), 90, dtype=np.uint8)


# ------------------------------------------------------------------------------ yolov5
@pytest.fixture(scope="module")
def yolov5_model(tmp_path_factory):
    a = 3 * cells(320, 320)  # 6300
    out = np.zeros((1, a, 8), dtype=np.float32)
    out[0, 10] = [100, 120, 40, 60, 0.9, 0.1, 0.8, 0.05]  # score 0.72, class 1
    out[0, 20] = [102, 122, 40, 60, 0.8, 0.0, 0.5, 0.0]  # 0.40, class 1, IoU 0.87 with row 10
    out[0, 30] = [100, 120, 40, 60, 0.9, 0.0, 0.0, 0.5]  # 0.45, class 2, same box as row 10
    out[0, 40] = [200, 200, 20, 20, 0.2, 1.0, 0.0, 0.0]  # objectness 0.2 < conf
    out[0, 50] = [250, 250, 20, 20, 0.9, 0.25, 0.0, 0.0]  # 0.225 < conf
    out[0, 60] = [250, 40, 30, 20, 0.6, 0.9, 0.0, 0.0]  # 0.54, class 0
    return make_model(tmp_path_factory.mktemp("v5") / "v5.onnx", [("output0", out)], (1, 3, 320, 320))


def test_yolov5_classwise_and_agnostic(yolov5_model):
    det = Detector(yolov5_model, names=["a", "b", "c"])
    assert det.layout == "yolov5" and det.preset == "yolov5" and det.input_hw == (320, 320)
    # image 160 x 160: r = 2, no padding: original = input / 2
    d = det.detect(blank(160, 160))
    np.testing.assert_allclose(d.scores, [0.72, 0.54, 0.45], rtol=1e-6)
    assert d.labels == ["b", "a", "c"]
    np.testing.assert_allclose(d.xyxy, np.array([[80, 90, 120, 150], [235, 30, 265, 50],
                                                 [80, 90, 120, 150]]) / 2, atol=1e-4)  # fmt: skip
    d = Detector(yolov5_model, names=["a", "b", "c"], agnostic=True).detect(blank(160, 160))
    assert d.labels == ["b", "a"]
    d = Detector(yolov5_model, names=["a", "b", "c"], max_det=1).detect(blank(160, 160))
    assert d.labels == ["b"]


def test_yolov5_centred_letterbox(yolov5_model):
    # image 160 x 320 (h x w): r = 1, resized 320 x 160 placed at top = round(80 - 0.1) = 80
    d = Detector(yolov5_model, conf=0.5).detect(blank(160, 320))
    np.testing.assert_allclose(d.xyxy, [[80, 10, 120, 70], [235, 0, 265, 0]], atol=1e-4)
    # the second box (y 30..50 in the input) lies in the top padding: clipped to y = 0


# ------------------------------------------------------------------------------ yolov8
def _v8_output(h, w, c=2):
    out = np.zeros((1, 4 + c, cells(h, w)), dtype=np.float32)
    out[0, :, 7] = [200, 100, 50, 20, 0.1, 0.9]  # class 1, xyxy (175, 90, 225, 110)
    out[0, :, 8] = [60, 200, 40, 40, 0.3, 0.2]  # class 0, 0.3, xyxy (40, 180, 80, 220)
    return out


def test_yolov8_non_square_input(tmp_path):
    # input H = 256, W = 384; image 128 x 192: r = 2, no padding. Were H and W swapped,
    # r would be min(384/128, 256/192) = 4/3 with padding, and the boxes would differ.
    path = make_model(tmp_path / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))
    det = Detector(path, names=["p", "q"])
    assert det.layout == "yolov8" and det.input_hw == (256, 384) and det.preset == "ultralytics"
    d = det.detect(blank(128, 192))
    assert d.labels == ["q", "p"]
    np.testing.assert_allclose(d.scores, [0.9, 0.3], rtol=1e-6)
    np.testing.assert_allclose(d.xyxy, [[87.5, 45, 112.5, 55], [20, 90, 40, 110]], atol=1e-4)
    assert d.source == "v8.onnx"


def test_yolov8_float16_input_and_metadata_names_and_imgsz(tmp_path):
    # dynamic input axes: the size comes from the ultralytics `imgsz` metadata
    path = make_model(
        tmp_path / "v8h.onnx", [("output0", _v8_output(256, 384))],
        ("batch", 3, "height", "width"), dtype=TensorProto.FLOAT16, dynamic_outputs=True,
        metadata={"names": "{0: 'cat', 1: 'dog'}", "imgsz": "[256, 384]"},
    )  # fmt: skip
    det = Detector(path)
    assert det.input_dtype == np.float16 and det.input_hw == (256, 384)
    assert det.names == ("cat", "dog")
    assert det.prepare(blank(128, 192))[0].dtype == np.float16
    d = det.detect(blank(128, 192))
    assert d.labels == ["dog", "cat"]
    np.testing.assert_allclose(d.xyxy, [[87.5, 45, 112.5, 55], [20, 90, 40, 110]], atol=1e-4)


# ------------------------------------------------------------------------------ end2end
def test_end2end_no_nms(tmp_path):
    out = np.zeros((1, 300, 6), dtype=np.float32)
    out[0, 0] = [10, 20, 110, 220, 0.9, 3]
    out[0, 1] = [12, 22, 112, 222, 0.8, 3]  # overlaps row 0 (IoU 0.94), kept: no NMS
    out[0, 2] = [300, 300, 310, 330, 0.2, 1]  # below conf
    path = make_model(tmp_path / "e2e.onnx", [("output0", out)], (1, 3, 640, 640))
    det = Detector(path, names=[f"n{i}" for i in range(5)])
    assert det.layout == "end2end"
    d = det.detect(blank(640, 640))
    assert d.labels == ["n3", "n3"]
    np.testing.assert_allclose(d.xyxy, out[0, :2, :4], atol=1e-4)
    np.testing.assert_allclose(d.scores, [0.9, 0.8], rtol=1e-6)
    with pytest.raises(ClassNamesError, match="class id 3"):
        Detector(path, names=["a", "b"]).detect(blank(640, 640))


# ------------------------------------------------------------------------------ yolox
def _yolox_output(h, w):
    out = np.zeros((1, cells(h, w), 7), dtype=np.float32)
    # stride-16 level starts after (h/8) * (w/8) cells; cell row 5, col 7 of a (h/16) x (w/16)
    # grid stored row-major: x = (0.5 + 7) * 16 = 120, y = (0.25 + 5) * 16 = 84,
    # w = exp(ln 2) * 16 = 32, h = exp(0) * 16 = 16 -> xyxy (104, 76, 136, 92)
    i = (h // 8) * (w // 8) + 5 * (w // 16) + 7
    out[0, i] = [0.5, 0.25, np.log(2.0), 0.0, 0.9, 0.2, 0.8]  # score 0.72, class 1
    # stride-8 cell row 2, col 3: centre (3*8, 2*8) = (24, 16), w = h = 8 -> (20, 12, 28, 20)
    out[0, 2 * (w // 8) + 3] = [0, 0, 0, 0, 0.5, 0.9, 0.0]  # score 0.45, class 0
    return out


def test_yolox_grid_non_square_top_left(tmp_path):
    path = make_model(tmp_path / "yx.onnx", [("output", _yolox_output(256, 384))], (1, 3, 256, 384))
    det = Detector(path, names=["a", "b"])
    assert det.layout == "yolox" and det.preset == "yolox"
    # image 64 x 192: r = min(256/64, 384/192) = 2, placed top-left: original = input / 2
    d = det.detect(blank(64, 192))
    assert d.labels == ["b", "a"]
    np.testing.assert_allclose(d.scores, [0.72, 0.45], rtol=1e-6)
    np.testing.assert_allclose(d.xyxy, np.array([[104, 76, 136, 92], [20, 12, 28, 20]]) / 2,
                               atol=1e-4)  # fmt: skip


def test_yolox_dynamic_axes_take_the_configured_size(tmp_path):
    path = make_model(tmp_path / "yxd.onnx", [("output", _yolox_output(256, 384))],
                      ("n", 3, "h", "w"), dynamic_outputs=True)  # fmt: skip
    det = Detector(path, layout="yolox", input_size=(256, 384))
    assert det.input_hw == (256, 384) and det.dynamic_input
    d = det.detect(blank(64, 192))
    np.testing.assert_allclose(d.xyxy[0], np.array([104, 76, 136, 92]) / 2, atol=1e-4)
    # the grid of another input size does not fit the 2016 rows: a clear error
    with pytest.raises(LayoutError, match="output shapes seen"):
        Detector(path, layout="yolox", input_size=(320, 320))


# ------------------------------------------------------------------------------ darknet
def test_darknet_boxes_and_confs(tmp_path):
    boxes = np.zeros((1, 10, 1, 4), dtype=np.float32)
    confs = np.zeros((1, 10, 3), dtype=np.float32)
    boxes[0, 4, 0] = [0.25, 0.5, 0.5, 0.75]  # input (80, 160, 160, 240) at 320 x 320
    confs[0, 4] = [0.0, 0.0, 0.6]
    path = make_model(tmp_path / "dk.onnx", [("boxes", boxes), ("confs", confs)], (1, 3, 320, 320))
    det = Detector(path, names=["a", "b", "c"])
    assert det.layout == "darknet" and det.preprocess.letterbox == "stretch"
    # image 160 x 640, stretched: x_orig = x_in * 640 / 320, y_orig = y_in * 160 / 320
    d = det.detect(blank(160, 640))
    assert d.labels == ["c"]
    np.testing.assert_allclose(d.xyxy, [[160, 80, 320, 120]], atol=1e-4)


# ------------------------------------------------------------------------------ nanodet
def test_nanodet_distribution_bins(tmp_path):
    h = w = 320
    c = 3
    per = [(h // s) * (w // s) for s in (8, 16, 32)]  # 1600, 400, 100
    cls = [np.zeros((1, n, c), dtype=np.float32) for n in per]
    reg = [np.zeros((1, n, 32), dtype=np.float32) for n in per]
    # stride 16, cell row 10, col 4: centre ((4 + 0.5) * 16, (10 + 0.5) * 16) = (72, 168)
    i = 10 * (w // 16) + 4
    cls[1][0, i] = [0.1, 0.7, 0.2]
    side = np.zeros((4, 8), dtype=np.float32)
    side[0] = 0.0  # uniform over 0..7: 3.5 bins -> left 56
    side[1, 1] = 100.0  # bin 1 -> top 16
    side[2, [2, 4]] = 100.0  # half on 2, half on 4 -> right 48
    side[3, 0] = 100.0  # bin 0 -> bottom 0
    reg[1][0, i] = side.ravel()
    outputs = []
    for k in range(3):  # distribution outputs listed first: pairing goes by the columns
        outputs += [(f"reg{k}", reg[k]), (f"cls{k}", cls[k])]
    path = make_model(tmp_path / "nd.onnx", outputs, (1, 3, h, w))
    det = Detector(path, names=["a", "b", "c"])
    assert det.layout == "nanodet" and det.preset == "nanodet"
    # input xyxy (72 - 56, 168 - 16, 72 + 48, 168 + 0) = (16, 152, 120, 168); image 160 x 320:
    # r = 1, centred: top = round(80 - 0.1) = 80
    d = det.detect(blank(160, 320))
    assert d.labels == ["b"]
    np.testing.assert_allclose(d.scores, [0.7], rtol=1e-6)
    np.testing.assert_allclose(d.xyxy, [[16, 72, 120, 88]], atol=1e-3)


def test_nanodet_plus_single_output(tmp_path):
    # NanoDet-Plus: one (N, A, C + 32) output over strides 8/16/32/64, priors at (x s, y s)
    h = w = 320
    n = cells(h, w, (8, 16, 32, 64))  # 1600 + 400 + 100 + 25
    out = np.zeros((1, n, 2 + 32), dtype=np.float32)
    # stride 32, cell row 3, col 6: prior (6 * 32, 3 * 32) = (192, 96)
    i = 1600 + 400 + 3 * 10 + 6
    out[0, i, :2] = [0.6, 0.1]
    side = np.zeros((4, 8), dtype=np.float32)
    side[:, 1] = 100.0  # every side 1 bin -> 32 px
    out[0, i, 2:] = side.ravel()
    path = make_model(tmp_path / "ndp.onnx", [("output", out)], (1, 3, h, w))
    # (1, 2125, 34) has the shape of YOLOX grid outputs (29 classes): the layout must be given
    assert Detector(path).layout == "yolox"
    det = Detector(path, layout="nanodet", names=["a", "b"])
    assert det.info.strides == (8, 16, 32, 64)
    d = det.detect(blank(h, w))
    assert d.labels == ["a"]
    np.testing.assert_allclose(d.xyxy, [[160, 64, 224, 128]], atol=1e-3)


# ------------------------------------------------------------------------------ seg
def test_yolov8_seg_masks_cropped_to_the_box(tmp_path):
    h, w = 64, 96
    a = cells(h, w)  # 126
    out = np.zeros((1, 4 + 2 + 2, a), dtype=np.float32)  # C = 2, nm = 2
    out[0, :, 5] = [40, 24, 64, 32, 0.9, 0.0, 1.0, 0.0]  # class 0, box (8, 8, 72, 40), proto 0
    out[0, :, 100] = [80, 50, 16, 8, 0.0, 0.8, 0.0, 1.0]  # class 1, box (72, 46, 88, 54), proto 1
    protos = np.zeros((1, 2, h // 4, w // 4), dtype=np.float32)
    protos[0, 0] = -8.0
    protos[0, 0, :, :12] = 8.0  # proto 0: inside for proto columns 0..11 (image columns < 48)
    protos[0, 1] = 8.0  # proto 1: inside everywhere
    path = make_model(tmp_path / "seg.onnx", [("output0", out), ("output1", protos)], (1, 3, h, w))
    det = Detector(path, names=["x", "y"])
    assert det.layout == "yolov8-seg"
    d = det.detect(blank(h, w))  # same size: no letterbox
    assert d.labels == ["x", "y"] and d.masks.shape == (2, h, w)
    np.testing.assert_allclose(d.xyxy, [[8, 8, 72, 40], [72, 46, 88, 54]], atol=1e-4)
    # mask 0: pixel centres inside the box (rows 8..39, columns 8..71) and left of the proto
    # step: bilinear x4 puts the 0.5 crossing at image column 47.5 -> columns 8..47
    want0 = np.zeros((h, w), bool)
    want0[8:40, 8:48] = True
    want1 = np.zeros((h, w), bool)
    want1[46:54, 72:88] = True
    np.testing.assert_array_equal(d.masks[0], want0)
    np.testing.assert_array_equal(d.masks[1], want1)
    assert d.select([1]).masks.shape == (1, h, w)


# ------------------------------------------------------------------------------ errors
def test_unknown_output_shape_names_shapes_and_layouts(tmp_path):
    path = make_model(tmp_path / "odd.onnx", [("out", np.zeros((1, 10)))], (1, 3, 320, 320))
    with pytest.raises(LayoutError) as exc:
        Detector(path)
    msg = str(exc.value)
    assert "odd.onnx" in msg and "(1, 10)" in msg and "layouts known" in msg and "yolox" in msg


def test_forced_layout_that_does_not_fit(tmp_path):
    path = make_model(tmp_path / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))
    with pytest.raises(LayoutError, match="do not fit layout 'darknet'"):
        Detector(path, layout="darknet")
    with pytest.raises(WorkbenchError, match="unknown layout"):
        Detector(path, layout="yolov99")


def test_names_count_must_match(tmp_path):
    path = make_model(tmp_path / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))
    names = tmp_path / "three.names"
    names.write_text("a\nb\nc\n")
    with pytest.raises(ClassNamesError, match="three.names: 3 class names.*2 classes"):
        Detector(path, names=names)


def test_not_onnx_and_bad_input(tmp_path):
    bad = tmp_path / "model.onnx"
    bad.write_text("this is not a protobuf")
    with pytest.raises(ModelError, match="model.onnx: not an ONNX model"):
        Detector(bad)
    with pytest.raises(ModelError, match="not found"):
        Detector(tmp_path / "missing.onnx")
    path = make_model(tmp_path / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))
    det = Detector(path)
    with pytest.raises(WorkbenchError, match="uint8"):
        det.detect(np.zeros((10, 10, 3), dtype=np.float32))
    with pytest.raises(WorkbenchError, match=r"\(H, W, 3\)"):
        det.detect(np.zeros((10, 10, 2), dtype=np.uint8))
    # grey and BGRA images are accepted
    assert len(det.detect(np.zeros((128, 192), np.uint8))) == 2
    assert len(det.detect(np.zeros((128, 192, 4), np.uint8))) == 2


# ------------------------------------------------------- outputs that cannot be the layout
def test_yolox_outputs_read_as_nanodet_are_an_error_naming_yolox(tmp_path):
    """A (1, A, 5 + C) YOLOX output also fits NanoDet's concatenated shape (1, A, C' + 32):
    decoded as NanoDet, the box columns became class scores up to 3.6."""
    out = _yolox_output(256, 384)
    out[0, :, 2:4] = 1.5  # log(w / stride): box columns above 1
    out = np.concatenate([out, np.zeros((1, out.shape[1], 32), np.float32)], axis=2)
    path = make_model(tmp_path / "yx.onnx", [("output", out)], (1, 3, 256, 384))
    assert Detector(path).layout == "yolox"
    det = Detector(path, layout="nanodet")
    with pytest.raises(LayoutError, match=r"yx\.onnx: outputs do not look like layout "
                                          r"'nanodet': its class scores range over \[.*\], "
                                          r"expected probabilities in \[0, 1\]; the output "
                                          r"shapes fit layout 'yolox'"):
        det.detect(blank(64, 192))


def test_scores_that_are_not_probabilities_in_the_recognised_layout(tmp_path):
    """A YOLOv8 export without its sigmoid: logits up to 5 are not scores."""
    out = np.zeros((1, 6, cells(320, 320)), np.float32)
    out[0, :4] = [[100], [120], [40], [60]]
    out[0, 4:] = np.linspace(-3, 5, cells(320, 320))
    path = make_model(tmp_path / "logits.onnx", [("output0", out)], (1, 3, 320, 320))
    det = Detector(path)
    assert det.layout == "yolov8"
    with pytest.raises(LayoutError, match=r"'yolov8': its class scores \(rows 4\.\.\) range "
                                          r"over \[-3, 5\].*scores are not probabilities"):
        det.detect(blank(32, 32))
    out[0, 4:] = np.clip(out[0, 4:], 0.0, 1.0 + 0.005)  # within the tolerance: fine
    path = make_model(tmp_path / "ok.onnx", [("output0", out)], (1, 3, 320, 320))
    assert len(Detector(path).detect(blank(32, 32))) >= 1


def test_input_size_on_static_axes(tmp_path):
    """--input-size was silently ignored on a model with a fixed input."""
    path = make_model(tmp_path / "v8.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384))
    with pytest.raises(ModelError, match=r"v8\.onnx: input size 320x320 .* asked, but the "
                                         r"model's input 'images' is fixed at 256x384"):
        Detector(path, input_size=(320, 320))
    assert Detector(path, input_size=(256, 384)).input_hw == (256, 384)  # the fixed size: fine
    # one static axis: the other may be chosen
    path = make_model(tmp_path / "h.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, "w"))
    assert Detector(path, input_size=(256, 384)).input_hw == (256, 384)
    with pytest.raises(ModelError, match=r"fixed at 256xany"):
        Detector(path, input_size=(320, 384))


def test_metadata_that_is_not_utf8_is_a_model_error(tmp_path):
    """onnxruntime decodes the metadata strings only when asked: a bare UnicodeDecodeError."""
    path = make_model(tmp_path / "m.onnx", [("output0", _v8_output(256, 384))], (1, 3, 256, 384),
                      metadata={"author": "ZZZZ"})
    path.write_bytes(path.read_bytes().replace(b"ZZZZ", b"\xff\xfeZZ"))
    with pytest.raises(ModelError, match=r"m\.onnx: the model's metadata or input / output "
                                         r"names are not UTF-8 text"):
        Detector(path)
