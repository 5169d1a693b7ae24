"""Read the messages of chosen sync pairs directly, in the order streaming would complete them.

Why: streaming every message of both topics up to the last wanted pair costs the log's length; the plan
knows each message's log time (``SyncPlan.image_log_ns`` / ``scan_log_ns``, in log order), which is
enough to address one message exactly: the k-th message of a topic is the ``k - first``-th of those at
its log time, where ``first`` is where that log time starts in the (sorted) array.

Two ways, both returning ``(jobs, read)`` or None (then the caller streams):

* ``indexed_jobs``: one MCAP file with a checked index (``calib.io.mcap_index``). Exact positions are
  known, so the jobs come in exactly the streaming order.
* ``windowed_jobs``: other rosbags backends (ROS1 bag, ROS2 db3, bag folders), through their time-range
  reads (``Log.raw_messages_between``; rosbags uses the bag's index to skip what is outside the range).
  Used only where it cannot differ from streaming: each window must hold exactly the messages the plan
  has at that log time, ties in SQL order (db3) are not trusted, and two pairs completing at one log time
  on different messages (their order would be a guess) make it stream.

A job is ``(pair, {part key: part})``; ``read(part)`` gives ``(log_ns, raw bytes)`` or raises
IndexMismatch (the caller streams the pairs left).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from calib.io.mcap_index import IndexMismatch

Jobs = tuple[list[tuple[Any, dict[str, Any]]], Callable[[Any], tuple[int, bytes]]]


def _parts(plan: Any, pair: Any, need: int, neighbour: str) -> dict[str, tuple[str, int]]:
    """``part key -> (topic, seq)`` of one pair: its scan, its image[, the scan before (after, for 0)]."""
    parts = {plan.lidar_topic: (plan.lidar_topic, pair.scan_seq), plan.camera_topic: (plan.camera_topic, pair.image_seq)}
    if need == 3:
        parts[neighbour] = (plan.lidar_topic, pair.scan_seq - 1 if pair.scan_seq > 0 else 1)
    return parts


def _usable(plan: Any) -> bool:
    return (plan.image_log_ns is not None and plan.scan_log_ns is not None
            and (plan.scan_log_ns.size, plan.image_log_ns.size) == (plan.num_scans, plan.num_images))


def indexed_jobs(log: Any, plan: Any, pairs: list, need: int, neighbour: str) -> Jobs | None:
    """Jobs addressed through the MCAP index, sorted as streaming completes them.

    Streaming yields a pair when its last part arrives: its scan or its image, whichever comes later (the
    scan before it comes earlier still), or scan 1 for the first scan's neighbour; a scan that completes
    two pairs (scan 1: its own, and scan 0's as neighbour) yields the earlier scan's first.
    """
    index = log.mcap_index() if plan.indexed and _usable(plan) else None
    if index is None:
        return None
    log_ns = {plan.lidar_topic: plan.scan_log_ns, plan.camera_topic: plan.image_log_ns}
    try:
        jobs = []
        for pair in pairs:
            parts = {key: (topic, index.ref_at(topic, seq, log_ns[topic]))
                     for key, (topic, seq) in _parts(plan, pair, need, neighbour).items()}
            done = max(ref[:3] for _, ref in parts.values())  # (log time, chunk offset, record offset)
            jobs.append(((done, pair.scan_seq), pair, parts))
    except IndexMismatch:
        return None
    jobs.sort(key=lambda job: job[0])

    def read(part: tuple[str, Any]) -> tuple[int, bytes]:
        topic, ref = part
        return ref.log_ns, index.read(topic, ref)

    return [(pair, parts) for _, pair, parts in jobs], read


def windowed_jobs(log: Any, plan: Any, pairs: list, need: int, neighbour: str) -> Jobs | None:
    """Jobs read through time-range reads, when that is certain to match streaming (module docstring)."""
    if plan.indexed or not _usable(plan) or not getattr(log, "time_range_reads", False):
        return None
    log_ns = {plan.lidar_topic: plan.scan_log_ns, plan.camera_topic: plan.image_log_ns}
    if any(a.size and np.any(np.diff(a) < 0) for a in log_ns.values()):
        return None  # not in log-time order (several storage files read one after the other)
    ties_ok = log.fmt != "ros2-db3"
    jobs = []
    for pair in pairs:
        parts, last = {}, []
        for key, (topic, seq) in _parts(plan, pair, need, neighbour).items():
            a = log_ns[topic]
            t = int(a[seq])
            first, end = int(np.searchsorted(a, t, "left")), int(np.searchsorted(a, t, "right"))
            if end - first > 1 and not ties_ok:
                return None
            parts[key] = (topic, t, seq - first, end - first)
            last.append((t, topic, seq))
        done = max(t for t, _, _ in last)
        jobs.append((done, pair.scan_seq, {(topic, seq) for t, topic, seq in last if t == done}, pair, parts))
    jobs.sort(key=lambda job: job[:2])
    for a, b in zip(jobs, jobs[1:]):
        if a[0] == b[0] and not (len(a[2]) == len(b[2]) == 1 and a[2] == b[2]):
            return None  # two pairs complete at one log time on different messages: order unknown

    def read(part: tuple[str, int, int, int]) -> tuple[int, bytes]:
        topic, t, rank, count = part
        got = [raw for tp, _t, raw in log.raw_messages_between([topic], t, t + 1) if tp == topic]
        if len(got) != count:
            raise IndexMismatch(f"{len(got)} messages on {topic} at {t}, the plan has {count}")
        return t, bytes(got[rank])

    return [(pair, parts) for *_, pair, parts in jobs], read
