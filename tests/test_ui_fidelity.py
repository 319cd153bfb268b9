"""FidelityPanel: the report's table, a node's frames labelled with their cause, the chosen
frame drawn and its difference explained (a robot bag whose matcher ran another tresh)."""

import pytest

from workbench.errors import WorkbenchError

#: The robot's matcher threshold: on the sample, 0.9 turns every match into "Unknown" (0.6
#: and below change no label there), so every matcher message differs.
ROBOT_TRESH = 0.9


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from workbench.fidelity import fidelity
    from workbench.pipeline import Graph
    from workbench.pipeline.publish import bag_messages, write_messages
    from workbench.sample import ensure_sample, sample_params_path

    g = Graph.from_params(sample_params_path())
    g.set_params("detection_matcher_node", tresh=ROBOT_TRESH)
    msgs = bag_messages(g.run(ensure_sample(progress=False)), inputs=True)
    clusters = [i for i, m in enumerate(msgs) if m[0].endswith("detections_clusters")]
    del msgs[clusters[2]]  # the recorder dropped one clusters message
    bag = write_messages(tmp_path_factory.mktemp("ui_fidelity") / "robot_bag", msgs,
                         storage="mcap")
    return fidelity(bag, sample_params_path())


@pytest.fixture
def panel(report):
    from workbench.ui.fidelity_panel import FidelityPanel

    return FidelityPanel(report)


def test_the_sample_matcher_differs_by_params(report):
    nr = report.nodes["detection_matcher_node"]
    assert nr.compared > 0 and nr.differ == nr.compared
    assert {d.cause for d in report.differences if d.node == nr.node} == {"params"}
    assert report.params_in_bag["detection_matcher_node"]["tresh"] == [0.2, ROBOT_TRESH]
    assert [d.cause for d in report.differences if d.node == "clustering_node"] == ["dropped"]


def test_summary_table_and_frame_labels(panel, report):
    html = panel.summary.value
    for row in report.table():
        assert row[0] in html
    assert "tresh" in html and "real time" in html
    # the first node with a difference is shown, at its worst frame
    assert panel.node == "clustering_node" and panel.difference.cause == "dropped"
    labels = [label for label, _ in panel.frame_widget.options]
    assert len(labels) == report.nodes["clustering_node"].compared
    assert sum("differs: dropped" in x for x in labels) == 1
    assert all(x.startswith("frame ") for x in labels)


def test_pick_a_differing_matcher_frame(panel, report):
    panel.select("detection_matcher_node")
    assert panel.node_widget.value == "detection_matcher_node"
    differing = [s for label, s in panel.frame_widget.options if "differs" in label]
    assert len(differing) == report.nodes["detection_matcher_node"].differ
    panel.view.value = b""
    panel.frame_widget.value = differing[-1]  # as a user picks it
    assert panel.stamp_ns == differing[-1] and panel.difference.stamp_ns == differing[-1]
    text = panel.explanation.value
    assert "params" in text and "tresh" in text
    assert "recorded in the bag" in text  # CAUSES["params"]
    assert panel.view.value[:4] == b"\x89PNG"  # the frame was drawn


def test_agreeing_frame_and_select_errors(panel):
    d = panel.select("tracker_2d_node")
    assert d is None and "agrees" in panel.explanation.value
    assert panel.view.value[:4] == b"\x89PNG"
    with pytest.raises(WorkbenchError, match="no node"):
        panel.select("no_such_node")
    with pytest.raises(WorkbenchError, match="no message stamped"):
        panel.select("tracker_2d_node", 5)
