"""``workbench sim``: write a simulated recording with ground truth."""

from __future__ import annotations

import argparse

import numpy as np

from ..io.recording import Recording
from ..sim import LIDARS, Room, SceneConfig, simulate


def register(subparsers) -> None:
    """Add the ``sim`` sub-command to ``subparsers``."""
    p = subparsers.add_parser(
        "sim",
        help="simulate a LiDAR recording of a room with crates and walking people",
        description=(
            "Simulate a room with static crates and walking people seen by a LiDAR and write "
            "it in the deployed writer node's layout (pcl/pclNNNNNN.pcd, pcl/timestamps.csv) "
            "with ground truth (ground_truth.json, gt/labelsNNNNNN.npy, scene.json)."
        ),
    )
    p.add_argument("--frames", type=int, default=20, help="number of frames (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of scene and noise (default 0)")
    p.add_argument(
        "--lidar", choices=sorted(LIDARS), default="mid70", help="sensor (default mid70)"
    )
    p.add_argument("--rate", type=float, default=10.0, help="frame rate in Hz (default 10)")
    p.add_argument("--boxes", type=int, default=SceneConfig.n_boxes, help="number of static crates")
    p.add_argument(
        "--persons", type=int, default=SceneConfig.n_persons, help="number of walking people"
    )
    p.add_argument(
        "--no-ceiling", action="store_true",
        help="open the room at the top (rays leaving over the walls give no point)",
    )
    p.add_argument("--out", required=True, help="output folder (created; must be empty)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``workbench sim`` and print a one-paragraph summary; return the exit code."""
    config = SceneConfig(
        room=Room(ceiling=not args.no_ceiling), n_boxes=args.boxes, n_persons=args.persons
    )
    out = simulate(
        args.out,
        frames=args.frames,
        seed=args.seed,
        lidar=args.lidar,
        rate_hz=args.rate,
        progress=not args.quiet,
        config=config,
        overwrite=args.overwrite,
    )
    print(summary(Recording.open(out)))
    return 0


def summary(rec: Recording) -> str:
    """One paragraph about a simulated recording: frames, points per frame, objects."""
    n = len(rec)
    pts = np.array([rec.gt_entry(i)["n_points"] for i in range(n)])
    boxes0 = rec.ground_truth(0)
    by_class: dict[str, int] = {}
    for b in boxes0:
        by_class[b.label] = by_class.get(b.label, 0) + 1
    visible = np.mean([len(rec.ground_truth(i, min_points=1)) for i in range(n)])
    classes = ", ".join(f"{v} {k}" for k, v in sorted(by_class.items()))
    return (
        f"Wrote {n} {rec.meta.get('lidar', '?')} frames at {rec.meta.get('rate_hz', '?')} Hz "
        f"(seed {rec.meta.get('seed', '?')}) to {rec.root}: {int(pts.min())}-{int(pts.max())} "
        f"points per frame (mean {pts.mean():.0f}); {len(boxes0)} objects ({classes}), "
        f"{visible:.1f} hit by at least one point per frame on average. Clouds in "
        f"{rec.root / 'pcl'}, boxes (sensor frame) in {rec.root / 'ground_truth.json'}, "
        f"per-point instance labels in {rec.root / 'gt'}."
    )
