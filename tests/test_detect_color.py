"""HSV colour segmentation (all_seaing's node): hand-made images, morphology, config files,
and recall / precision on generated frames against their ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from workbench.detect import (
    ColorConfig,
    ColorConfigError,
    ColorSegmenter,
    read_color_config,
    segment_colors,
    write_color_config,
)
from workbench.errors import ShapeError
from workbench.types import Detections2D

GREY = (128, 128, 128)


def bgr_of_hsv(h: int, s: int, v: int) -> tuple[int, int, int]:
    """The BGR pixel OpenCV converts from an OpenCV HSV triple (H 0..179)."""
    px = cv2.cvtColor(np.uint8([[[h, s, v]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return tuple(int(c) for c in px)


#: Ranges written for the hand-made images (OpenCV HSV).
RANGES = {
    "red": [0, 8, 120, 255, 80, 255],
    "red2": [172, 179, 120, 255, 80, 255],
    "green": [50, 70, 120, 255, 80, 255],
    "blue": [110, 130, 120, 255, 80, 255],
}


def node_boxes(image: np.ndarray, lo, hi, lo2=None, hi2=None) -> list[tuple[int, ...]]:
    """The node's own OpenCV calls (erode 5x5, dilate 7x7, contours, boundingRect), as
    ``(x, y, x + w, y + h)``, sorted; the reference for our boxes."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    m = cv2.inRange(hsv, np.array(lo), np.array(hi))
    if lo2 is not None:
        m = m + cv2.inRange(hsv, np.array(lo2), np.array(hi2))
    m = cv2.dilate(cv2.erode(m, np.ones((5, 5), np.uint8)), np.ones((7, 7), np.uint8))
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return sorted((x, y, x + w, y + h) for x, y, w, h in map(cv2.boundingRect, cs))


def boxes_of(d: Detections2D, name: str) -> list[tuple[int, ...]]:
    sel = d.xyxy[np.array(d.labels) == name]
    return sorted(tuple(int(v) for v in b) for b in sel)


@pytest.fixture
def scene() -> np.ndarray:
    """Grey 240 x 320 image: a red rectangle across the hue wrap, a green and a blue one."""
    img = np.full((240, 320, 3), GREY, np.uint8)
    img[20:60, 30:60] = bgr_of_hsv(3, 220, 200)     # red, H = 3
    img[20:60, 60:90] = bgr_of_hsv(176, 220, 200)   # the same object's other half, H = 176
    img[100:150, 40:120] = bgr_of_hsv(60, 200, 180)   # green
    img[160:230, 200:260] = bgr_of_hsv(120, 230, 160)  # blue
    return img


# ------------------------------------------------------------------------------ hand-made images


def test_known_rectangles_give_their_boxes(scene):
    d = ColorSegmenter(RANGES).segment(scene)
    assert isinstance(d, Detections2D) and d.source == "hsv"
    assert d.names == ("red", "green", "blue")  # red2 merged into red, never a class
    assert np.all(d.scores == 1.0)
    # a solid rectangle [x0, x1) x [y0, y1) comes out 1 px larger all round (erode 2, dilate 3)
    assert boxes_of(d, "red") == [(29, 19, 91, 61)]
    assert boxes_of(d, "green") == [(39, 99, 121, 151)]
    assert boxes_of(d, "blue") == [(199, 159, 261, 231)]
    # ... which is what the node's own OpenCV calls give
    r = RANGES
    assert boxes_of(d, "red") == node_boxes(scene, r["red"][0::2], r["red"][1::2],
                                            r["red2"][0::2], r["red2"][1::2])
    for name in ("green", "blue"):
        assert boxes_of(d, name) == node_boxes(scene, r[name][0::2], r[name][1::2])
    # masks: each region's pixels after the morphology
    for k in range(len(d)):
        m = d.masks[k]
        ys, xs = np.nonzero(m)
        assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == tuple(d.xyxy[k].astype(int))
    green = d.masks[d.labels.index("green")]
    assert green.sum() == 82 * 52  # the 80 x 50 rectangle grown by 1 px on each side


def test_red_needs_both_ends_of_the_hue_range(scene):
    only_red = {"red": RANGES["red"], "green": RANGES["green"]}
    d = segment_colors(scene, only_red)
    assert boxes_of(d, "red") == [(29, 19, 61, 61)]  # the H = 3 half only
    d2 = segment_colors(scene, {"red": [0, 179, 120, 255, 80, 255]})  # every hue
    assert len(d2) == 3
    # red2 alone is not a config (the node ignores it without red)
    with pytest.raises(ColorConfigError, match="red2: without red"):
        ColorConfig({"red2": RANGES["red2"]})


def test_speck_removed_by_the_erosion_and_gap_closed_by_the_dilation():
    red = bgr_of_hsv(3, 220, 200)
    rng = {"red": RANGES["red"]}
    seg = ColorSegmenter(rng)
    lo, hi = np.array(RANGES["red"][0::2]), np.array(RANGES["red"][1::2])
    for size in (1, 2, 4):  # narrower than the 5 x 5 kernel: gone
        img = np.full((60, 60, 3), GREY, np.uint8)
        img[20:20 + size, 20:20 + size] = red
        raw = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lo, hi)
        assert raw.sum() > 0 and cv2.erode(raw, np.ones((5, 5), np.uint8)).sum() == 0
        assert len(seg.segment(img)) == 0
        assert seg.mask(img, "red", morphology=False).sum() == size * size
    img = np.full((60, 60, 3), GREY, np.uint8)
    img[20:25, 20:25] = red  # 5 x 5 survives the erosion as one pixel, dilated to 7 x 7
    assert boxes_of(seg.segment(img), "red") == [(19, 19, 26, 26)]
    # two 20 x 20 squares with a gap of g columns: closed for g <= 2, kept apart for g >= 3
    for gap, n in ((1, 1), (2, 1), (3, 2), (5, 2)):
        img = np.full((60, 80, 3), GREY, np.uint8)
        img[20:40, 10:30] = red
        img[20:40, 30 + gap:50 + gap] = red
        d = seg.segment(img)
        assert len(d) == n, gap
        assert boxes_of(d, "red") == node_boxes(img, lo, hi)
        ours = seg.mask(img, "red")
        raw = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lo, hi)
        ref = cv2.dilate(cv2.erode(raw, np.ones((5, 5), np.uint8)), np.ones((7, 7), np.uint8))
        assert np.array_equal(ours, ref > 0)
    # a thin gap (2 px) inside one object is closed too: one box, no hole in the mask
    img = np.full((60, 60, 3), GREY, np.uint8)
    img[10:50, 10:50] = red
    img[29:31, 10:50] = GREY
    d = seg.segment(img)
    assert len(d) == 1 and d.masks[0][20:40, 20:40].all()


def test_min_area_and_external_contours():
    red = bgr_of_hsv(3, 220, 200)
    img = np.full((120, 160, 3), GREY, np.uint8)
    img[10:20, 10:20] = red     # 10 x 10 -> 12 x 12 = 144 px after the morphology
    img[40:100, 40:100] = red   # a ring (10 px wall) ...
    img[50:90, 50:90] = GREY
    img[62:78, 62:78] = red     # ... with a square inside its hole
    rng = {"red": RANGES["red"]}
    d = segment_colors(img, rng)
    # outer regions only: the small square and the ring (the square in the hole is inside)
    assert boxes_of(d, "red") == [(9, 9, 21, 21), (39, 39, 101, 101)]
    assert sorted(int(m.sum()) for m in d.masks) == [144, 62 * 62 - 38 * 38]
    # the node asks for RETR_TREE: the hole and the inner square give it two more boxes
    m = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), np.array(rng["red"][0::2]),
                    np.array(rng["red"][1::2]))
    m = cv2.dilate(cv2.erode(m, np.ones((5, 5), np.uint8)), np.ones((7, 7), np.uint8))
    assert len(cv2.findContours(m, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)[0]) == 4
    assert boxes_of(segment_colors(img, rng, min_area=145), "red") == [(39, 39, 101, 101)]
    assert len(segment_colors(img, rng, min_area=10**6)) == 0
    assert segment_colors(img, rng, masks=False).masks is None
    # kernels can be changed or switched off (0)
    raw = segment_colors(img, rng, erode=0, dilate=0)
    assert boxes_of(raw, "red") == [(10, 10, 20, 20), (40, 40, 100, 100)]


def test_empty_and_bad_images():
    seg = ColorSegmenter(RANGES)
    d = seg.segment(np.full((30, 40, 3), GREY, np.uint8))
    assert len(d) == 0 and d.names == ("red", "green", "blue") and d.masks.shape == (0, 30, 40)
    with pytest.raises(ShapeError, match=r"image_bgr: expected an \(H, W, 3\) uint8"):
        seg.segment(np.zeros((30, 40), np.uint8))
    with pytest.raises(ShapeError, match="dtype float64"):
        seg.segment(np.zeros((30, 40, 3)))
    with pytest.raises(ColorConfigError, match="yellow: not a colour of this config"):
        seg.mask(np.zeros((30, 40, 3), np.uint8), "yellow")
    with pytest.raises(ColorConfigError, match="erode: expected a kernel size"):
        ColorSegmenter(RANGES, erode=-1)


# ------------------------------------------------------------------------------ config files


def test_config_round_trip(tmp_path):
    cfg = ColorConfig(RANGES, {"red": 17, "green": [11, 12, 13], "blue": 4})
    out = write_color_config(tmp_path / "color_ranges.yaml", cfg, tmp_path / "labels.yaml")
    assert out.read_text() == ("red: [0, 8, 120, 255, 80, 255]\n"
                               "red2: [172, 179, 120, 255, 80, 255]\n"
                               "green: [50, 70, 120, 255, 80, 255]\n"
                               "blue: [110, 130, 120, 255, 80, 255]\n")
    assert (tmp_path / "labels.yaml").read_text() == "red: 17\ngreen: [11, 12, 13]\nblue: 4\n"
    back = read_color_config(out, tmp_path / "labels.yaml")
    assert back == cfg and back.classes == ("red", "green", "blue")
    assert back.label_ids("green") == (11, 12, 13) and back.label_ids("red") == (17,)
    assert back.label_ids("orange") == ()
    assert list(back.ranges) == list(RANGES) and back.ranges["red2"] == tuple(RANGES["red2"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["color_ranges.yaml", "labels.yaml"]


def test_writing_into_an_existing_file_keeps_its_comments(tmp_path):
    path = tmp_path / "color_ranges.yaml"
    path.write_text("# tuned on the lake, 2024-06\n"
                    "orange: [10, 31, 125, 255, 60, 255]  # buoys\n"
                    "red: [0, 10, 175, 255, 70, 255]\n"
                    "red2: [170, 179, 175, 255, 70, 255]\n")
    cfg = read_color_config(path).with_range("red", [0, 12, 160, 255, 70, 255])
    write_color_config(path, cfg)
    assert path.read_text() == ("# tuned on the lake, 2024-06\n"
                                "orange: [10, 31, 125, 255, 60, 255]  # buoys\n"
                                "red: [0, 12, 160, 255, 70, 255]\n"
                                "red2: [170, 179, 175, 255, 70, 255]\n")
    write_color_config(path, cfg.with_range("green", [59, 82, 142, 255, 30, 255]))
    assert path.read_text().endswith("green: [59, 82, 142, 255, 30, 255]\n")
    assert read_color_config(path).classes == ("orange", "red", "green")


@pytest.mark.parametrize(("text", "message"), [
    ("red: [0, 10, 175, 255, 70]\n", "red: expected [h_min, h_max, s_min, s_max, v_min, v_max]"
     " (6 integers), got [0, 10, 175, 255, 70]"),
    ("green: [82, 59, 142, 255, 30, 255]\n", "green: h_min 82 > h_max 59 (cv2.inRange would "
     "select nothing); a hue range across 0 is split in two"),
    ("green: [59, 82, 142, 300, 30, 255]\n", "green: s_max 300 is outside 0..255"),
    ("green: [59, 82, 142.5, 255, 30, 255]\n", "green: expected [h_min"),
    ("green: 59\n", "green: expected [h_min"),
    ("red2: [170, 179, 175, 255, 70, 255]\n", "red2: without red"),
    ("- [0, 1]\n", "expected a mapping of colour names (colour ranges), got list"),
    ("red: [0, 10\n", ":2: not valid YAML"),
    ("", "no colour ranges in the file"),
])
def test_bad_ranges_files_name_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "ranges.yaml"
    path.write_text(text)
    with pytest.raises(ColorConfigError) as exc:
        read_color_config(path)
    assert str(exc.value).startswith(str(path)) and message in str(exc.value), str(exc.value)


def test_bad_label_files_and_missing_files(tmp_path):
    ranges = tmp_path / "ranges.yaml"
    ranges.write_text("red: [0, 10, 175, 255, 70, 255]\n")
    labels = tmp_path / "labels.yaml"
    labels.write_text("red: [17, -1]\n")
    with pytest.raises(ColorConfigError, match=rf"^{labels}: red: expected a label id"):
        read_color_config(ranges, labels)
    with pytest.raises(ColorConfigError, match=rf"^{tmp_path / 'nope.yaml'}: no such colour "
                       "ranges file"):
        read_color_config(tmp_path / "nope.yaml")
    with pytest.raises(ColorConfigError, match="cannot write"):
        write_color_config(tmp_path / "no_dir" / "ranges.yaml", RANGES)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.yaml", "ranges.yaml"]


# ------------------------------------------------------------------------------ generated frames

#: Objects with fewer visible pixels are not counted (neither missed nor found).
MIN_VISIBLE_PIXELS = 100


def derived_ranges() -> dict[str, list[int]]:
    """HSV ranges of the generator's object classes from its colour and shading model only.

    A pixel of an object is its class albedo (CLASS_COLORS, BGR) times a scalar: the
    reflectivity factor 0.55 + 0.6 r (r in (0, 1]) times the shading, ambient + diffuse *
    Lambert / fall-off, in [ambient, ambient + diffuse]. A scalar changes V only, so H and
    S are the albedo's (converted by OpenCV); the tolerances stand for the blur, the noise
    and JPEG at the edges: H +- 8, S down to 60 % of the albedo's, V down to 70 % of the
    darkest shading of the darkest reflectivity.
    """
    from workbench.sim import CLASS_COLORS
    from workbench.sim.camera import _AMBIENT

    out = {}
    for cls in ("box", "person"):
        a = np.asarray(CLASS_COLORS[cls])
        px = np.uint8(np.clip(np.rint(a * 255), 0, 255)).reshape(1, 1, 3)
        h, s, _ = (int(v) for v in cv2.cvtColor(px, cv2.COLOR_BGR2HSV)[0, 0])
        v_min = int(255 * a.max() * 0.55 * _AMBIENT * 0.7)
        out[cls] = [max(h - 8, 0), min(h + 8, 179), int(0.6 * s), 255, v_min, 255]
    return out


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> list[Path]:
    from workbench.sim import simulate

    root = tmp_path_factory.mktemp("color_sim")
    return [simulate(root / f"seed{seed}", frames=3, seed=seed, camera="plumb_bob",
                     rate_hz=2.0, progress=False) for seed in (3, 7)]


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area = lambda x: np.prod(x[:, 2:] - x[:, :2], axis=1)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None, :] - inter)


def truth_regions(frame: dict, instances: np.ndarray, cls: str) -> tuple[np.ndarray, np.ndarray]:
    """Visible 2D truth boxes of one class (continuous xyxy) and their visible pixel counts.

    Objects of one class whose visible pixels come within 3 px of each other are one
    region: the 5 x 5 erosion then 7 x 7 dilation closes gaps of up to 2 px, so colour
    alone cannot part them; the region's box is the union of their boxes.
    """
    objs = [b for b in frame["boxes_2d"] if b["class"] == cls and b["box"] is not None]
    masks = [(instances == b["track_id"]).astype(np.uint8) for b in objs]
    near = [cv2.dilate(m, np.ones((7, 7), np.uint8)) > 0 for m in masks]
    group = list(range(len(objs)))

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(objs)):
        for j in range(i + 1, len(objs)):
            if (near[i] & (masks[j] > 0)).any():
                group[root(i)] = root(j)
    members: dict[int, list[int]] = {}
    for i in range(len(objs)):
        members.setdefault(root(i), []).append(i)
    boxes, pixels = [], []
    for idx in members.values():
        b = np.array([objs[i]["box"] for i in idx], dtype=np.float64)  # inclusive pixels
        boxes.append([b[:, 0].min(), b[:, 1].min(), b[:, 2].max() + 1, b[:, 3].max() + 1])
        pixels.append(sum(objs[i]["n_pixels"] for i in idx))
    return np.array(boxes).reshape(-1, 4), np.array(pixels, dtype=np.int64)


def test_generated_frames_recall_and_precision(generated):
    seg = ColorSegmenter(derived_ranges())
    assert seg.names == ("box", "person")
    tp = fp = fn = n_frames = 0
    per_class = {c: 0 for c in seg.names}
    for rec in generated:
        gt = json.loads((rec / "ground_truth.json").read_text())
        for frame in gt["frames"]:
            image = cv2.imread(str(rec / "image" / Path(frame["image"]).name))
            inst = cv2.imread(str(rec / frame["instances"]), cv2.IMREAD_UNCHANGED)
            inst = inst.astype(np.int64) - 1  # track_id + 1, 0 for no object
            d = seg.segment(image)
            n_frames += 1
            for ci, cls in enumerate(seg.names):
                truth, pixels = truth_regions(frame, inst, cls)
                counted = pixels >= MIN_VISIBLE_PIXELS
                per_class[cls] += int(counted.sum())
                det = d.xyxy[d.class_ids == ci]
                iou = _iou(det, truth) if len(det) and len(truth) else np.zeros(
                    (len(det), len(truth)))
                rows, cols = linear_sum_assignment(-iou) if iou.size else ([], [])
                pairs = [(r, c) for r, c in zip(rows, cols, strict=True) if iou[r, c] >= 0.5]
                hit_t = {c for _, c in pairs}
                hit_d = {r for r, _ in pairs}
                tp += sum(counted[c] for _, c in pairs)
                fn += sum(1 for j in range(len(truth)) if counted[j] and j not in hit_t)
                for i in range(len(det)):
                    if i in hit_d:
                        continue
                    # a detection on an object too small to count is not a false positive
                    if len(truth) and (iou[i][~counted] > 0).any():
                        continue
                    fp += 1
    recall, precision = tp / (tp + fn), tp / (tp + fp)
    print(f"\ncolour segmentation on {n_frames} generated frames: {tp} found, {fn} "
          f"missed, {fp} false; recall {recall:.3f}, precision {precision:.3f}; objects "
          f"counted per class {per_class}")
    assert n_frames == sum(len(json.loads((r / "ground_truth.json").read_text())["frames"])
                           for r in generated)
    assert per_class["box"] >= 15 and per_class["person"] >= 6  # both classes are tested
    assert recall > 0.9 and precision > 0.9


def test_duplicate_colour_names_both_lines(tmp_path):
    ranges = tmp_path / "ranges.yaml"
    ranges.write_text("# ranges\nred: [0, 10, 175, 255, 70, 255]\ngreen: [40, 80, 100, 255, 50, "
                      "255]\nred: [170, 179, 175, 255, 70, 255]\n")
    with pytest.raises(ColorConfigError,
                       match=r"ranges\.yaml:4: duplicate key 'red' \(first at line 2\)"):
        read_color_config(ranges)
    ranges.write_text("red: [0, 10, 175, 255, 70, 255]\n")
    labels = tmp_path / "labels.yaml"
    labels.write_text("red: 1\nred: 2\n")
    with pytest.raises(ColorConfigError,
                       match=r"labels\.yaml:2: duplicate key 'red' \(first at line 1\)"):
        read_color_config(ranges, labels)
