"""``workbench demo``: the full LiDAR chain on the sample scenario, scored and exported."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io.atomic import atomic_write_bytes, atomic_write_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run the LiDAR chain on the sample scenario and score it",
        description="Generate the sample scenario when missing, run the deployed LiDAR chain "
        "on every frame with the sample rig's params, print a summary and write results.",
    )
    p.add_argument("--data", type=Path, default=None,
                   help="a recording with ground truth to score; generated there when missing "
                        "(default data/sample, the sample scenario)")
    p.add_argument("--params", type=Path, default=None,
                   help="params file in the deployed layout (default: the sample rig's)")
    p.add_argument("--namespace", default=None, help="robot namespace to read (default: first)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--iou", type=float, default=0.3, help="BEV IoU threshold of a match")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=run)


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(wd) for c, wd in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..evaluate import evaluate_chain
    from ..io.recording import Recording
    from ..params.rosyaml import ParamsFile
    from ..sample import ensure_sample, sample_params_path
    from ..viz import plot_bev

    progress = not args.no_progress
    if args.data is not None and (args.data / "pcl").is_dir():
        data = args.data  # an existing recording (with ground truth): scored as it is
    else:
        data = ensure_sample(args.data, progress=progress)
    params_path = args.params or sample_params_path()
    pf = ParamsFile.load(params_path)
    pre = pf.node_params("pcl_preprocessing_node", args.namespace)
    clu = pf.node_params("clustering_node", args.namespace)
    rec = Recording.open(data)

    frames, summary = evaluate_chain(rec, pre, clu, iou_threshold=args.iou, progress=progress)

    out: Path = args.out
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
    }
    atomic_write_json(out / "summary.json", summary_doc)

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
        f"mean IoU {summary['mean_iou']:.3f}  (BEV IoU >= {args.iou})"
    )
    print("median ms per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in summary["ms"].items()))
    print(f"wrote {out}/summary.json, bev.png, params.yaml, detections/ ({len(frames)} files)")
    return 0
