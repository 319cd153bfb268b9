"""Tracking sequences from the node graph: what the 3D trackers are scored on."""

from __future__ import annotations

import os

__all__ = ["cluster_sequence_3d"]


def cluster_sequence_3d(recording, params_file=None, *, min_points: int = 10
                        ) -> tuple:
    """The clustering node's boxes of every frame of a generated recording (the single-frame
    chain: sensor frame) with the truth, and each box's cluster point count (the confidence of
    :class:`~workbench.track.Tracker3D`'s two stages): ``(Sequence3D, counts per frame)``."""
    from ..sample import sample_params_path
    from ..track.runs import Sequence3D, truth_3d_frames
    from .graph import Graph

    g = Graph.from_params(params_file or sample_params_path(), chain="single_frame")
    run = g.run(recording, nodes=["cluster"])
    items = run.outputs[g.names["cluster"]].items
    truth = truth_3d_frames(run.source.recording, list(range(len(items))),
                            min_points=min_points)
    seq = Sequence3D([c.boxes for c in items], truth, os.path.basename(os.fspath(recording)))
    return seq, [[len(ix) for ix in c.clusters] for c in items]
