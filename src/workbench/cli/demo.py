"""``workbench demo``: the full LiDAR chain on the sample scenario, scored and exported.

When the recording has a camera (the sample scenario does), 2D detection runs on every
image beside the LiDAR chain: the colour segmentation with the sample classes' ranges
(real detections on the rendered images) and the simulated detector (the truth through a
noise model, labelled simulated), each scored against the true 2D boxes. Then the fusion:
the clusters projected as ``projection_node`` does (the recording's camera and true
extrinsic), matched to each detector's boxes as ``detection_matcher_node`` does (the params
file's ``tresh`` / ``only_match``) and the label transfer scored against the truth
(:mod:`workbench.fusion.evaluate`), with the best ``tresh`` of both matchers.

Then the tracking (:mod:`workbench.track.runs`): the clusters (``tracker_3d_node_clusters``'
params) and the clusters labelled by the simulated detector (``tracker_3d_node_matches``'
params) are tracked by the deployed 3D tracker and the improved one and scored against the
truth's track ids (objects hit by >= 10 points, centre distance 1 m); the simulated
detector's 2D boxes are tracked by SORT (its published settings) and DeepSORT
(``tracker_2d_node``'s params, motion only) and scored against the true 2D boxes' ids.
A params file without a tracker node uses that node's deployed defaults.

When the recording has poses (``poses.csv``; and a nav2 map for ``mapCrop``: the sample
does), the deployed chain runs too (:func:`workbench.pipeline.run_deployed_sequence`:
crop -> [floor] -> voxel -> map frame -> ``mapCrop`` -> ``enableAgg`` -> clustering of each
published aggregate), with the params file's ``pcl_preprocessing_node`` values and its
costmap node's (the deployed 15 m rolling window), scored per aggregate
(:func:`~workbench.pipeline.score_sequence`) beside the single-frame chain above;
with a rolling window also over the whole map, which shows what the window alone removes.
``summary.json`` ``"deployed_chain"``, ``deployed/aggregates.json``, ``bev_deployed.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io.atomic import OutputFolder, atomic_write_bytes, atomic_write_json
from .args import InPath, OutDir, iou, nonneg_int, seed


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run the LiDAR chain on the sample scenario and score it",
        description="Generate the sample scenario when missing, run the deployed LiDAR chain "
        "on every frame with the sample rig's params, print a summary and write results.",
    )
    p.add_argument("--data", type=InPath, default=None,
                   help="a recording with ground truth to score; generated there when missing "
                        "(default data/sample, the sample scenario)")
    p.add_argument("--params", type=InPath, default=None,
                   help="params file in the deployed layout (default: the sample rig's)")
    p.add_argument("--namespace", default=None, help="robot namespace to read (default: first)")
    p.add_argument("--out", type=OutDir, default=OutDir("out/demo"),
                   help="output folder (default out/demo): a new one, or the folder of an "
                        "earlier demo run, whose files are replaced exactly (its marker "
                        "lists them); any other folder is left untouched")
    p.add_argument("--iou", type=iou, default=0.3, help="BEV IoU threshold of a match, (0, 1]")
    p.add_argument("--iou-2d", type=iou, default=0.5,
                   help="image IoU threshold of a 2D match (camera detections)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the simulated 2D detector")
    p.add_argument("--tune-trials", type=nonneg_int, default=30,
                   help="trials of the closing auto-tune of clustering and the matcher "
                        "(0: no tuning; tuned_params.yaml is then the params file as it is)")
    p.add_argument("--tune-workers", type=nonneg_int, default=2,
                   help="processes sharing the auto-tune's study (default 2)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.add_argument("--lenient", action="store_true",
                   help="ignore unknown keys of the params file with a warning, as the deployed "
                        "nodes do (default: an unknown key is an error, as in params check)")
    p.set_defaults(func=run)


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(wd) for c, wd in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench demo``: everything is written into a staged folder that
    replaces ``--out`` only when the run is complete."""
    progress = not args.no_progress
    final: Path = args.out
    folder = OutputFolder(final, "demo", overwrite=args.overwrite, own_run=True)
    with folder:
        printed = _run(args, folder.staging, progress)
    _print_all(final, *printed)
    return 0


def _run(args: argparse.Namespace, out: Path, progress: bool):
    """Run and write everything into ``out`` (the staged folder); return what
    :func:`_print_all` prints."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.recording import Recording
    from ..params.rosyaml import ParamsFile
    from ..pipeline import evaluate_chain
    from ..sample import ensure_sample, sample_params_path
    from ..viz import plot_bev

    if args.data is not None and (args.data / "pcl").is_dir():
        data = args.data  # an existing recording (with ground truth): scored as it is
    else:
        data = ensure_sample(args.data, progress=progress)
    params_path = args.params or sample_params_path()
    pf = ParamsFile.load(params_path)
    pre = pf.node_params("pcl_preprocessing_node", args.namespace, lenient=args.lenient)
    clu = pf.node_params("clustering_node", args.namespace, lenient=args.lenient)
    rec = Recording.open(data)

    frames, summary = evaluate_chain(rec, pre, clu, iou_threshold=args.iou, progress=progress)
    deployed = _deployed_part(out, rec, pf, pre, clu, summary, args, progress)
    camera = _camera_part(rec, pf, args, progress)

    (out / "detections").mkdir(parents=True, exist_ok=True)
    for f in frames:
        atomic_write_json(out / "detections" / f"frame{f.index:06d}.json", {
            "frame": f.index,
            "stages": f.stages,
            "ms": f.ms,
            "boxes": [dict(b.to_dict(), status=s)
                      for b, s in zip(f.boxes, f.eval.pred_status(), strict=True)],
            "missed": [g.to_dict() for g, s in zip(f.gt, f.eval.gt_status(), strict=True)
                       if s == "fn"],
        })
    atomic_write_bytes(out / "params.yaml", pf.text.encode("utf-8"))

    shown = [frames[0], frames[len(frames) // 2], frames[-1]] if frames else []
    if shown:
        fig, axes = plt.subplots(1, len(shown), figsize=(6 * len(shown), 5), squeeze=False)
        for ax, f in zip(axes[0], shown, strict=True):
            cloud = rec.cloud(f.index)
            plot_bev(cloud.points, f.boxes, f.gt, f.eval.pred_status(), f.eval.gt_status(),
                     ax=ax, title=f"frame {f.index}: tp {f.eval.tp}, fp {f.eval.fp}, "
                     f"fn {f.eval.fn} (BEV IoU >= {args.iou})")
        fig.tight_layout()
        tmp = out / ".bev.png.tmp.png"
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
        tmp.replace(out / "bev.png")

    summary_doc = {
        "data": str(data),
        "params": str(params_path),
        "iou_threshold": args.iou,
        **summary,
        "deployed_chain": deployed,
    }
    ffs = None
    if camera is not None:
        summary_doc["camera"] = _write_camera(out, rec, camera, args)
        summary_doc["fusion"], ffs = _fusion_part(out, rec, pf, frames, camera, args)
    if rec.has_ground_truth:
        summary_doc["tracking"] = _tracking_part(out, rec, pf, frames, camera, ffs, args)
    if args.tune_trials and rec.has_ground_truth:
        if len(rec) < 7:  # a tuning block and a held-out block of 2 frames or more each
            summary_doc["tuned"] = {"skipped": f"{len(rec)} frames: the auto-tune needs 7 or "
                                               "more (a tuning and a held-out block)"}
        else:
            summary_doc["tuned"] = _tune_part(out, Path(data), Path(params_path), args,
                                              progress)
    atomic_write_json(out / "summary.json", summary_doc)
    return frames, summary, deployed, camera, summary_doc, args.iou


def _print_all(out: Path, frames, summary, deployed, camera, summary_doc, iou_threshold) -> None:
    """Print the tables and the files written into ``out``."""
    stage_names = list(summary["points"])
    rows = [["frame", *stage_names, "clusters", "tp", "fp", "fn",
             *[f"{k} ms" for k in summary["ms"]]]]
    for f in frames:
        rows.append([str(f.index), *[str(f.stages.get(k, "")) for k in stage_names],
                     str(len(f.boxes)), str(f.eval.tp), str(f.eval.fp), str(f.eval.fn),
                     *[f"{f.ms.get(k, 0.0):.1f}" for k in summary["ms"]]])
    print(_table(rows))
    print(
        f"\n{summary['frames']} frames  precision {summary['precision']:.3f}  "
        f"recall {summary['recall']:.3f}  F1 {summary['f1']:.3f}  "
        f"mean IoU {summary['mean_iou']:.3f}  (BEV IoU >= {iou_threshold})"
    )
    print("median ms per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in summary["ms"].items()))
    print(f"wrote {out}/summary.json, bev.png, params.yaml, detections/ ({len(frames)} files)")
    _print_deployed(deployed, out)
    if camera is not None:
        _print_camera(summary_doc["camera"], out)
        _print_fusion(summary_doc["fusion"], out)
    if "tracking" in summary_doc:
        _print_tracking(summary_doc["tracking"], out)
    if "tuned" in summary_doc:
        _print_tuned(summary_doc["tuned"], out)


# --- the closing auto-tune (workbench tune on the sample, exported as a params file) ------

#: What the demo tunes: (nodes, keys, metric). Clustering on the deployed graph includes
#: mapCrop, which decides what the clustering node receives.
_TUNED = (
    (("pcl_preprocessing_node", "clustering_node"),
     ("mapCrop", "cluster_tolerance", "min_cluster_size"),
     "f1"),
    (("detection_matcher_node",), ("tresh",), "label_f1"),
)


def _tune_part(out: Path, data: Path, params: Path, args, progress: bool) -> dict:
    """Auto-tune clustering, then the matcher (on the tuned clustering), each scored on the
    held-out last 30 % of the frames; the winners that beat the values in force there go into
    a session, exported as ``tuned_params.yaml`` with ``tuned.diff`` (only the tuned lines)."""
    import difflib

    from ..session import Session, export_session
    from ..tune import GraphSpec, space_for, tune, worker_graph

    session = Session.create(out / "session.yaml", params=params.resolve(),
                             dataset=data.resolve())
    storage = f"sqlite:///{(out / 'tune.db').resolve()}"
    doc: dict = {"trials": args.tune_trials, "workers": args.tune_workers, "steps": []}
    n = None
    for nodes, keys, metric in _TUNED:
        if metric == "label_f1" and not (data / "image").is_dir():
            doc["steps"].append({"metric": metric, "skipped": "no camera images"})
            continue
        spec = GraphSpec(session=str(session.path.resolve()), data=str(data.resolve()),
                         namespace=args.namespace, seed=args.seed, lenient=args.lenient)
        graph, rec, base = worker_graph(spec)
        n = len(rec[1]) if n is None else n
        dims = space_for(nodes, keys, in_force=base)
        r = tune(spec, dims, range(n), metric, trials=args.tune_trials, held_out=0.3,
                 storage=storage, study_name=metric, workers=args.tune_workers, seed=args.seed,
                 progress=progress)
        kept = {}
        if r.improved:
            for node, vals in r.changed().items():
                if vals:
                    session.record(node, vals, source="workbench demo (tune)",
                                   metric=f"{metric} ({r.node}, held-out)",
                                   before=r.in_force["held_out"], after=r.best["held_out"],
                                   frames=r.held_out_frames)
                    kept[node] = vals
        doc["steps"].append({"metric": metric, "node": r.node, "trials": r.trials,
                             "tuning_frames": [r.tuning_frames[0], r.tuning_frames[-1]],
                             "held_out_frames": [r.held_out_frames[0], r.held_out_frames[-1]],
                             "in_force": r.in_force, "best": r.best, "improved": r.improved,
                             "kept": kept})
    res = export_session(session, out=out / "tuned_params.yaml", overwrite=True)
    before = params.read_text(encoding="utf-8").splitlines(keepends=True)
    after = (out / "tuned_params.yaml").read_text(encoding="utf-8").splitlines(keepends=True)
    diff = "".join(difflib.unified_diff(before, after, str(params), "tuned_params.yaml", n=0))
    (out / "tuned.diff").write_text(diff, encoding="utf-8")
    doc["changes"] = [f"{p}: {a} -> {b}" for p, a, b in res.changes]
    return doc


def _print_tuned(doc: dict, out: Path) -> None:
    if "skipped" in doc:
        print(f"\nauto-tune skipped: {doc['skipped']}")
        return
    f = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    rows = [["tuned", "metric", "trials", "in force (held-out)", "tuned (held-out)", "kept"]]
    steps = [st for st in doc["steps"] if "skipped" not in st]
    for st in steps:
        rows.append([st["node"], st["metric"], str(st["trials"]), f(st["in_force"]["held_out"]),
                     f(st["best"]["held_out"]), "yes" if st["kept"] else "no (not better)"])
    print()
    print(_table(rows))
    for st in steps:
        print(f"{st['node']} {st['metric']}: tuned on frames {st['tuning_frames'][0]}-"
              f"{st['tuning_frames'][1]}, scored on the held-out {st['held_out_frames'][0]}-"
              f"{st['held_out_frames'][1]}; best {st['best']['params']}")
    for line in doc["changes"] or ["no value beat the params file: tuned_params.yaml is it"]:
        print(f"  {line}")
    print(f"wrote {out}/tuned_params.yaml, tuned.diff, session.yaml, tune.db")


# --- the deployed chain (map frame, mapCrop, enableAgg) ---------------------------------

#: Figures of a chain kept in ``summary.json`` ``"deployed_chain"``.
_SCORE_KEYS = ("tp", "fp", "fn", "precision", "recall", "f1", "mean_iou")
_SEQ_KEYS = ("aggregates", "frames", "dropped", "empty", "pending", "points",
             "points_removed_by_mapcrop", "median_aggregate_points")


def _deployed_part(out: Path, rec, pf, pre, clu, single: dict, args, progress: bool) -> dict:
    """Run and score the deployed chain over the recording (a ``{"skipped": why}`` document
    when the recording has no poses, no map for ``mapCrop``, or no ground truth)."""
    from ..io.maps import read_nav2_map
    from ..pipeline import deployed_costmap, run_deployed_sequence, score_sequence

    why = None
    poses = rec.poses
    if not rec.has_ground_truth:
        why = "the recording has no ground truth"
    elif poses is None:
        why = "the recording has no poses.csv (T_map_lidar per cloud)"
    elif pre.mapCrop and rec.map_path is None:
        why = "mapCrop is on and the recording has no map/map.yaml"
    if why is not None:
        return {"skipped": why}
    doc: dict = {
        "note": "pcl_preprocessing_node as deployed: crop, [floor], voxel grid, map frame "
                "(poses.csv), mapCrop (cost > mapTreshold or outside the costmap dropped), "
                "enableAgg (the cloud closing a window is dropped), then clustering_node on "
                "each published aggregate; each aggregate scored against the truth of its "
                "last cloud in the map frame (objects with >= 10 raw points in its clouds)",
        "params": {k: getattr(pre, k) for k in ("crop", "detectFloor", "downSample", "mapCrop",
                                                 "mapTreshold", "enableAgg", "agg_window",
                                                 "map_frame")},
        "poses": str(rec.root / (rec.meta.get("poses") or "poses.csv")),
        "map": str(rec.map_path) if pre.mapCrop else None,
        "single_frame": {k: single[k] for k in _SCORE_KEYS},
    }
    occ = read_nav2_map(rec.map_path) if pre.mapCrop else None
    variants = [("deployed", False)]
    if pre.mapCrop:
        costmap, notes = deployed_costmap(pf, pre, occ, args.namespace)
        doc["costmap"] = {"rolling_window": hasattr(costmap, "update"), "notes": notes}
        if hasattr(costmap, "update"):
            cp = costmap.params
            doc["costmap"].update(width=cp.width, height=cp.height,
                                  update_frequency=cp.update_frequency)
            variants.append(("whole_map", True))
    result = None
    for name, whole in variants:
        cm = (deployed_costmap(pf, pre, occ, args.namespace, whole_map=whole)[0]
              if pre.mapCrop else None)
        res = run_deployed_sequence(rec, pre, clu, poses=poses, costmap=cm, progress=progress)
        evals, s = score_sequence(rec, res, poses=poses, map_frame=pre.map_frame,
                                  iou_threshold=args.iou)
        doc[name] = {**{k: s[k] for k in _SCORE_KEYS + _SEQ_KEYS}, "notes": res.notes}
        if name == "deployed":
            result, result_evals = res, evals
    doc["whole_map_note"] = ("the same chain with the costmap over the whole map (no rolling "
                             "window): what the window alone removes" if len(variants) > 1
                             else None)
    (out / "deployed").mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "deployed" / "aggregates.json", result.to_json())
    _draw_deployed(out / "bev_deployed.png", rec, result, result_evals, poses, pre, args.iou)
    doc["files"] = ["deployed/aggregates.json", "bev_deployed.png"]
    return doc


def _draw_deployed(path: Path, rec, result, evals, poses, pre, iou: float) -> None:
    import matplotlib.pyplot as plt

    from ..fusion.frustum import transform_box
    from ..viz import plot_bev

    if not result.aggregates:
        return
    k = len(result.aggregates) // 2
    a, ev = result.aggregates[k], evals[k]
    last = a.frames[-1]
    T = poses.at(tuple(rec.timestamps[last]))
    gt = [transform_box(b, T, pre.map_frame) for b in rec.ground_truth(last)]
    fig, ax = plt.subplots(figsize=(7, 5))
    plot_bev(a.cloud.points, a.boxes, gt, ev.pred_status(), ev.gt_status(), ax=ax,
             title=f"aggregate {k} (frames {', '.join(map(str, a.frames))}), map frame: "
                   f"tp {ev.tp}, fp {ev.fp}, fn {ev.fn} (BEV IoU >= {iou})")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def _print_deployed(doc: dict, out: Path) -> None:
    if "skipped" in doc:
        print(f"\ndeployed chain skipped: {doc['skipped']}")
        return
    rows = [["chain", "clouds clustered", "tp", "fp", "fn", "precision", "recall", "F1",
             "mean IoU"]]
    named = [("single frame (sensor frame, no mapCrop, no enableAgg)", doc["single_frame"],
              "every frame")]
    for name, label in (("deployed", "deployed (map frame, mapCrop, enableAgg)"),
                        ("whole_map", "deployed, costmap over the whole map")):
        if doc.get(name):
            s = doc[name]
            named.append((label, s, f"{s['aggregates']} aggregates"))
    for label, s, n in named:
        rows.append([label, n, str(s["tp"]), str(s["fp"]), str(s["fn"]),
                     f"{s['precision']:.3f}", f"{s['recall']:.3f}", f"{s['f1']:.3f}",
                     f"{s['mean_iou']:.3f}"])
    print()
    print(_table(rows))
    d, p = doc["deployed"], doc["params"]
    cm = doc.get("costmap") or {}
    window = (f"rolling {cm['width']} x {cm['height']} m costmap window" if cm.get("rolling_window")
              else "costmap over the whole map")
    print(f"deployed chain: mapCrop {p['mapCrop']} (mapTreshold {p['mapTreshold']}, {window}), "
          f"enableAgg {p['enableAgg']} (agg_window {p['agg_window']:g} ns): "
          f"{d['frames']} clouds -> {d['aggregates']} aggregates, {d['dropped']} dropped "
          f"(closing a window), {d['pending']} never published; "
          f"{d['points_removed_by_mapcrop']} points removed by the map crop")
    print(f"wrote {out}/deployed/aggregates.json, bev_deployed.png")


# --- the camera part ------------------------------------------------------------------


def _camera_part(rec, pf, args, progress: bool):
    """Run the 2D detectors on the images (None when the recording has no camera truth)."""
    from ..detect import SimulatedDetector
    from ..pipeline import run_camera_chain, sample_color_config

    if rec.n_images == 0 or not rec.has_ground_truth or "boxes_2d" not in rec.gt_entry(0):
        return None
    try:
        v5 = pf.node_params("detectorv5_node", args.namespace, lenient=args.lenient)
        conf = float(v5.conf_thres)
    except Exception:  # a params file without the node: YOLOv5's default
        conf = 0.25
    frames = run_camera_chain(rec, color_config=sample_color_config(),
                              simulated=SimulatedDetector(seed=args.seed), progress=progress)
    return frames, {"hsv": 0.0, "simulated": conf}


#: What each 2D detector is, as the summary says it.
_DETECTOR_NOTES = {
    "hsv": "colour segmentation (all_seaing HSV ranges of the sample classes) on the images",
    "simulated": "SIMULATED detector: the true 2D boxes through a noise model, not an image "
                 "detector",
}


def _write_camera(out: Path, rec, camera, args) -> dict:
    from ..detect import to_detection_msgs
    from ..detect.simulated import DetectorNoise, write_simulated_mot
    from ..evaluate import evaluate_camera_chain
    from ..io.mot import MotTable, write_mot

    frames, conf = camera
    evals = evaluate_camera_chain(rec, frames, args.iou_2d, conf)
    doc = {}
    for name, ev in evals.items():
        folder = out / "detections_2d" / name
        folder.mkdir(parents=True, exist_ok=True)
        for f, fe in zip(frames, ev.frames, strict=True):
            d = f.detections[name]
            kept = d.select(d.scores > conf[name])
            st = rec.gt_entry(f.index).get("image_stamp") or {}
            stamp = st.get("sec", 0) + st.get("nanosec", 0) * 1e-9 if st else None
            msg = to_detection_msgs(kept, frame_id="camera", stamp=stamp)
            msg.update(source=d.source, frame=f.index, image=f.image,
                       status=fe.pred_status())
            atomic_write_json(folder / f"frame{f.index:06d}.json", msg)
        kept_all = [f.detections[name].select(f.detections[name].scores > conf[name])
                    for f in frames]
        if name == "simulated":
            mot = write_simulated_mot(out / "det_simulated.txt",
                                      [_kept_sim(f.simulated, conf[name]) for f in frames],
                                      DetectorNoise(), args.seed)
        else:
            mot = write_mot(out / f"det_{name}.txt", MotTable.from_detections(kept_all))
        doc[name] = {"source": frames[0].detections[name].source if frames else name,
                     "note": _DETECTOR_NOTES.get(name, ""), "mot": str(Path(mot).name),
                     **ev.to_dict()}
    _draw_camera(out / "camera.png", rec, frames, evals, conf, args.iou_2d)
    return doc


def _kept_sim(sim, conf: float):
    """A SimulatedFrame restricted to the detections with ``score > conf``."""
    from dataclasses import replace

    keep = sim.detections.scores > conf
    return replace(sim, detections=sim.detections.select(keep), track_ids=sim.track_ids[keep],
                   true_class_ids=sim.true_class_ids[keep])


def _draw_camera(path: Path, rec, frames, evals, conf, iou: float) -> None:
    import matplotlib.pyplot as plt

    from ..viz.detection import plot_detections

    if not frames:
        return
    f = frames[len(frames) // 2]
    k = frames.index(f)
    image = _read(rec.root / f.image)
    fig, axes = plt.subplots(1, len(evals), figsize=(6.4 * len(evals), 5), squeeze=False)
    for ax, (name, ev) in zip(axes[0], evals.items(), strict=True):
        d = f.detections[name]
        kept = d.select(d.scores > conf[name])
        s = ev.frames[k]
        title = (f"{'SIMULATED detector' if name == 'simulated' else name}, frame {f.index}: "
                 f"tp {s.tp}, fp {s.fp}, fn {s.fn} (IoU >= {iou})")
        plot_detections(image, kept, status=s.pred_status(), truth=_truth(rec, f.index),
                        truth_status=s.gt_status(), ax=ax, title=title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def _read(path: Path):
    from ..detect.onnx_runner import read_image

    return read_image(path)


def _truth(rec, i: int):
    from ..evaluate import truth_from_boxes_2d

    return truth_from_boxes_2d(rec.gt_entry(i).get("boxes_2d", []))[0]


def _print_camera(cam: dict, out: Path) -> None:
    rows = [["2D detector", "conf >", "detections", "tp", "fp", "fn", "precision", "recall",
             "F1", "AP"]]
    for name, s in cam.items():
        rows.append([name,
                     f"{s['conf']:.2f}", str(s["n_pred"]), str(s["tp"]), str(s["fp"]),
                     str(s["fn"]), f"{s['precision']:.3f}", f"{s['recall']:.3f}",
                     f"{s['f1']:.3f}", f"{s['ap']:.3f}"])
    print()
    print(_table(rows))
    iou = next(iter(cam.values()))["iou_threshold"] if cam else 0.5
    print(f"camera: 2D boxes scored at image IoU >= {iou} against the true visible boxes; "
          "'simulated' is the truth through a noise model, not a detector on the images")
    mots = ", ".join(s["mot"] for s in cam.values())
    print(f"wrote {out}/camera.png, {mots}, detections_2d/ ({', '.join(cam)})")


# --- the fusion part ------------------------------------------------------------------


def _fusion_part(out: Path, rec, pf, frames, camera, args) -> dict:
    """Clusters -> projection -> each detector's boxes -> matcher, scored; files and figure."""
    from ..fusion.evaluate import best_tresh, summarize_labels, sweep_tresh
    from ..params.schema import DetectionMatcherParams
    from ..pipeline import fuse, recording_camera

    cam_frames, conf = camera
    try:
        mp = pf.node_params("detection_matcher_node", args.namespace, lenient=args.lenient)
    except Exception:  # a params file without the node: the deployed defaults
        mp = DetectionMatcherParams()
    cam, T = recording_camera(rec)
    fused = []
    for f, cf in zip(frames, cam_frames, strict=True):
        dets = {n: d.select(d.scores > conf[n]) for n, d in cf.detections.items()}
        proj, labelled, matches, skipped, _ = fuse(f.boxes, cam, T, dets, matcher_params=mp)
        fused.append((f, cf, proj, dets, labelled, matches))
    from ..pipeline import FusionFrame

    ffs = []
    for f, cf, proj, dets, labelled, matches in fused:
        gt = rec.ground_truth(f.index)
        seen = {int(b["track_id"]) for b in rec.gt_entry(f.index).get("boxes_2d", [])
                if b.get("box") is not None}
        ffs.append(FusionFrame(f.index, f.boxes, proj, dets, labelled, matches,
                               dict.fromkeys(dets), cam, T, gt, [g.track_id in seen for g in gt],
                               None, cf.image))
    doc: dict = {"matcher": "deployed", "tresh": float(mp.tresh),
                 "only_match": bool(mp.only_match),
                 "note": "label transfer scored against the truth: a cluster matched to a "
                         "truth box (BEV IoU >= 0.3) is correct when its label is the truth "
                         "class; recall over the objects the LiDAR chain found and the camera "
                         "sees (workbench.fusion.evaluate)"}
    (out / "fused").mkdir(parents=True, exist_ok=True)
    evals = {n: [ff.scores(n) if not mp.only_match else None for ff in ffs]
             for n in (ffs[0].detections if ffs else {})}
    for k, ff in enumerate(ffs):
        atomic_write_json(out / "fused" / f"frame{ff.index:06d}.json", {
            "frame": ff.index, "image": ff.image,
            "projections": ff.proj.to_dicts(),
            "labelled": {n: [dict(b.to_dict(), **({"status": evals[n][k].status[i],
                                                   "truth": evals[n][k].truth_class[i]}
                                                  if evals[n][k] is not None else {}))
                             for i, b in enumerate(ff.labelled[n])]
                         for n in ff.labelled},
        })
    for name, ev in evals.items():
        s = summarize_labels([e for e in ev if e is not None])
        sw = sweep_tresh([ff.case(name) for ff in ffs])
        best = {}
        for m, c in sw.items():
            t, f1 = best_tresh(c)
            k = c["tresh"].index(t)
            best[m] = {"tresh": t, "f1": f1, "precision": c["precision"][k],
                       "recall": c["recall"][k]}
        doc[name] = {"source": ffs[0].detections[name].source if ffs else name,
                     **{k: s[k] for k in ("tp", "fp", "fn", "precision", "recall", "f1",
                                          "end_to_end_recall", "n_visible", "labelled",
                                          "counts", "confusion")},
                     "best": best}
    _draw_fusion(out, rec, ffs, evals, mp)
    return doc, ffs


def _draw_fusion(out: Path, rec, ffs, evals, mp) -> None:
    import matplotlib.pyplot as plt

    from ..viz.fusion import plot_fusion, plot_labelled_bev

    if not ffs:
        return
    k = len(ffs) // 2
    ff = ffs[k]
    image = _read(rec.root / ff.image)
    names = list(ff.detections)
    fig, axes = plt.subplots(1, len(names), figsize=(6.4 * len(names), 5), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        ev = evals[name][k]
        title = (f"{'SIMULATED detector' if name == 'simulated' else name}, frame {ff.index}, "
                 f"tresh {mp.tresh:g}" + (f": label tp {ev.tp} fp {ev.fp} fn {ev.fn}" if ev else "")
                 + "\nprojected clusters solid (green tp, orange fn, red fp, grey unlabelled), "
                 "detections dashed")
        plot_fusion(image, ff.proj, ff.detections[name], ff.matches[name],
                    labels=[b.label for b in ff.labelled[name]] if not mp.only_match else None,
                    status=ev.status if ev else None, ax=ax, title=title)
    fig.tight_layout()
    tmp = out / ".fusion.png.tmp.png"
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out / "fusion.png")

    fig, axes = plt.subplots(1, len(names), figsize=(6.4 * len(names), 5), squeeze=False)
    cloud = rec.cloud(ff.index)
    for ax, name in zip(axes[0], names, strict=True):
        ev = evals[name][k]
        plot_labelled_bev(cloud.points, ff.labelled[name], ff.gt,
                          status=ev.status if ev else None, ax=ax,
                          title=f"frame {ff.index}: clusters labelled by "
                                f"{'the SIMULATED detector' if name == 'simulated' else name}")
    fig.tight_layout()
    tmp = out / ".bev_labelled.png.tmp.png"
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out / "bev_labelled.png")


def _print_fusion(doc: dict, out: Path) -> None:
    rows = [["labels from", "labelled", "tp", "fp", "fn", "precision", "recall", "F1",
             "best tresh deployed", "best tresh hungarian", "per label"]]
    for name, s in doc.items():
        if not isinstance(s, dict) or "tp" not in s:
            continue
        b = s["best"]
        rows.append([name, str(s["labelled"]), str(s["tp"]), str(s["fp"]), str(s["fn"]),
                     f"{s['precision']:.3f}", f"{s['recall']:.3f}", f"{s['f1']:.3f}",
                     f"{b['deployed']['tresh']:.2f} (F1 {b['deployed']['f1']:.3f})",
                     f"{b['hungarian']['tresh']:.2f} (F1 {b['hungarian']['f1']:.3f})",
                     ", ".join(f"{k} {v}" for k, v in s["counts"].items())])
    print()
    print(_table(rows))
    print(f"fusion: clusters projected as projection_node does, matched as "
          f"detection_matcher_node does (tresh {doc['tresh']:g}); label transfer scored "
          "against the truth classes")
    print(f"wrote {out}/fusion.png, bev_labelled.png, fused/")


# --- the tracking part ----------------------------------------------------------------

#: Scores kept per tracker run in summary.json.
_TRACK_KEYS = ("mota", "motp", "idf1", "idp", "idr", "hota", "deta", "assa", "fp", "fn", "idsw",
               "frag", "mt", "pt", "ml", "gt", "matches", "tracks", "class_kept", "class_pairs")


def _node_params(pf, node: str, namespace, lenient: bool = False):
    """The node's params from the file, its deployed defaults when no namespace of the file has
    such a node (an entry with errors, or the node only in another namespace than the one read,
    raises: one line, exit 2)."""
    from ..params.schema import schema_for

    if not pf.namespaces_with(node):
        return schema_for(node)(), "defaults"
    return pf.node_params(node, namespace, lenient=lenient), "params file"


def _tracking_part(out: Path, rec, pf, frames, camera, ffs, args) -> dict:
    """3D tracks of the clusters (and of the labelled clusters), 2D tracks of the simulated
    detector, each scored against the truth's track ids; tracks.png."""
    import scipy.linalg  # noqa: F401  (loaded before the timed runs: DeepSORT's gate uses it)

    from ..track import runs

    keys = ("max_iou_distance", "max_age", "n_init", "metric", "matching_threshold", "budget")
    truth = runs.truth_3d_frames(rec, [f.index for f in frames], min_points=10)
    inputs = [("clusters", "tracker_3d_node_clusters", [f.boxes for f in frames],
               "clustering_node's boxes (label Unknown)")]
    if ffs is not None and "simulated" in ffs[0].labelled:
        inputs.append(("matches", "tracker_3d_node_matches",
                       [ff.labelled["simulated"] for ff in ffs],
                       "the clusters labelled by detection_matcher_node (simulated detector)"))
    doc: dict = {"note": "tracks scored against the truth's track ids (py-motmetrics' CLEAR MOT "
                         "and IDF1, TrackEval's HOTA); 3D: centre distance <= 1 m to the "
                         "objects hit by >= 10 LiDAR points; 2D: IoU >= 0.5 to the true visible "
                         "boxes", "3d": {}}
    outputs3d = {}
    for name, node, dets, what in inputs:
        params, src = _node_params(pf, node, args.namespace, args.lenient)
        seq = runs.Sequence3D(dets, truth, name)
        entry: dict = {"node": node, "params_from": src, "input": what,
                       "params": {k: getattr(params, k) for k in keys}}
        for kind in runs.KINDS_3D:
            trk = runs.tracker_3d(kind, params)
            outs, ms = runs.run_3d(trk, seq)
            s = runs.evaluate_3d(seq, outs, trk.labels, max_distance=1.0)
            if name == "clusters":  # unlabelled boxes: no class to keep
                s["class_kept"], s["class_pairs"] = None, 0
            entry[kind] = {**{k: s[k] for k in _TRACK_KEYS}, "ms": ms}
            outputs3d[(name, kind)] = outs
        doc["3d"][name] = entry
    doc["3d"]["tracker_note"] = ("deployed: tracker_3d_node (deep_sort core, AABB 3D IoU, no "
                                 "appearance; yaw lost, class 'Distance' from the first "
                                 "hypothesis); improved: Tracker3D (yaw filter, centre distance "
                                 "<= 1 m, class voted per track), the node's max_age and n_init")
    seq2d = outs2d = None
    if camera is not None:
        cam_frames, conf = camera
        params, src = _node_params(pf, "tracker_2d_node", args.namespace, args.lenient)
        seq2d = runs.sequence_from_recording(rec, cam_frames, "simulated", conf["simulated"])
        d2: dict = {"detector": "simulated", "conf": conf["simulated"], "iou_threshold": 0.5,
                    "node": "tracker_2d_node", "params_from": src,
                    "params": {k: getattr(params, k) for k in keys},
                    "note": "SORT with its published settings; DeepSORT with tracker_2d_node's "
                            "keys, motion only (the node's TensorFlow encoder is not run: every "
                            "appearance distance 0)"}
        outs2d = {}
        for kind in ("sort", "deepsort"):  # the deployed tracker beside SORT (07 adds the rest)
            trk = runs.tracker_2d(kind, params)
            outs, ms = runs.run_2d(trk, seq2d)
            s = runs.score_tracks_2d(seq2d, outs, 0.5)
            d2[kind] = {**{k: s[k] for k in _TRACK_KEYS}, "ms": ms}
            outs2d[kind] = outs
        d2["sort"]["settings"] = dict(runs.SORT_PUBLISHED)
        doc["2d"] = d2
    _draw_tracking(out / "tracks.png", rec, frames, truth, outputs3d, seq2d, outs2d)
    doc["figure"] = "tracks.png"
    return doc


def _draw_tracking(path: Path, rec, frames, truth, outputs3d, seq2d, outs2d) -> None:
    import matplotlib.pyplot as plt

    from ..viz.tracking import plot_tracks_bev, plot_tracks_image

    if not frames:
        return
    name = "matches" if ("matches", "improved") in outputs3d else "clusters"
    panels = [("bev", kind) for kind in ("deployed", "improved")]
    if outs2d:
        panels += [("image", kind) for kind in outs2d]
    cols = 2
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.6 * cols, 5.2 * rows), squeeze=False)
    k = len(frames) // 2
    for ax, (what, kind) in zip(axes.ravel(), panels, strict=False):
        if what == "bev":
            outs = outputs3d[(name, kind)]
            ids = {int(i) for o in outs for i in o[:, 7]}
            plot_tracks_bev(outs, truth, ax=ax,
                            title=f"{kind} 3D tracker on the {name}, {len(frames)} frames: "
                                  f"{len(ids)} track ids\n(colour = track id, dashed grey = "
                                  "truth trajectory, dashed box = coasting)")  # fmt: skip
        else:
            outs = outs2d[kind]
            img = _read(seq2d.images[k])
            ids = {int(i) for o in outs[:k + 1] for i in o[:, 4]}
            plot_tracks_image(img, outs, frame=k, names=seq2d.names,
                              truth_xyxy=seq2d.truth_xyxy[k], ax=ax,
                              title=f"{'SORT' if kind == 'sort' else 'DeepSORT'} on the SIMULATED "
                                    f"detector, frame {frames[k].index}: {len(ids)} ids so far "
                                    "(trails: last 10 frames, dotted white: truth)")  # fmt: skip
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def _fmt(v, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def _print_tracking(doc: dict, out: Path) -> None:
    rows = [["tracks of", "tracker", "node params", "MOTA", "IDF1", "HOTA", "IDSW", "FP", "FN",
             "GT", "ids", "class kept", "ms"]]
    for name, e in doc["3d"].items():
        if not isinstance(e, dict):
            continue
        for kind in ("deployed", "improved"):
            s = e[kind]
            rows.append([f"3D {name}", kind, f"{e['node']} ({e['params_from']})",
                         _fmt(s["mota"]), _fmt(s["idf1"]), _fmt(s["hota"]), str(s["idsw"]),
                         str(s["fp"]), str(s["fn"]), str(s["gt"]), str(s["tracks"]),
                         _fmt(s["class_kept"]), f"{s['ms']:.1f}"])
    if "2d" in doc:
        e = doc["2d"]
        for kind in ("sort", "deepsort"):
            s = e[kind]
            rows.append(["2D simulated", kind,
                         "published (1, 3, 0.3)" if kind == "sort"
                         else f"{e['node']} ({e['params_from']})",
                         _fmt(s["mota"]), _fmt(s["idf1"]), _fmt(s["hota"]), str(s["idsw"]),
                         str(s["fp"]), str(s["fn"]), str(s["gt"]), str(s["tracks"]),
                         _fmt(s["class_kept"]), f"{s['ms']:.1f}"])
    print()
    print(_table(rows))
    print("tracking: " + doc["note"] + "; " + doc["3d"]["tracker_note"])
    print(f"wrote {out}/{doc['figure']}")
