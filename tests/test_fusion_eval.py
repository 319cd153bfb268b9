"""Label transfer scored against the truth: hand-computed cases, a generated chain, KITTI."""

import numpy as np
import pytest

from workbench.errors import ShapeError, WorkbenchError
from workbench.fusion.evaluate import (
    FusionCase,
    best_tresh,
    cluster_truth,
    extrinsic_error_sweep,
    label_frame,
    rotate_extrinsic,
    score_labels,
    summarize_labels,
    sweep_tresh,
)
from workbench.types import Box3D, Detections2D


def test_cluster_truth_object_fragment_background():
    gt = [Box3D([5, 0, 0], [2, 1, 1], yaw=np.pi / 2, label="car"), Box3D([9, 3, 0], [1, 1, 2],
                                                                       label="person")]
    boxes = [Box3D([9, 3, 0], [1, 1, 2]),          # the person exactly: object
             Box3D([5, 0.9, 0], [0.3, 0.3, 0.3]),  # inside the car's rotated footprint (y 1 m)
             Box3D([5.8, 0, 0], [0.3, 0.3, 0.3]),  # 0.8 m along x: outside 0.5 + 0.25
             Box3D([5, 0, 0], [2, 1, 1], yaw=np.pi / 2)]  # the car: object
    truth, kind = cluster_truth(boxes, gt)
    assert truth.tolist() == [1, 0, -1, 0]
    assert kind.tolist() == ["object", "fragment", "background", "object"]
    t2, k2 = cluster_truth(boxes, gt, margin=0.35)  # 0.8 <= 0.5 + 0.35
    assert t2[2] == 0 and k2[2] == "fragment"
    assert cluster_truth([], gt)[0].shape == (0,)
    assert cluster_truth(boxes, [])[1].tolist() == ["background"] * 4


def test_score_labels_hand_computed():
    # clusters: 0 car object right, 1 car object unlabelled, 2 person object labelled car,
    # 3 fragment of 0 labelled car, 4 fragment labelled person (wrong), 5 background labelled,
    # 6 background unlabelled, 7 object of an invisible object unlabelled, 8 ignored object
    gt_classes = ["car", "car", "person", "car", "person"]
    labels = ["car", "Unknown", "car", "car", "person", "car", "Unknown", "Unknown", "person"]
    truth = [0, 1, 2, 0, 0, -1, -1, 3, 4]
    kind = ["object", "object", "object", "fragment", "fragment", "background", "background",
            "object", "object"]
    e = score_labels(labels, truth, kind, gt_classes, visible=[True, True, True, False, True],
                     ignore_gt=[False, False, False, False, True])
    assert e.status == ["tp", "fn", "fp", "fragment", "fp", "fp", "none", "none", "ignored"]
    assert (e.tp, e.fp, e.fn, e.fragments_correct, e.n_visible) == (1, 3, 2, 1, 3)
    s = summarize_labels([e])
    assert s["precision"] == pytest.approx(1 / 4) and s["recall"] == pytest.approx(1 / 3)
    assert s["f1"] == pytest.approx(2 * (1 / 4) * (1 / 3) / (1 / 4 + 1 / 3))
    assert s["end_to_end_recall"] == pytest.approx(1 / 3)
    assert s["confusion"]["rows"] == ["car", "person", "background"]
    assert s["confusion"]["cols"] == ["car", "person", "Unknown"]
    # car row: clusters 0, 1, 3, 4, 7 -> car 2 (0, 3), person 1 (4), Unknown 2 (1, 7)
    assert s["confusion"]["counts"] == [[2, 1, 2], [1, 0, 0], [1, 0, 1]]
    assert s["counts"] == {"car": 4, "person": 1} and s["labelled"] == 5
    assert sum(map(sum, s["confusion"]["counts"])) == 8  # every cluster but the ignored one


def test_label_map_and_empty_frames():
    e = score_labels(["car", "person"], [0, 1], ["object", "object"], ["Car", "Pedestrian"],
                     label_map={"car": "Car", "person": "Pedestrian"})
    assert (e.tp, e.fp, e.fn) == (2, 0, 0) and e.labels == ["Car", "Pedestrian"]
    s = summarize_labels([score_labels([], [], [], [])])
    assert s["precision"] == s["recall"] == s["f1"] == 0.0 and s["confusion"]["rows"] == []
    with pytest.raises(ShapeError, match="one per truth object"):
        score_labels(["car"], [0], ["object"], ["car"], visible=[True, False])
    with pytest.raises(ShapeError, match="equal lengths"):
        score_labels(["car"], [0, 1], ["object"], ["car"])


def test_label_frame_from_boxes():
    gt = [Box3D([5, 0, 0], [1, 1, 1], label="box"), Box3D([8, 2, 0], [1, 1, 1], label="person")]
    labelled = [Box3D([5, 0, 0], [1, 1, 1], label="box", score=0.9),
                Box3D([8, 2, 0], [1, 1, 1], label="box", score=0.8)]
    e = label_frame(labelled, gt)
    assert (e.tp, e.fp, e.fn) == (1, 1, 1) and e.truth_class == ["box", "person"]


def _scene():
    """Two boxes in front of a pinhole camera, detections where their projections land."""
    from workbench.camera import CameraModel
    from workbench.fusion import T_OPTICAL_BODY, project_boxes_deployed

    cam = CameraModel([500, 0, 320, 0, 500, 240, 0, 0, 1], [0] * 5, 640, 480)
    gt = [Box3D([10, 2, 0], [1, 1, 1.5], label="box"), Box3D([10, -2, 0], [0.6, 0.6, 1.8],
                                                             label="person")]
    proj = project_boxes_deployed(gt, cam, T_OPTICAL_BODY)
    dets = Detections2D(proj.xyxy + [[-4, 0, 4, 0], [2, 2, 2, 2]], [0.9, 0.8], [0, 1],
                        ("box", "person"))
    return cam, gt, dets


def _clusters(gt):
    from dataclasses import replace

    return [replace(g, label="Unknown", score=0.0) for g in gt]


def test_sweep_tresh_on_a_hand_built_frame():
    from workbench.detect import box_iou
    from workbench.fusion import T_OPTICAL_BODY

    cam, gt, dets = _scene()
    case = FusionCase(_clusters(gt), dets, gt, cam, T_OPTICAL_BODY)
    ious = np.diag(box_iou(case.proj.xyxy, dets.xyxy))  # IoU of each box with its detection
    sw = sweep_tresh([case], [0.0, float(ious.min()), float(ious.max()), 1.0])
    for m in ("deployed", "hungarian"):
        assert sw[m]["tp"] == [2, 2, 1, 0]  # IoU exactly tresh is accepted
        assert sw[m]["fn"] == [0, 0, 1, 2] and sw[m]["fp"] == [0, 0, 0, 0]
        assert best_tresh(sw[m]) == (0.0, 1.0)
    assert len(sweep_tresh([case])["deployed"]["tresh"]) == 91


def test_extrinsic_error_moves_projections_off_the_detections():
    from workbench.fusion import T_OPTICAL_BODY

    cam, gt, dets = _scene()
    case = FusionCase(_clusters(gt), dets, gt, cam, T_OPTICAL_BODY)
    # 5 deg of yaw moves a box at 10 m by 500 * tan(5 deg) = 44 px, more than its width
    out = extrinsic_error_sweep([case], [0.0, 5.0], 0.3)
    assert out["deployed"][0] == 1.0 and out["deployed"][1] == 0.0


def test_rotate_extrinsic_against_rodrigues():
    import cv2

    rng = np.random.default_rng(3)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rng.normal(size=3))[0]
    T[:3, 3] = rng.normal(size=3)
    for axis, vec in (("x", [1, 0, 0]), ("y", [0, 1, 0]), ("z", [0, 0, 1])):
        R = cv2.Rodrigues(np.deg2rad(3.0) * np.array(vec, float))[0]
        out = rotate_extrinsic(T, 3.0, axis)
        np.testing.assert_allclose(out[:3, :3], R @ T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(out[:3, 3], R @ T[:3, 3], atol=1e-12)
    with pytest.raises(WorkbenchError, match="axis"):
        rotate_extrinsic(T, 1.0, "yaw")


# --- the chain on a generated recording --------------------------------------------------


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    from workbench.io.recording import Recording
    from workbench.params.rosyaml import ParamsFile
    from workbench.pipeline import run_fusion_chain
    from workbench.sample import sample_params_path
    from workbench.sim import simulate

    path = simulate(tmp_path_factory.mktemp("fuse") / "rec", frames=6, seed=7, lidar="mid70",
                    camera="plumb_bob", progress=False)
    rec = Recording.open(path)
    pf = ParamsFile.load(sample_params_path())
    ff = run_fusion_chain(rec, pf.node_params("pcl_preprocessing_node"),
                          pf.node_params("clustering_node"))
    return rec, ff


def test_chain_on_a_generated_recording_reaches_the_f1_floor(generated):
    rec, ff = generated
    assert len(ff) == 6 and set(ff[0].detections) == {"simulated", "hsv"}
    assert all(f.detections["simulated"].source == "simulated" for f in ff)
    sw = sweep_tresh([f.case("simulated") for f in ff])
    print("\nlabel transfer, generated (seed 7, 6 frames), simulated detector:")
    for m, c in sw.items():
        t, f1 = best_tresh(c)
        k = c["tresh"].index(t)
        print(f"  {m:9s} best tresh {t:.2f}: F1 {f1:.3f} P {c['precision'][k]:.3f} "
              f"R {c['recall'][k]:.3f}; at 0.2: F1 {c['f1'][20]:.3f}")
        assert f1 > 0.9
    # recall counts only objects seen in the image: their number comes from boxes_2d
    visible = sum(1 for i in range(len(rec)) for b in rec.gt_entry(i)["boxes_2d"]
                  if b["box"] is not None)
    s = summarize_labels([f.scores("simulated") for f in ff])
    assert s["n_visible"] == visible
    assert s["tp"] + s["fn"] <= visible
    n_clusters = sum(len(f.boxes) for f in ff)
    assert sum(map(sum, s["confusion"]["counts"])) == n_clusters


def test_chain_labels_only_classes_of_the_scene(generated):
    rec, ff = generated
    classes = set(rec.meta["classes"])
    for f in ff:
        for name in ("simulated", "hsv"):
            assert {b.label for b in f.labelled[name]} <= classes | {"Unknown"}
            assert len(f.labelled[name]) == len(f.boxes) and f.skipped[name] is None


def test_a_rotated_extrinsic_lowers_f1(generated):
    _, ff = generated
    cases = [f.case("simulated") for f in ff]
    out = extrinsic_error_sweep(cases, [0.0, 5.0], 0.2)
    print(f"\nF1 at tresh 0.2, extrinsic yaw 0 / 5 deg: {out['deployed']}")
    assert out["deployed"][1] < out["deployed"][0] - 0.3


# --- KITTI ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def kitti_root():
    from workbench.io.shared import shared_path

    return shared_path("kitti/training")


def test_kitti_cars_and_pedestrians_get_their_class(shared_file):
    from workbench.detect import Detector, read_class_names
    from workbench.io.kitti import read_kitti_frame
    from workbench.pipeline import points_in_boxes, run_kitti_fusion

    model = shared_file("detectors/yolox_nano.onnx")
    names = read_class_names(shared_file("detectors/coco.names"))
    root = shared_file("kitti/training")
    for f in ("000000", "000001", "000002"):
        shared_file(f"kitti/training/velodyne/{f}.bin")
    # the objects to label, counted straight from the label files and the velodyne points
    n_target = 0
    for f in range(3):
        fr = read_kitti_frame(root, f)
        objs = [o for o in fr.objects if o.type in ("Car", "Pedestrian")]
        n_target += int((points_in_boxes(fr.cloud.points, [o.box3d for o in objs]) >= 50).sum())
    ff = run_kitti_fusion(root, [0, 1, 2], detector=Detector(model, names=names))
    name = next(iter(ff[0].detections))
    s = summarize_labels([f.scores(name) for f in ff])
    sw = sweep_tresh([f.case(name) for f in ff], label_map=ff[0].label_map)
    print(f"\nKITTI 000000-000002: {s['tp']} of {n_target} cars/pedestrians (>= 50 points) "
          f"labelled at tresh 0.2; FP {s['fp']}")
    for m, c in sw.items():
        ok = [t for t, tp in zip(c["tresh"], c["tp"], strict=True) if tp == n_target]
        print(f"  {m}: best tresh {best_tresh(c)}, all labelled for tresh "
              f"{min(ok):.2f}..{max(ok):.2f}")
    assert n_target >= 2
    assert s["tp"] == n_target and s["n_visible"] == n_target


def test_kitti_label_boxes_land_on_the_2d_labels(shared_file):
    from workbench.fusion import iou_matrix, project_boxes, project_boxes_deployed
    from workbench.io.kitti import read_kitti_frame

    root = shared_file("kitti/training")
    dep, cor = [], []
    for f in range(3):
        fr = read_kitti_frame(root, f)
        objs = [o for o in fr.objects if o.box3d is not None]
        b2 = np.array([o.box2d for o in objs])
        pd = project_boxes_deployed([o.box3d for o in objs], fr.camera, fr.T_cam_lidar)
        pc = project_boxes([o.box3d for o in objs], fr.camera, fr.T_cam_lidar, clip="clip")
        dep += np.diag(iou_matrix(pd.xyxy, b2)).tolist()
        cor += [iou_matrix(pc.xyxy[k:k + 1], b2[pc.box_index[k]][None])[0, 0]
                for k in range(len(pc))]
    print(f"\nKITTI label boxes on the 2D labels: mean IoU deployed {np.mean(dep):.3f}, "
          f"corrected {np.mean(cor):.3f} ({len(dep)} objects)")
    assert np.mean(cor) > 0.9 and np.mean(cor) > np.mean(dep)
