"""workbench.tune and ``workbench tune``: the search space from the schemas, the held-out split,
the same grid scores on every executor, Optuna studies that resume and share, the winner
scored on held-out frames, and bad input refused before any trial."""

import json
import subprocess
import sys

import pytest

from workbench.errors import ParamsError, WorkbenchError
from workbench.params.schema import ClusteringParams, specs
from workbench.sample import ensure_sample, sample_params_path
from workbench.session import Session
from workbench.tune import GraphSpec, space_for, split_frames, sweep, tune

SAMPLE = GraphSpec(params=str(sample_params_path()), data=str(ensure_sample()))


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    """A generated scenario with a seed the other tests do not use (11), 30 frames."""
    from workbench.sim import simulate

    return simulate(tmp_path_factory.mktemp("tune") / "rec", frames=30, seed=11, lidar="mid70",
                    camera="plumb_bob", write_map=True, map_furniture=False, progress=False)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "workbench", "tune", *map(str, args)],
                          capture_output=True, text=True, check=False, cwd=cwd)


# ------------------------------------------------------------------------------ the space
def test_space_follows_the_schema():
    by_name = {s.name: s for s in specs(ClusteringParams)}
    dims = {d.key: d for d in space_for(["clustering_node"],
                                        ["cluster_tolerance", "min_cluster_size", "OBB"])}
    tol, size, obb = dims["cluster_tolerance"], dims["min_cluster_size"], dims["OBB"]
    assert tol.kind == "float" and size.kind == "int" and obb.kind == "choice"
    assert obb.choices == (False, True)
    for d, spec in ((tol, by_name["cluster_tolerance"]), (size, by_name["min_cluster_size"])):
        if spec.min is not None:
            assert d.low >= spec.min
        if spec.max is not None:
            assert d.high <= spec.max
    narrowed = space_for(["clustering_node"], ["cluster_tolerance=0.1:0.6", "step=1|10|30"])
    assert (narrowed[0].low, narrowed[0].high) == (0.1, 0.6)
    assert narrowed[1].choices == (1, 10, 30)


@pytest.mark.parametrize("keys, message", [
    (["cluster_tolerence"], "did you mean 'cluster_tolerance'"),
    (["cluster_tolerance=-1:0.5"], "outside the schema's range"),
    (["cluster_tolerance=0.6:0.1"], "empty"),
    (["input_topic"], "cannot be searched"),
])
def test_space_refuses_what_the_schema_refuses(keys, message):
    with pytest.raises(ParamsError, match=message):
        space_for(["clustering_node"], keys)


def test_split_keeps_blocks_in_time():
    tune_, held = split_frames(range(20), 0.3)
    assert tune_ == list(range(14)) and held == list(range(14, 20))
    with pytest.raises(WorkbenchError, match="each needs 2"):
        split_frames(range(3), 0.3)


# ------------------------------------------------------------------------------ executors
def test_a_grid_scores_the_same_on_every_executor():
    from distributed import Client, LocalCluster

    grid = {"pcl_preprocessing_node.mapCrop": [True, False],
            "clustering_node.cluster_tolerance": [0.1, 0.3, 0.8]}
    frames = list(range(12))
    one = [s.score for s in sweep(SAMPLE, grid, frames, "f1", workers=1)]
    two = [s.score for s in sweep(SAMPLE, grid, frames, "f1", workers=2)]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=40) as cluster, \
            Client(cluster) as client:
        dask = [s.score for s in sweep(SAMPLE, grid, frames, "f1", executor=client)]
    assert len(one) == 6 and all(s is not None for s in one)
    assert one == two == dask
    assert len(set(one)) > 1  # the grid moves the score: the points were really run


def test_a_matcher_trial_reuses_the_clustering(tmp_path):
    from workbench.tune import evaluate, worker_graph

    spec = GraphSpec(params=str(sample_params_path()), data=str(ensure_sample()), seed=3)
    evaluate(spec, {}, range(10), "label_f1")
    graph = worker_graph(spec)[0]
    before = dict(graph.calls)
    evaluate(spec, {"detection_matcher_node": {"tresh": 0.07}}, range(10), "label_f1")
    ran = {k: graph.calls[k] - before.get(k, 0) for k in graph.calls}
    assert ran.get("matcher") == 1
    assert ran.get("cluster", 0) == 0 and ran.get("preprocess", 0) == 0


# ------------------------------------------------------------------------------ studies
def test_a_study_resumes_to_its_total_and_workers_add_up(tmp_path):
    import optuna

    storage = f"sqlite:///{tmp_path / 'tune.db'}"
    dims = space_for(["detection_matcher_node"])
    frames = list(range(20))
    first = tune(SAMPLE, dims, frames, "label_f1", trials=10, storage=storage, study_name="s")
    assert first.trials == 10
    again = tune(SAMPLE, dims, frames, "label_f1", trials=16, storage=storage, study_name="s")
    assert again.trials == 16
    assert len(optuna.load_study(study_name="s", storage=storage).trials) == 16
    both = tune(SAMPLE, dims, frames, "label_f1", trials=24, storage=storage, study_name="w",
                workers=2)
    study = optuna.load_study(study_name="w", storage=storage)
    assert both.trials >= 24 and len(study.trials) >= 24
    assert len({t.number for t in study.trials}) == len(study.trials)


def test_tuning_beats_the_sample_params_on_held_out_frames(scenario):
    """The sample's mapCrop leaves a few points of each object on a generated room (its
    costmap inflates the walls the objects stand by): the search finds better values, and
    the held-out frames confirm it."""
    spec = GraphSpec(params=str(sample_params_path()), data=str(scenario))
    dims = space_for(["pcl_preprocessing_node", "clustering_node"],
                     ["mapCrop", "voxel_grid_x_res", "cluster_tolerance", "min_cluster_size"])
    r = tune(spec, dims, range(30), "f1", trials=25, held_out=0.3)
    assert r.tuning_frames == list(range(21)) and r.held_out_frames == list(range(21, 30))
    assert r.improved and r.best["held_out"] > r.in_force["held_out"]
    assert r.trials == 25


def test_split_by_recording_scores_on_the_other_recording(tmp_path, scenario):
    """Tuned on every frame of one room, scored on another room (seed 12): the held-out
    scores are that room's, and the winner beats the sample params there too."""
    from workbench.pipeline import Graph
    from workbench.sim import simulate

    other = simulate(tmp_path / "other", frames=12, seed=12, lidar="mid70", camera="plumb_bob",
                     write_map=True, map_furniture=False, progress=False)
    session = Session.create(tmp_path / "s.yaml", params=sample_params_path(), dataset=scenario)
    p = _cli("--session", session.path, "--node", "pcl_preprocessing_node,clustering_node",
             "--keys", "mapCrop,cluster_tolerance", "--metric", "f1", "--trials", "12",
             "--held-out-data", other, "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["split"] == "recording" and out["held_out_data"] == str(other)
    assert out["frames"]["tuning"] == list(range(30))
    assert out["frames"]["held_out"] == list(range(12))
    graph = Graph.from_params(sample_params_path())
    node = graph.names["cluster"]
    in_force = graph.run(other, frames=range(12), nodes=[node]).metrics(only=[node])[node]
    assert out["in_force"]["held_out"] == pytest.approx(in_force["f1"])
    assert out["best"]["held_out"] > out["in_force"]["held_out"]
    rec = [h for n in Session.open(session.path).tuned
           for h in Session.open(session.path).history(n)]
    assert rec and "held-out recording other" in rec[0]["metric"]


@pytest.mark.parametrize("which, message", [
    ("same", "the held-out recording is the tuning one"),
    ("missing", "--held-out-data: "),
])
def test_a_bad_held_out_recording_is_one_line(tmp_path, which, message):
    held = ensure_sample() if which == "same" else tmp_path / "nowhere"
    p = _cli("--params", sample_params_path(), "--data", ensure_sample(), "--node",
             "clustering_node", "--keys", "cluster_tolerance", "--metric", "f1", "--trials", "2",
             "--held-out-data", held, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_no_winner_records_nothing(tmp_path):
    """min_cluster_size 10..10: the only value is the one in force, nothing to gain."""
    session = Session.create(tmp_path / "s.yaml", params=sample_params_path(),
                             dataset=ensure_sample())
    p = _cli("--session", session.path, "--node", "clustering_node",
             "--keys", "min_cluster_size=10|10", "--metric", "f1", "--trials", "3", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "nothing recorded" in p.stderr
    assert Session.open(session.path).tuned == {}


def test_the_cli_records_a_winner_in_the_session(tmp_path, scenario):
    session = Session.create(tmp_path / "s.yaml", params=sample_params_path(), dataset=scenario)
    p = _cli("--session", session.path, "--node", "pcl_preprocessing_node,clustering_node",
             "--keys", "mapCrop,cluster_tolerance", "--metric", "f1", "--trials", "12",
             "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert set(out) >= {"metric", "in_force", "best", "trials", "pareto", "ms_per_frame"}
    assert out["best"]["held_out"] > out["in_force"]["held_out"]
    back = Session.open(session.path)
    rec = [h for n in back.tuned for h in back.history(n)]
    assert rec and all(h["source"] == "workbench tune" for h in rec)
    assert rec[0]["after"] == pytest.approx(out["best"]["held_out"])
    assert rec[0]["frames"] == out["frames"]["held_out"]


def test_time_objective_gives_a_pareto_front():
    dims = space_for(["clustering_node"], ["cluster_tolerance=0.1:0.8"])
    r = tune(SAMPLE, dims, range(20), "f1", trials=8, time_objective=True)
    assert r.pareto and all(p["ms_per_frame"] > 0 for p in r.pareto)
    scores = [p["score"] for p in r.pareto]
    assert scores == sorted(scores, reverse=True)


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("args, message", [
    (["--keys", "cluster_tolerence"], "did you mean"),
    (["--keys", "cluster_tolerance=0:99"], "outside the schema's range"),
    (["--node", "no_such_node"], "no_such_node"),
    (["--storage", "sqlite:///no/such/folder/t.db"], "does not exist"),
    (["--dask", "tcp://127.0.0.1:9"], "no scheduler answers"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, message):
    base = {"--node": "clustering_node", "--keys": "cluster_tolerance"}
    extra = dict(zip(args[::2], args[1::2], strict=True))
    merged = {**base, **extra}
    flat = [x for kv in merged.items() for x in kv]
    p = _cli("--params", sample_params_path(), "--data", ensure_sample(), *flat,
             "--metric", "f1", "--trials", "2", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_metric_that_needs_truth_on_data_without_it(tmp_path):
    import numpy as np
    from rosbags.rosbag2 import StoragePlugin
    from test_bag import PC2, pointcloud2, write

    from workbench.io.recording import Recording

    rec = Recording.open(ensure_sample())
    msgs = []
    for k in range(4):
        pts = np.ascontiguousarray(rec.cloud(k).points, dtype="<f4")
        t = 100 * 10**9 + k * 100_000_000
        msgs.append(("/livox/lidar", PC2, t, pointcloud2(
            t, "lidar", [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)], pts.tobytes(),
            width=len(pts), point_step=12, row_step=12 * len(pts))))
    bag = write(tmp_path / "bag", StoragePlugin.MCAP, msgs)
    storage = tmp_path / "t.db"
    p = _cli("--params", sample_params_path(), "--bag", bag, "--node", "clustering_node",
             "--metric", "f1", "--trials", "2", "--storage", f"sqlite:///{storage}",
             "--held-out", "0.5")
    assert p.returncode == 2 and "ground truth" in p.stderr, p.stderr
    assert not storage.exists()
