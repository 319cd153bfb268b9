"""``workbench bench fidelity``: how fast a bag replays through the fidelity report, against the
bag's own rate (a real-time factor) and against the graph alone on the same bag.

The bag is the sample's run written with its inputs (:func:`workbench.pipeline.publish.write_bag`);
each repeat is a whole :func:`workbench.fidelity.fidelity` call (opening and indexing the bag,
the graph, every node's isolated replay and the comparison), medians of the repeats.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from tqdm.auto import tqdm

__all__ = ["format_fidelity_table", "run_fidelity_bench"]


def run_fidelity_bench(repeat: int = 7, *, progress: bool = True) -> dict:
    """Median seconds of a fidelity replay of the sample's bag and of ``Graph.run`` on it."""
    from ..fidelity import fidelity
    from ..pipeline import Graph
    from ..pipeline.publish import write_bag
    from ..pipeline.sources import open_deployed_bag
    from ..sample import ensure_sample, sample_params_path

    params = sample_params_path()
    graph = Graph.from_params(params)
    run = graph.run(ensure_sample())
    with tempfile.TemporaryDirectory(prefix="wb-bench-fidelity-") as tmp:
        bag = write_bag(run, Path(tmp) / "sample_bag", inputs=True, storage="mcap")
        fid, graph_s, report = [], [], None
        for _ in tqdm(range(repeat), desc="bench fidelity", disable=not progress):
            t0 = time.perf_counter()
            report = fidelity(bag, params)
            fid.append(time.perf_counter() - t0)
            g = Graph.from_params(params, detector="hsv")
            t0 = time.perf_counter()
            b = open_deployed_bag(g, bag)
            g.run(bag=b)
            b.close()
            graph_s.append(time.perf_counter() - t0)
    frames = report.replay["frames"]
    rate = report.replay["bag_rate_hz"]
    med = statistics.median(fid)
    fps = frames / med
    return {"repeat": repeat, "frames": frames, "bag_rate_hz": rate,
            "fidelity_s": med, "fidelity_fps": fps,
            "real_time_factor": fps / rate if rate else None,
            "graph_s": statistics.median(graph_s),
            "agrees": report.agrees,
            "messages": {n: r.compared for n, r in report.nodes.items()}}


def format_fidelity_table(result: dict) -> str:
    r = result
    return "\n".join([
        f"fidelity replay of the sample's bag ({r['frames']} clouds at {r['bag_rate_hz']:.1f} "
        f"Hz, {sum(r['messages'].values())} deployed messages), medians of {r['repeat']} runs",
        f"fidelity (open, replay every node, compare)  {r['fidelity_s'] * 1e3:9.1f} ms  "
        f"{r['fidelity_fps']:7.1f} frames/s  {r['real_time_factor']:.1f}x real time",
        f"graph alone on the same bag (Graph.run)      {r['graph_s'] * 1e3:9.1f} ms",
        f"every node agrees: {'yes' if r['agrees'] else 'NO'}",
    ])
