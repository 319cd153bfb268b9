"""The approximate-time synchronisation of ``detection_matcher_node``, on recorded timestamps.

The node feeds its three topics (projections, 2D detections, 3D clusters) through
message_filters' ``ApproximateTimeSynchronizer`` with ``queue_size`` and a slop of
``time_toll`` seconds (SEMANTICS.md). :func:`synchronise` replays recorded stamps through
the algorithm of message_filters' Python ``ApproximateTimeSynchronizer.add`` (ROS 2), step
for step:

1. A message arrives on topic ``i``: it is stored in that topic's queue keyed by its stamp
   (a second message with the same stamp on the same topic replaces the first); while the
   queue holds more than ``queue_size`` messages the oldest stamp is dropped.
2. For every *other* topic, the queued stamps within ``slop`` of the new stamp
   (``|s - stamp| <= slop``) are candidates, sorted by that distance; when a topic has no
   candidate nothing is emitted.
3. The combinations of candidates are tried in ``itertools.product`` order (nearest first
   per topic); the first whose stamps, with the new one, span strictly less than ``slop``
   (``max - min < slop``) is emitted, and its messages are removed from their queues. At
   most one set is emitted per arrival.

So each message is used at most once, a set's stamps lie within the slop, and messages
that never find partners stay queued until the queue overflows (reported as dropped) or
the recording ends (reported as left). Stamps are compared in integer nanoseconds as ROS
does (``round(seconds * 1e9)``).

Where this differs from ROS: the C++ ``message_filters::sync_policies::ApproximateTime``
(what a C++ node gets) does not use a slop in the same way: it waits until every topic has
a message newer than a candidate set and emits the set of smallest spread around a pivot
(optionally bounded by ``setMaxIntervalDuration``), so with a fast topic and ambiguous
stamps it may pick other messages than the first-fit search here, and it emits a set only
after a later message has arrived. The replay here takes every message as delivered, in
the order of the arrival times (the stamps, unless given), never lost in transport, and
ignores the callback's processing time.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ShapeError, WorkbenchError

__all__ = ["MATCHER_STREAMS", "SyncResult", "synchronise"]

#: The node's three inputs, in the order of its synchroniser (Project2D, Detect2D, Detect3D).
MATCHER_STREAMS = ("projections", "detections", "clusters")


@dataclass(frozen=True, eq=False)
class SyncResult:
    """What the synchroniser emitted and what it never used.

    Parameters
    ----------
    sets : (K, S) int64 ndarray
        Per emitted set, the index of its message in each stream, in emission order.
    emitted_at : (K,) float64 ndarray
        Arrival time (s) of the message that completed each set.
    names : tuple of str
        Stream names.
    dropped : list of (M,) int64 ndarray
        Per stream, messages dropped from a full queue (oldest first).
    replaced : list of (M,) int64 ndarray
        Per stream, messages replaced by a later one with the same stamp.
    left : list of (M,) int64 ndarray
        Per stream, messages still queued at the end of the recording.
    counts : tuple of int
        Messages per stream.
    slop, queue_size : float, int
        The settings used.
    """

    sets: np.ndarray
    emitted_at: np.ndarray
    names: tuple[str, ...]
    dropped: list[np.ndarray] = field(default_factory=list)
    replaced: list[np.ndarray] = field(default_factory=list)
    left: list[np.ndarray] = field(default_factory=list)
    counts: tuple[int, ...] = ()
    slop: float = 0.0
    queue_size: int = 0

    def __len__(self) -> int:
        return len(self.sets)

    def unused(self, stream: int | str) -> np.ndarray:
        """Sorted indices of the messages of one stream that are in no emitted set."""
        i = self.names.index(stream) if isinstance(stream, str) else int(stream)
        used = np.zeros(self.counts[i], bool)
        used[self.sets[:, i]] = True
        return np.flatnonzero(~used)

    def skipped(self) -> dict[str, list[int]]:
        """Stream name -> indices of its messages (frames) the node never processes."""
        return {n: self.unused(i).tolist() for i, n in enumerate(self.names)}

    def report(self) -> list[str]:
        """One line per stream: used, dropped from the queue, replaced, left at the end."""
        lines = [f"{len(self)} sets emitted (slop {self.slop:g} s, queue_size {self.queue_size})"]
        for i, n in enumerate(self.names):
            un = self.unused(i)
            lines.append(
                f"{n}: {self.counts[i] - len(un)} of {self.counts[i]} used; skipped {len(un)}"
                f" ({len(self.dropped[i])} dropped from the full queue, {len(self.replaced[i])}"
                f" replaced by an equal stamp, {len(self.left[i])} never matched)"
                + (f": {un[:20].tolist()}{' ...' if len(un) > 20 else ''}" if len(un) else ""))
        return lines

    def to_dict(self) -> dict:
        """JSON-ready summary: sets, per-stream skipped indices, settings."""
        return {"names": list(self.names), "sets": self.sets.tolist(),
                "emitted_at": [float(t) for t in self.emitted_at],
                "skipped": self.skipped(), "slop": self.slop, "queue_size": self.queue_size,
                "counts": list(self.counts)}


def _ns(values: object, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise ShapeError(f"{name}: expected a 1D array of stamps in seconds, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise WorkbenchError(f"{name}[{bad}]: expected a finite stamp, got {arr[bad]!r}")
    return np.round(arr * 1e9).astype(np.int64)


def synchronise(
    stamps: Sequence[Sequence[float]], *, slop: float | None = None,
    queue_size: int | None = None, params: object | None = None,
    arrivals: Sequence[Sequence[float]] | None = None,
    names: Sequence[str] | None = None,
) -> SyncResult:
    """Replay recorded stamps through message_filters' approximate-time synchroniser.

    Parameters
    ----------
    stamps : sequence of S sequences of float
        Header stamps (seconds) of each stream's messages, in their publishing order
        (for the matcher: projections, detections, clusters; :data:`MATCHER_STREAMS`).
    slop : float, optional
        Seconds (> 0); default ``params.time_toll`` (deployed 0.3).
    queue_size : int, optional
        Messages per topic (>= 1); default ``params.queue_size`` (deployed 100).
    params : DetectionMatcherParams, optional
        Source of ``time_toll`` and ``queue_size``.
    arrivals : sequence of S sequences of float, optional
        When each message reaches the node (s); default its stamp. Messages are
        processed in arrival order (ties: stream order, then index).
    names : sequence of str, optional
        Stream names (default :data:`MATCHER_STREAMS` for three streams, else
        ``stream0``...).

    Returns
    -------
    SyncResult

    Examples
    --------
    >>> r = synchronise([[0.0, 0.1, 0.2], [0.02, 0.21], [0.0, 0.1, 0.2]], slop=0.05,
    ...                 queue_size=10)
    >>> r.sets.tolist(), r.skipped()
    ([[0, 0, 0], [2, 1, 2]], {'projections': [1], 'detections': [], 'clusters': [1]})
    """
    if params is not None:
        from ..params.schema import DetectionMatcherParams

        if not isinstance(params, DetectionMatcherParams):
            raise WorkbenchError(f"params: expected DetectionMatcherParams, got "
                                 f"{type(params).__name__}")
        slop = params.time_toll if slop is None else slop
        queue_size = params.queue_size if queue_size is None else queue_size
    slop = 0.3 if slop is None else slop
    queue_size = 100 if queue_size is None else queue_size
    try:
        slop = float(slop)
    except (TypeError, ValueError):
        raise WorkbenchError(f"slop: expected seconds > 0, got {slop!r}") from None
    if not (np.isfinite(slop) and slop > 0):
        raise WorkbenchError(f"slop: expected seconds > 0, got {slop!r}")
    if isinstance(queue_size, bool) or not isinstance(queue_size, int | np.integer) or \
            queue_size < 1:
        raise WorkbenchError(f"queue_size: expected an integer >= 1, got {queue_size!r}")
    queue_size = int(queue_size)
    streams = [_ns(s, f"stamps[{i}]") for i, s in enumerate(stamps)]
    S = len(streams)
    if S < 2:
        raise WorkbenchError(f"stamps: expected at least 2 streams, got {S}")
    if names is None:
        names = MATCHER_STREAMS if S == 3 else tuple(f"stream{i}" for i in range(S))
    names = tuple(str(n) for n in names)
    if len(names) != S:
        raise ShapeError(f"names: expected {S} names, got {len(names)}")
    if arrivals is None:
        arr = [s.astype(np.float64) / 1e9 for s in streams]
    else:
        if len(arrivals) != S:
            raise ShapeError(f"arrivals: expected {S} streams, got {len(arrivals)}")
        arr = [np.asarray(a, dtype=np.float64).reshape(-1) for a in arrivals]
        for i, (a, s) in enumerate(zip(arr, streams, strict=True)):
            if len(a) != len(s):
                raise ShapeError(f"arrivals[{i}]: expected {len(s)} times, got {len(a)}")
            if not np.isfinite(a).all():
                raise WorkbenchError(f"arrivals[{i}]: expected finite times")
    slop_ns = int(round(slop * 1e9))
    events = sorted((float(t), i, k) for i, a in enumerate(arr) for k, t in enumerate(a))
    queues: list[dict[int, int]] = [{} for _ in range(S)]  # stamp ns -> message index
    dropped: list[list[int]] = [[] for _ in range(S)]
    replaced: list[list[int]] = [[] for _ in range(S)]
    sets, emitted = [], []
    for t, i, k in events:
        stamp = int(streams[i][k])
        q = queues[i]
        if stamp in q:
            replaced[i].append(q[stamp])
        q[stamp] = k
        while len(q) > queue_size:
            oldest = min(q)
            dropped[i].append(q.pop(oldest))
        candidates = []
        for j in range(S):
            if j == i:
                continue
            near = sorted(((abs(s - stamp), s) for s in queues[j] if abs(s - stamp) <= slop_ns),
                          key=lambda d: d[0])  # stable: ties keep queue (insertion) order
            if not near:
                break
            candidates.append([s for _, s in near])
        else:
            for combo in itertools.product(*candidates):
                vv = list(combo)
                vv.insert(i, stamp)
                if max(vv) - min(vv) < slop_ns:
                    sets.append([queues[j].pop(vv[j]) for j in range(S)])
                    emitted.append(t)
                    break
    left = [np.array(sorted(q.values()), dtype=np.int64) for q in queues]
    return SyncResult(np.array(sets, dtype=np.int64).reshape(-1, S),
                      np.array(emitted, dtype=np.float64), names,
                      [np.array(d, dtype=np.int64) for d in dropped],
                      [np.array(r, dtype=np.int64) for r in replaced], left,
                      tuple(len(s) for s in streams), slop, queue_size)
