"""Auto-tuning with Optuna on the node graph, scored on held-out frames.

:func:`tune` searches the space (:func:`~workbench.tune.space.space_for`) with TPE for one
metric, or with NSGA-II for the metric against the compute time per frame (the Pareto front).
The study lives in Optuna storage (``sqlite:///FILE``): a stopped study resumes where it
stopped, and several workers (processes, or Dask workers) share it, each adding trials until
the requested total is reached. The frames are split in time
(:func:`~workbench.tune.objective.split_frames`); the search sees only the tuning block, and
the winner and the values in force are both scored on the held-out block: when the winner does
not beat the values in force there, the result says so (``improved`` False) and nothing is kept.
Or the split is by recording: ``held_out_spec`` names another recording (another drive, another
room), the search sees every frame of the tuning recording and the final score is on the other.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import WorkbenchError
from ..io.atomic import OutputError
from .objective import GraphSpec, evaluate, metric_node, split_frames, worker_graph
from .space import Dim

__all__ = ["TuneResult", "check_storage", "tune"]


@dataclass
class TuneResult:
    """What a tuning run found (``to_dict`` is ``workbench tune --json``)."""

    metric: str
    node: str
    nodes: list[str]
    space: list[Dim]
    tuning_frames: list[int]
    held_out_frames: list[int]
    in_force: dict
    best: dict
    trials: int
    pareto: list[dict] = field(default_factory=list)
    ms_per_frame: dict = field(default_factory=dict)
    improved: bool = False
    study: Any = None
    history: list[float | None] = field(default_factory=list)
    #: The held-out recording when the split is by recording (None: a block in time).
    held_out_data: str | None = None

    def changed(self) -> dict[str, dict[str, Any]]:
        """``{node: {key: value}}`` of the winner that differ from the values in force."""
        return {n: {k: v for k, v in vals.items() if self.in_force["values"][n].get(k) != v}
                for n, vals in self.best["params"].items()}

    def to_dict(self) -> dict:
        return {"metric": self.metric, "node": self.node, "nodes": self.nodes,
                "space": [d.to_dict() for d in self.space],
                "frames": {"tuning": self.tuning_frames, "held_out": self.held_out_frames},
                "split": "time" if self.held_out_data is None else "recording",
                "held_out_data": self.held_out_data,
                "in_force": self.in_force, "best": self.best, "trials": self.trials,
                "pareto": self.pareto, "ms_per_frame": self.ms_per_frame,
                "improved": self.improved}


def check_storage(storage: str | None) -> str | None:
    """Refuse a storage Optuna could not write, before any work (one message)."""
    if storage is None:
        return None
    if not storage.startswith("sqlite:///"):
        return storage  # another database URL: Optuna says what is wrong with it
    path = Path(storage[len("sqlite:///"):])
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"--storage: {path} is a folder")
    if not folder.is_dir():
        raise OutputError(f"--storage: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OutputError(f"--storage: {path} is not writable")
    return storage


def _values(dims: Sequence[Dim], params: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for d in dims:
        out.setdefault(d.node, {})[d.key] = _on_grid(d, params[d.name])
    return out


def _on_grid(d: Dim, value: Any) -> Any:
    """A linear float as its grid writes it (0.1032, not Optuna's 0.10320000000000001)."""
    if d.kind != "float" or d.log or not isinstance(value, float) or d.step >= 1:
        return value
    return round(value, -math.floor(math.log10(d.step)))


def _objective(spec, dims, frames, metric, nodes, time_objective):
    import optuna

    def objective(trial):
        values = {}
        for d in dims:
            values.setdefault(d.node, {})[d.key] = d.suggest(trial)
        s = evaluate(spec, values, frames, metric, nodes)
        if s.score is None:
            raise optuna.TrialPruned("the schema refuses these values together")
        trial.set_user_attr("ms_per_frame", s.ms_per_frame)
        return (s.score, s.ms_per_frame) if time_objective else s.score

    return objective


def _worker(spec, dims, frames, metric, nodes, time_objective, storage, study_name, total,
            timeout, seed):
    """One worker of a shared study: trials until the study holds ``total`` finished ones."""
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=study_name, storage=storage,
                              sampler=_sampler(time_objective, seed))
    study.optimize(_objective(spec, dims, frames, metric, nodes, time_objective),
                   timeout=timeout, callbacks=[MaxTrialsCallback(
                       total, states=(TrialState.COMPLETE, TrialState.PRUNED))])
    return len(study.trials)


def _sampler(time_objective: bool, seed):
    import optuna

    if time_objective:
        return optuna.samplers.NSGAIISampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


def _finished(study) -> int:
    from optuna.trial import TrialState

    return sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in study.trials)


def _best_score(study) -> float | None:
    """The best metric among the finished trials (the first objective), or None."""
    from optuna.trial import TrialState

    scores = [t.values[0] for t in study.trials if t.state == TrialState.COMPLETE]
    return max(scores) if scores else None


def tune(spec: GraphSpec, dims: Sequence[Dim], frames: Sequence[int], metric: str, *,
         trials: int = 30, held_out: float = 0.3, storage: str | None = None,
         study_name: str | None = None, workers: int = 1, executor=None,
         time_objective: bool = False, timeout: float | None = None, seed: int | None = 0,
         progress: bool = False,
         callback: Callable[[int, int, float | None], None] | None = None,
         held_out_spec: GraphSpec | None = None,
         held_out_frames: Sequence[int] | None = None) -> TuneResult:
    """Search ``dims`` for the best ``metric`` on the tuning frames; score on the held-out ones.

    Parameters
    ----------
    spec : GraphSpec
    dims : sequence of Dim
        The search space (:func:`~workbench.tune.space.space_for`).
    frames : sequence of int
        All frames; split in time by ``held_out`` (with ``held_out_spec``: all of them tune).
    metric : str
        ``f1`` (clustering), ``label_f1`` (matcher), ``mota`` / ``idf1`` / ``hota`` (the
        tracker among the tuned nodes, else ``tracker_3d_node_matches``).
    trials : int
        The total of finished trials the study should hold (a resumed study adds only the
        missing ones).
    storage : str, optional
        Optuna storage URL (``sqlite:///tune.db``); needed for several workers.
    study_name : str, optional
        Default: the metric and the node names.
    workers : int
        Processes sharing the study (>1 needs ``storage``).
    executor : Executor or dask.distributed.Client, optional
        Where the workers run (default: a local process pool when ``workers`` > 1).
    time_objective : bool
        NSGA-II on (metric, ms per frame); the Pareto front is in the result.
    timeout : float, optional
        Seconds each worker searches at most.
    seed : int, optional
        Sampler seed (one worker: a repeatable search).
    progress : bool
        A tqdm progress bar.
    callback : callable, optional
        Called as ``callback(finished, trials, best)`` after each finished trial (with
        several workers: as the shared study grows), ``best`` the best metric so far on the
        tuning frames (None while no trial has a score); a notebook's progress bar.
    held_out_spec : GraphSpec, optional
        Split by recording: the same graph on another recording scores the winner and the
        values in force (``held_out`` is then not used).
    held_out_frames : sequence of int, optional
        The frames of ``held_out_spec`` to score (default: all of its frames).
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if trials < 1:
        raise WorkbenchError(f"--trials: {trials} is not a positive count")
    dims = list(dims)
    nodes = list(dict.fromkeys(d.node for d in dims))
    if held_out_spec is None:
        tuning, held = split_frames(frames, held_out)
        held_spec = spec
    else:
        tuning, held, held_spec = list(frames), _held_frames(held_out_spec, held_out_frames), \
            held_out_spec
        if len(tuning) < 2:
            raise WorkbenchError(f"the tuning recording gives {len(tuning)} frame(s); it "
                                 "needs 2 or more")
    graph, _, base = worker_graph(spec)
    node = metric_node(metric, graph.names, nodes)
    storage = check_storage(storage)
    if (workers > 1 or executor is not None) and storage is None:
        raise WorkbenchError("several workers share a study through --storage "
                             "(sqlite:///FILE)")
    # the values in force first: the metric is there, and the data has truth (fail early)
    force_vals = {n: {d.key: getattr(base[n], d.key) for d in dims if d.node == n}
                  for n in nodes}
    force_tune = evaluate(spec, {}, tuning, metric, nodes)
    name = study_name or f"{metric}-{'+'.join(nodes)}"
    directions = ["maximize", "minimize"] if time_objective else ["maximize"]
    study = optuna.create_study(study_name=name, storage=storage, load_if_exists=True,
                                directions=directions, sampler=_sampler(time_objective, seed))
    if not study.trials and all(_in_dim(d, force_vals[d.node][d.key]) for d in dims):
        # the values in force are the first trial (scored above, not run again): the search
        # starts from them, and a study whose draws are all worse still holds them
        params = {d.name: force_vals[d.node][d.key] for d in dims}
        value = (force_tune.score, force_tune.ms_per_frame) if time_objective else \
            force_tune.score
        if force_tune.score is not None:
            study.add_trial(optuna.trial.create_trial(
                params=params, distributions={d.name: _distribution(d) for d in dims},
                **({"values": list(value)} if time_objective else {"value": value}),
                user_attrs={"ms_per_frame": force_tune.ms_per_frame, "in_force": True}))
    from tqdm.auto import tqdm

    bar = tqdm(total=trials, initial=min(_finished(study), trials), desc=f"tune {metric}",
               disable=not progress, unit="trial")
    if callback is not None:  # the values in force (or a resumed study) count already
        callback(min(_finished(study), trials), trials, _best_score(study))
    args = (spec, dims, tuning, metric, nodes, time_objective)
    if workers <= 1 and executor is None:
        from optuna.study import MaxTrialsCallback
        from optuna.trial import TrialState

        def tick(study_, trial_):
            bar.n = min(_finished(study_), trials)
            bar.refresh()
            if callback is not None:
                callback(bar.n, trials, _best_score(study_))

        if _finished(study) < trials:
            study.optimize(_objective(*args), timeout=timeout, callbacks=[
                MaxTrialsCallback(trials, states=(TrialState.COMPLETE, TrialState.PRUNED)),
                tick])
    else:
        import time

        from .sweep import as_executor, process_pool

        own = executor is None
        ex = process_pool(workers) if own else as_executor(executor)
        n = workers if own else max(workers, 1)
        try:
            futures = [ex.submit(_worker, *args, storage, name, trials, timeout,
                                 None if seed is None else seed + k) for k in range(n)]
            while not all(f.done() for f in futures):
                time.sleep(0.5)
                shared = optuna.load_study(study_name=name, storage=storage)
                n_done = min(_finished(shared), trials)
                if n_done != bar.n and callback is not None:
                    callback(n_done, trials, _best_score(shared))
                bar.n = n_done
                bar.refresh()
            for f in futures:
                f.result()
        finally:
            if own:
                ex.shutdown()
        study = optuna.load_study(study_name=name, storage=storage)
    bar.close()
    result = _result(study, spec, held_spec, dims, nodes, node, metric, tuning, held,
                     force_vals, force_tune, time_objective)
    if held_out_spec is not None:
        result.held_out_data = held_out_spec.data or held_out_spec.bag or held_out_spec.kitti
    return result


def _held_frames(spec: GraphSpec, frames: Sequence[int] | None) -> list[int]:
    """The held-out recording's frames (all by default; at least 2)."""
    graph, (kind, data), _ = worker_graph(spec)
    if kind == "kitti":
        from ..pipeline.sources import open_source

        n = len(open_source(kitti=data))
    else:
        n = len(data)
    out = list(range(n)) if frames is None else list(frames)
    bad = [f for f in out if not 0 <= f < n]
    if bad:
        raise WorkbenchError(f"held-out frames: {bad[0]} is past the held-out recording's "
                             f"{n} frames")
    if len(out) < 2:
        raise WorkbenchError(f"the held-out recording gives {len(out)} frame(s); it needs 2 "
                             "or more")
    return out


def _distribution(d: Dim):
    from optuna.distributions import (
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    if d.kind == "choice":
        return CategoricalDistribution(list(d.choices))
    if d.kind == "int":
        return IntDistribution(int(d.low), int(d.high))
    return FloatDistribution(d.low, d.high, log=d.log)


def _in_dim(d: Dim, v) -> bool:
    if d.kind == "choice":
        return v in d.choices
    return d.low <= v <= d.high


def _result(study, spec, held_spec, dims, nodes, node, metric, tuning, held, force_vals,
            force_tune, time_objective) -> TuneResult:
    from optuna.trial import TrialState

    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    if not done:
        raise WorkbenchError("no trial finished: every value the search drew was refused by "
                             "the schema (narrow --keys)")
    if time_objective:
        front = sorted(study.best_trials, key=lambda t: -t.values[0])
        best_t = front[0]
        pareto = [{"params": _values(dims, t.params), "score": t.values[0],
                   "ms_per_frame": t.values[1]} for t in front]
    else:
        best_t, pareto = study.best_trial, []
    best_vals = _values(dims, best_t.params)
    force_held = evaluate(held_spec, {}, held, metric, nodes) if held else None
    best_held = evaluate(held_spec, best_vals, held, metric, nodes) if held else None
    best_tune = evaluate(spec, best_vals, tuning, metric, nodes)
    improved = held and best_held.score is not None and force_held.score is not None and \
        best_held.score > force_held.score
    history = [t.value if not time_objective else t.values[0] for t in sorted(
        done, key=lambda t: t.number)]
    return TuneResult(
        metric=metric, node=node, nodes=nodes, space=dims, tuning_frames=list(tuning),
        held_out_frames=list(held),
        in_force={"values": force_vals, "train": force_tune.score,
                  "held_out": None if force_held is None else force_held.score},
        best={"params": best_vals, "train": best_tune.score,
              "held_out": None if best_held is None else best_held.score,
              "trial": best_t.number},
        trials=len([t for t in study.trials if t.state in (TrialState.COMPLETE,
                                                           TrialState.PRUNED)]),
        pareto=pareto,
        ms_per_frame={"in_force": force_tune.ms_per_frame, "best": best_tune.ms_per_frame},
        improved=bool(improved), study=study, history=history)
