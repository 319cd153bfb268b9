"""``workbench bench tabletop``: the tabletop recognition per scene beside Open3D's own calls.

On generated tabletop scenes (:func:`workbench.sim.tabletop.make_tabletop_scene`, pick lists
1, 2 and 3: 3, 5 and 8 objects, 640 x 480 organized XYZRGB clouds), each stage of the chain
is timed beside the Open3D call that does the same operation, both on the same input (the
previous stage's output of ours), run alternately ``repeat`` times after one untimed run:

=============  =====================================  ==========================================
stage          ours                                   Open3D
=============  =====================================  ==========================================
outliers       ``statistical_outlier_removal`` 25,    ``remove_statistical_outlier(25, 0.05)``
               0.05
voxel          ``voxel_grid`` 0.004 (+ rgb)           ``voxel_down_sample(0.004)`` (+ colours)
passthrough    ``passthrough`` z, then y              ``crop`` (axis-aligned box, z and y)
plane          ``segment_plane`` 0.01, 100 iter.      ``segment_plane(0.01, 3, 100)``
clusters       ``euclidean_clusters`` 0.01            ``cluster_dbscan(0.01, 1)`` (+ size filter)
normals        ``estimate_normals_many`` of every     ``estimate_normals`` (hybrid, 0.015 m, 30)
               cluster (hybrid, 0.015 m, 30)          and ``orient_normals_towards_camera_
                                                      location`` of every cluster
histograms     colour + normal histograms of every    (none)
               cluster (the features less normals)
classify       ``TabletopModel.predict``              (none)
=============  =====================================  ==========================================

``total`` is :func:`~workbench.recognize.recognize_objects` end to end (chain, features,
classifier, pick poses) beside the sum of the Open3D stages. The classifier is trained first
(untimed) on generated views.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from tqdm.auto import tqdm

from ._timing import _median_ms, _paired_median_ms

__all__ = ["format_tabletop_table", "run_tabletop_bench"]

STAGES = ("outliers", "voxel", "passthrough", "plane", "clusters", "normals", "histograms",
          "classify")


def _o3d_cloud(points: np.ndarray, rgb: np.ndarray | None = None):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    if rgb is not None:
        pc.colors = o3d.utility.Vector3dVector(rgb.astype(np.float64) / 255.0)
    return pc


def _scene_stages(scene, model, params, repeat: int, bar: tqdm) -> dict:
    import open3d as o3d

    from ..lidar import (
        euclidean_clusters,
        passthrough,
        segment_plane,
        statistical_outlier_removal,
        voxel_grid,
    )
    from ..recognize import (
        cloud_rgb,
        estimate_normals_many,
        extract_features_many,
        recognize_objects,
    )
    from ..recognize.features import _histogram_rows
    from ..types import Cloud

    p = params
    cloud = scene.cloud.finite()
    pts, rgb = cloud.points, cloud_rgb(cloud)
    pc = _o3d_cloud(pts, rgb)
    out: dict[str, dict] = {}

    def row(name, ours, ref, n_ours, n_ref):
        out[name] = {"ours_ms": ours, "open3d_ms": ref, "ratio": ours / ref if ref else None,
                     "points": n_ours, "open3d_points": n_ref}

    (t_a, keep), (t_b, o3d_keep) = _paired_median_ms(
        lambda: statistical_outlier_removal(pts, p.outlier_mean_k, p.outlier_std_mul),
        lambda: pc.remove_statistical_outlier(p.outlier_mean_k, p.outlier_std_mul)[1],
        repeat, bar)
    row("outliers", t_a, t_b, int(keep.sum()), len(o3d_keep))
    c = cloud.select(keep)
    pc_c = _o3d_cloud(c.points, cloud_rgb(c))
    (t_a, (vpts, vextra)), (t_b, vpc) = _paired_median_ms(
        lambda: voxel_grid(c.points, p.leaf_size, {"rgb": c.fields["rgb"]}),
        lambda: pc_c.voxel_down_sample(p.leaf_size), repeat, bar)
    row("voxel", t_a, t_b, len(vpts), len(vpc.points))
    vpc_ours = _o3d_cloud(vpts)
    lo = np.array([-1e9, p.passthrough_y_min, p.passthrough_z_min])
    hi = np.array([1e9, p.passthrough_y_max, p.passthrough_z_max])
    box = o3d.geometry.AxisAlignedBoundingBox(lo, hi)

    def ours_pass():
        return passthrough(vpts, "z", p.passthrough_z_min, p.passthrough_z_max) & \
            passthrough(vpts, "y", p.passthrough_y_min, p.passthrough_y_max)

    (t_a, pmask), (t_b, cropped) = _paired_median_ms(ours_pass, lambda: vpc_ours.crop(box),
                                                     repeat, bar)
    row("passthrough", t_a, t_b, int(pmask.sum()), len(cropped.points))
    tpts = vpts[pmask]
    tpc = _o3d_cloud(tpts)
    (t_a, (_, table)), (t_b, (_, o3d_table)) = _paired_median_ms(
        lambda: segment_plane(tpts, p.plane_distance, p.plane_max_iterations),
        lambda: tpc.segment_plane(p.plane_distance, 3, p.plane_max_iterations), repeat, bar)
    row("plane", t_a, t_b, int(table.sum()), len(o3d_table))
    objects = tpts[~table]
    opc = _o3d_cloud(objects)

    def o3d_clusters():
        labels = np.asarray(opc.cluster_dbscan(p.cluster_tolerance, 1))
        sizes = np.bincount(labels[labels >= 0]) if len(labels) else np.zeros(0, int)
        return np.flatnonzero((sizes >= p.cluster_min_size) & (sizes <= p.cluster_max_size))

    (t_a, clusters), (t_b, o3d_kept) = _paired_median_ms(
        lambda: euclidean_clusters(objects, p.cluster_tolerance, p.cluster_min_size,
                                   p.cluster_max_size), o3d_clusters, repeat, bar)
    row("clusters", t_a, t_b, len(clusters), len(o3d_kept))
    obj_rgb = vextra["rgb"][pmask][~table]
    clouds = [Cloud(objects[i], {"rgb": obj_rgb[i]}, viewpoint=cloud.viewpoint)
              for i in clusters]
    vp = cloud.viewpoint[:3]

    def o3d_normals():
        out = []
        for cl in clouds:
            q = _o3d_cloud(cl.points)
            q.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(p.normal_radius, 30))
            q.orient_normals_towards_camera_location(vp)
            out.append(np.asarray(q.normals).copy())
        return out

    (t_a, normals), (t_b, o3d_nrm) = _paired_median_ms(
        lambda: estimate_normals_many([cl.points for cl in clouds], p.normal_radius,
                                      viewpoint=vp), o3d_normals, repeat, bar)
    row("normals", t_a, t_b, sum(map(len, normals)), sum(map(len, o3d_nrm)))
    dots = np.concatenate([np.einsum("ij,ij->i", a, b) for a, b in zip(normals, o3d_nrm,
                                                                       strict=True)] or [[]])
    out["normals"]["open3d_agree"] = float(np.mean(dots > np.cos(np.radians(1.0))))

    t_hist, feats = _median_ms(
        lambda: _histogram_rows(clouds, normals, using_hsv=p.using_hsv, bins=p.bins), repeat, bar)
    row("histograms", t_hist, None, len(clouds), None)
    settings = {"using_hsv": p.using_hsv, "bins": p.bins, "normal_radius": p.normal_radius}
    if not np.array_equal(feats, extract_features_many(clouds, **settings)):
        raise RuntimeError("internal error: the timed features are not recognize_objects' own")
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        labels, _ = model.predict(feats)
        times.append((time.perf_counter() - t0) * 1e3)
        bar.update(1)
    row("classify", statistics.median(times), None, len(labels), None)
    totals = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = recognize_objects(scene.cloud, model, p)
        totals.append((time.perf_counter() - t0) * 1e3)
        bar.update(1)
    ref_sum = sum(v["open3d_ms"] for v in out.values() if v["open3d_ms"] is not None)
    out["total"] = {"ours_ms": statistics.median(totals), "open3d_ms": ref_sum,
                    "ratio": statistics.median(totals) / ref_sum, "points": len(rec.objects),
                    "open3d_points": None}
    return out


def run_tabletop_bench(repeat: int = 5, *, seed: int = 0, views: int = 10,
                       pick_lists: tuple[int, ...] = (1, 2, 3), progress: bool = True) -> dict:
    """Time the tabletop recognition on the three pick lists' scenes beside Open3D.

    Parameters
    ----------
    repeat : int
        Timed runs per stage (medians reported).
    seed : int
        Scene seed.
    views : int
        Generated views per object to train the classifier on (untimed).
    pick_lists : tuple of int
        The scenes: one per pick list.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``scenes``: one entry per pick list with ``stages`` (ours_ms, open3d_ms, ratio,
        points), ``n_objects`` and ``recognised``; ``repeat``, ``cv_accuracy``, ``notes``.
    """
    from ..recognize import (
        TabletopParams,
        feature_settings,
        recognize_objects,
        score_recognition,
        train_classifier,
        training_features,
    )
    from ..sim.tabletop import OBJECT_NAMES, capture_views, make_tabletop_scene

    p = TabletopParams()
    vs = {name: capture_views(name, views, seed=seed + 1000) for name in OBJECT_NAMES}
    X, y = training_features(vs, p)
    model, report = train_classifier(X, y, feature_settings=feature_settings(p))
    per_scene = 15 * repeat  # 6 paired stages (2 runs each), histograms, classify, total
    bar = tqdm(total=len(pick_lists) * per_scene, desc="bench tabletop", disable=not progress, leave=False)
    scenes = []
    for n in pick_lists:
        scene = make_tabletop_scene(seed, n)
        stages = _scene_stages(scene, model, p, repeat, bar)
        score = score_recognition(recognize_objects(scene.cloud, model, p), scene.truth.objects)
        scenes.append({"pick_list": n, "n_objects": len(scene.truth.objects),
                       "recognised": score["recognised"], "max_error_m": score["max_error"],
                       "stages": stages})
    bar.close()
    return {"repeat": repeat, "seed": seed, "views_per_object": views,
            "cv_accuracy": report.accuracy, "scenes": scenes,
            "notes": ["each stage of ours and of Open3D runs on the same input (ours' previous "
                      "output), alternately; normals: ours = estimate_normals_many of every "
                      "cluster, Open3D = estimate_normals + orient_normals_towards_camera_"
                      "location of every cluster (open3d_agree: share of normals within 1 deg "
                      "of Open3D's); histograms (the rest of the features) have no Open3D call",
                      "total: recognize_objects end to end (pick poses included) beside the "
                      "sum of the Open3D stages (no classifier)"]}


def format_tabletop_table(result: dict) -> str:
    """A text table of :func:`run_tabletop_bench`'s result."""
    head = f"{'scene':<7} {'stage':<12} {'ours ms':>9} {'Open3D ms':>10} {'ratio':>6} " \
           f"{'points':>8} {'Open3D':>8}"
    lines = [head, "-" * len(head)]
    for s in result["scenes"]:
        for name, r in s["stages"].items():
            ref = f"{r['open3d_ms']:10.2f}" if r["open3d_ms"] is not None else f"{'-':>10}"
            ratio = f"{r['ratio']:6.2f}" if r["ratio"] is not None else f"{'-':>6}"
            refn = f"{r['open3d_points']:8d}" if r["open3d_points"] is not None else f"{'-':>8}"
            lines.append(f"list {s['pick_list']:<2} {name:<12} {r['ours_ms']:9.2f} {ref} {ratio} "
                         f"{r['points']:8d} {refn}")
        err = s["max_error_m"]
        lines.append(f"list {s['pick_list']}: {s['recognised']}/{s['n_objects']} objects "
                     f"recognised, worst pick position error "
                     f"{err * 1000 if err is not None else float('nan'):.1f} mm")
    lines.append(f"medians of {result['repeat']} runs; classifier 5-fold accuracy "
                 f"{result['cv_accuracy']:.3f} on {result['views_per_object']} views per object")
    lines.extend(f"note: {n}" for n in result["notes"])
    return "\n".join(lines)
