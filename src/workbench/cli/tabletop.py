"""``workbench tabletop``: recognise the objects of a tabletop cloud and answer a pick list.

    workbench tabletop --cloud FILE.pcd --model MODEL.skops [--pick-list F --dropbox F]
                       [--test-scene N] [--out OUT.yaml] [--set KEY=VALUE ...] [--json]
    workbench tabletop --train VIEWS --model MODEL.skops [--kernel linear|rbf] [--seed S]
                       [--capture table|random] [--set KEY=VALUE ...] [--json]

The first form runs the tabletop chain (:func:`workbench.recognize.segment_tabletop`), labels
every cluster with the model and prints each object's label, centroid (pick position) and
box; with a pick list and a dropbox file it answers the list (the seed's output YAML,
written atomically to ``--out``). The second form captures ``VIEWS`` generated views of each
of the seed's eight objects (:func:`workbench.sim.tabletop.capture_views`), cross-validates
a standard scaler + SVM and writes the model with skops (no pickle). ``--set`` overrides a
value of :class:`~workbench.recognize.TabletopParams` (``--set passthrough_z_max=1.5``);
the defaults are the seed's, for a cloud in the robot's world frame.
"""

from __future__ import annotations

import argparse
import json

from ..errors import DataMissingError, WorkbenchError
from .args import InPath, OutFile, count, seed

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tabletop`` sub-command."""
    p = subparsers.add_parser(
        "tabletop",
        help="recognise tabletop objects (colour + normal histograms, SVM) and answer a pick list",
        description="Segment a tabletop XYZRGB cloud, label every object with a trained SVM, "
        "give its pick pose and answer a pick list; or train the SVM on generated views.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--cloud", type=InPath, help="XYZRGB .pcd file (frame of the params: default world, z up)")
    src.add_argument("--train", type=count, metavar="VIEWS",
                     help="train on VIEWS generated views per object and write --model")
    p.add_argument("--model", required=True, type=InPath, help="model file (.skops): read, or written by "
                   "--train")
    p.add_argument("--pick-list", type=InPath, default=None, help="the seed's pick list YAML "
                   "(object_list: [{name, group}])")
    p.add_argument("--dropbox", type=InPath, default=None, help="the seed's dropbox YAML "
                   "(dropbox: [{name, group, position}])")
    p.add_argument("--test-scene", type=count, default=1, help="test_scene_num of the answer "
                   "(default 1)")
    p.add_argument("--out", type=OutFile, default=None, help="write the pick-list answer YAML here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a tabletop parameter (repeatable)")
    p.add_argument("--kernel", choices=["linear", "rbf"], default="linear",
                   help="--train: SVM kernel (default linear)")
    p.add_argument("--seed", type=seed, default=0, help="--train: seed of the views (default 0)")
    p.add_argument("--capture", choices=["table", "random"], default="table",
                   help="--train: views standing on the table at random places and yaws "
                   "(default), or floating at random 3D orientations (the seed's capture)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON document instead of a table")
    p.set_defaults(func=run)


def _params(items: list[str]):
    from ruamel.yaml import YAML

    from ..recognize import TabletopParams

    values = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise WorkbenchError(f"--set {item!r}: expected KEY=VALUE")
        values[key.strip()] = YAML(typ="safe", pure=True).load(text)
    return TabletopParams.from_dict(values)


def _train(args: argparse.Namespace, params) -> dict:
    from tqdm.auto import tqdm

    from ..io.atomic import check_output_file
    from ..recognize import feature_settings, save_model, train_classifier, training_features
    from ..sim.tabletop import OBJECT_NAMES, capture_views

    check_output_file(args.model, overwrite=args.overwrite, flag="--model")  # written here
    if args.train < 5:
        raise WorkbenchError(f"--train {args.train}: expected at least 5 views per object "
                             "(5-fold cross-validation)")
    views = {name: capture_views(name, args.train, seed=args.seed, mode=args.capture)
             for name in tqdm(OBJECT_NAMES, desc="views", disable=args.quiet, leave=False)}
    X, y = training_features(views, params, progress=not args.quiet)
    model, report = train_classifier(X, y, kernel=args.kernel, seed=args.seed,
                                     feature_settings=feature_settings(params))
    save_model(model, args.model)
    return {"model": str(args.model), "training": report.to_dict()}


def _recognise(args: argparse.Namespace, params) -> dict:
    from pathlib import Path

    from ..io.pcd import read_pcd
    from ..recognize import (
        answer_pick_list,
        load_model,
        read_dropbox,
        read_pick_list,
        recognize_objects,
        write_pick_answer,
    )

    if (args.pick_list is None) != (args.dropbox is None):
        raise WorkbenchError("--pick-list and --dropbox go together")
    if args.out and args.pick_list is None:
        raise WorkbenchError("--out writes the pick-list answer: give --pick-list and --dropbox")
    if not Path(args.cloud).is_file():
        raise DataMissingError(f"cloud file not found: {args.cloud}")
    model = load_model(args.model)
    items = read_pick_list(args.pick_list) if args.pick_list else None
    boxes = read_dropbox(args.dropbox) if args.dropbox else None
    if items is not None:  # refuse an unknown object before the work
        answer_pick_list([], items, boxes, known=model.classes)
    rec = recognize_objects(read_pcd(args.cloud), model, params)
    doc = {"cloud": str(args.cloud), "counts": rec.segmentation.counts,
           "plane": [float(v) for v in rec.segmentation.plane],
           "objects": [o.to_dict() for o in rec.objects]}
    if items is not None:
        answer = answer_pick_list(rec, items, boxes, test_scene_num=args.test_scene,
                                  known=model.classes)
        doc["pick_list"] = answer.to_dict() | {"missing": answer.missing}
        if args.out:
            write_pick_answer(args.out, answer)
            doc["out"] = str(args.out)
    return doc


def _table(doc: dict) -> str:
    if "training" in doc:
        t = doc["training"]
        return (f"trained {t['kernel']} SVM on {t['n_samples']} views of {len(t['classes'])} "
                f"objects: 5-fold accuracy {t['accuracy']:.3f}; model written to {doc['model']}")
    c = doc["counts"]
    lines = [f"{c['input']} points -> {c['passthrough_y']} after filters, table {c['table']}, "
             f"{len(doc['objects'])} objects", f"{'label':<14}{'score':>7}  centroid (m)"
             f"{'':>16}points"]
    for o in doc["objects"]:
        x, y, z = o["centroid"]
        lines.append(f"{o['label']:<14}{o['score']:>7.2f}  {x:>8.4f} {y:>8.4f} {z:>8.4f}"
                     f"{o['n_points']:>9}")
    if "pick_list" in doc:
        got = [e["object_name"] for e in doc["pick_list"]["object_list"]]
        lines.append(f"pick list: {len(got)} found ({', '.join(got) or 'none'})"
                     + (f", missing {', '.join(doc['pick_list']['missing'])}"
                        if doc["pick_list"]["missing"] else ""))
        if "out" in doc:
            lines.append(f"answer written to {doc['out']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Handler of ``workbench tabletop``; returns the exit code."""
    params = _params(args.set)
    doc = _train(args, params) if args.train is not None else _recognise(args, params)
    print(json.dumps(doc, indent=2) if args.json else _table(doc))
    return 0
