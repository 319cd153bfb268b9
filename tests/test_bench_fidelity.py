"""``workbench bench fidelity``: a real-time factor measured on the sample's own bag."""

import json

from workbench.cli import main


def test_bench_fidelity_once(capsys):
    assert main(["bench", "fidelity", "--repeat", "1", "--quiet", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["frames"] == 20 and r["bag_rate_hz"] == 10.0
    assert r["agrees"] is True
    assert r["real_time_factor"] == r["fidelity_fps"] / r["bag_rate_hz"]
    assert r["messages"]["clustering_node"] == 6
