"""``workbench calibrate``: the calibration group (one module per action).

    workbench calibrate intrinsics --images GLOB --board SPEC --square M ...
    workbench calibrate extrinsics ...
    workbench calibrate pairs RECORDING --board SPEC --square M --out pairs.csv

Each action lives in ``cli/calibrate_<name>.py`` with a ``register(subparsers)`` function,
listed in :data:`SUBCOMMANDS` in the order of ``--help``.
"""

from __future__ import annotations

import argparse
import importlib

__all__ = ["SUBCOMMANDS", "register"]

#: Actions of ``workbench calibrate``: module ``cli/calibrate_<name>.py`` each.
SUBCOMMANDS = ["intrinsics", "extrinsics", "pairs"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` group and its actions."""
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate a camera (intrinsics) or a LiDAR-camera pair (extrinsics)",
        description="Calibration from recorded views; every action prints its figures "
        "(--json for JSON) and writes the files the deployed nodes read.",
    )
    actions = p.add_subparsers(dest="calibrate_command", required=True, metavar="ACTION")
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__package__}.calibrate_{name}").register(actions)
