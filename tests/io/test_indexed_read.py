"""Chunk-indexed MCAP reads give exactly what streaming gives, and really skip chunks.

Logs come from the real writers with small chunks (many chunks, ties in log time that straddle chunk
boundaries, messages written out of log-time order); the reference is the streaming path
(``calib.io.sync.INDEXED_READS = False``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import calib.io.sync as sync
from calib.io import iter_frames, open_log, plan_sync, write_log
from calib.io.log import CAMERA_INFO, POINTCLOUD2, camera_info_topic
from calib.io.write import LogWriter

from .helpers import LIDAR_PERIOD, T0, frames, make_frame

CAM, LIDAR = "/camera/image_raw", "/lidar/points"


def _tied_log(path: Path, fmt: str, n: int = 24, chunk_size: int | None = 3000, compression: str | None = None) -> Path:
    """A log whose log times tie within a topic (scans 5-7, images 10-11), across topics (image 3 and scan
    4) and run backwards (image 15 is written after image 16's log time); header stamps all differ, so a
    message taken for its tie-mate shows up as a wrong stamp."""
    with LogWriter(path, fmt, chunk_size=chunk_size, compression=compression) as w:
        for f in frames(n, n_points=40):
            i = f.index
            scan_log = T0 + (5 if 5 <= i <= 7 else i) * LIDAR_PERIOD
            image_log = T0 + {3: 4 * LIDAR_PERIOD, 10: 10 * LIDAR_PERIOD + 1, 11: 10 * LIDAR_PERIOD + 1,
                              15: 16 * LIDAR_PERIOD + 5}.get(i, i * LIDAR_PERIOD + f.gap_ns)
            w.write(LIDAR, POINTCLOUD2, scan_log, w.pointcloud2(f.cloud))
            msgtype, msg = w.image(f.image.pixels, f.image.stamp_ns, f.image.frame_id, "rgb8")
            w.write(CAM, msgtype, image_log, msg)
            w.write(camera_info_topic(CAM), CAMERA_INFO, image_log, w.camera_info(f.camera, f.image.stamp_ns, "cam"))
    return path


def _same_plan(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "camera":
            assert np.array_equal(x.K, y.K) and np.array_equal(x.D, y.D) and (x.width, x.height) == (y.width, y.height)
        elif f.name in ("image_log_ns", "scan_log_ns"):
            assert np.array_equal(x, y)
        elif f.name != "indexed":
            assert x == y, f.name


def _same_frames(a: list, b: list) -> None:
    assert [f.index for f in a] == [f.index for f in b]
    for x, y in zip(a, b):
        for c, d in [(x.cloud, y.cloud)] + ([(x.meta["neighbour_cloud"], y.meta["neighbour_cloud"])]
                                           if "neighbour_cloud" in x.meta else []):
            assert c.stamp_ns == d.stamp_ns and np.array_equal(c.xyz, d.xyz) and np.array_equal(c.intensity, d.intensity)
            assert np.array_equal(c.time_s, d.time_s)
        assert np.array_equal(x.image.pixels, y.image.pixels) and x.image.stamp_ns == y.image.stamp_ns
        assert x.meta.keys() == y.meta.keys() and x.gap_ns == y.gap_ns
        assert all(x.meta[k] == y.meta[k] for k in x.meta if k != "neighbour_cloud")


def _read(path: Path, indexed: bool, monkeypatch, **kw):
    monkeypatch.setattr(sync, "INDEXED_READS", indexed)
    with open_log(path) as log:
        plan = plan_sync(log, tolerance_ns=kw.pop("tolerance_ns", None), use_receive_time=kw.pop("receive", False))
        got = list(iter_frames(log, plan=plan, **kw))
        stats = dict(log.mcap_index().stats) if log.mcap_index() else None
    return plan, got, stats


@pytest.mark.parametrize("fmt,compression", [("mcap-ros2", None), ("mcap-ros1", None), ("mcap-ros2", "lz4"),
                                             ("mcap-ros1", "none")])
@pytest.mark.parametrize("receive", [False, True])
def test_indexed_equals_streaming_with_ties(tmp_path, monkeypatch, fmt, compression, receive):
    path = _tied_log(tmp_path / "t.mcap", fmt, compression=compression)
    with open_log(path) as log:
        assert len(log.mcap_index().chunks) > 20  # many chunks: ties straddle their boundaries
    want = [0, 1, 3, 4, 5, 6, 7, 10, 11, 15, 16, 23]
    for kw in ({"frame_indices": want, "neighbour_scans": True}, {"frame_indices": want}, {"neighbour_scans": True}, {}):
        old_plan, old, _ = _read(path, False, monkeypatch, tolerance_ns=60_000_000, receive=receive, **dict(kw))
        new_plan, new, _ = _read(path, True, monkeypatch, tolerance_ns=60_000_000, receive=receive, **dict(kw))
        assert new_plan.indexed and not old_plan.indexed
        _same_plan(old_plan, new_plan)
        _same_frames(old, new)
        wanted = [p for p in new_plan.pairs if "frame_indices" not in kw or p.index in want]
        assert len(new) == len(wanted) > 8


def test_neighbour_of_first_and_only_scans(tmp_path, monkeypatch):
    """Scan 0's neighbour is scan 1 (and scan 1's is scan 0, one message completing two frames)."""
    path = write_log(tmp_path / "n.mcap", frames(6), "mcap-ros2", chunk_size=500)
    old = _read(path, False, monkeypatch, frame_indices=[0, 1, 5], neighbour_scans=True)[1]
    new = _read(path, True, monkeypatch, frame_indices=[0, 1, 5], neighbour_scans=True)[1]
    _same_frames(old, new)
    assert new[0].meta["neighbour_cloud"].stamp_ns == new[1].cloud.stamp_ns
    one = write_log(tmp_path / "one.mcap", frames(1), "mcap-ros2", chunk_size=500)
    (frame,) = _read(one, True, monkeypatch, neighbour_scans=True)[1]
    assert "neighbour_cloud" not in frame.meta


def test_bag_folder_with_mcap_storage(tmp_path, monkeypatch):
    """rosbags' own MCAP writer (1 MiB chunks): scans big enough for several chunks."""
    path = write_log(tmp_path / "bag_mcap", frames(12, n_points=20_000), "ros2-mcap")
    with open_log(path) as log:
        assert log.mcap_index() is not None and len(log.mcap_index().chunks) > 3
    old_plan, old, _ = _read(path, False, monkeypatch, frame_indices=[2, 7, 11], neighbour_scans=True)
    new_plan, new, _ = _read(path, True, monkeypatch, frame_indices=[2, 7, 11], neighbour_scans=True)
    assert new_plan.indexed
    _same_plan(old_plan, new_plan)
    _same_frames(old, new)


def _rchar() -> int:
    """Bytes this process has read through read() system calls (page-cache hits included)."""
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("rchar:"):
            return int(line.split()[1])
    raise OSError("no rchar")


@pytest.mark.skipif(not Path("/proc/self/io").exists(), reason="needs Linux /proc/self/io")
@pytest.mark.parametrize("indexed", [True, False])
def test_chunks_are_skipped(tmp_path, monkeypatch, indexed):
    """Two frames of 60 read a few chunks, not the log (bytes read counted by the kernel, so the test fails
    whatever reads the whole log); the plan inflates each chunk only up to its scan's header."""
    path = write_log(tmp_path / "s.mcap", frames(60, n_points=4000), "mcap-ros2", chunk_size=40_000)
    size = path.stat().st_size
    monkeypatch.setattr(sync, "INDEXED_READS", indexed)
    with open_log(path) as log:
        plan = plan_sync(log)
        index = log.mcap_index()
        inflated = index.stats["bytes_inflated"]
        before, opened = _rchar(), index.stats["chunks_opened"]
        got = list(iter_frames(log, plan=plan, frame_indices=[20, 40], neighbour_scans=True))
        read = _rchar() - before
        opened = index.stats["chunks_opened"] - opened
        total_uncompressed = sum(c.uncompressed_size for c in index.chunks)
    assert [f.index for f in got] == [20, 40]
    if indexed:
        assert plan.indexed and len(index.chunks) >= 60
        assert opened <= 6  # the chunks of two scans, their neighbours and two images
        assert read < size / 8, (read, size)
        assert inflated < total_uncompressed / 3, (inflated, total_uncompressed)  # points are never inflated
    else:
        assert read > size / 2, (read, size)  # the measure sees a streaming read


def test_falls_back_when_the_index_disagrees(tmp_path, monkeypatch):
    """A count the index cannot account for (messages outside the index) streams instead, same answers."""
    path = _tied_log(tmp_path / "t.mcap", "mcap-ros2")
    old_plan, old, _ = _read(path, False, monkeypatch, neighbour_scans=True)
    monkeypatch.setattr(sync, "INDEXED_READS", True)
    with open_log(path) as log:
        log.topics[LIDAR] = dataclasses.replace(log.topics[LIDAR], count=log.topics[LIDAR].count + 1)
        plan = plan_sync(log)
        log.topics[LIDAR] = dataclasses.replace(log.topics[LIDAR], count=plan.num_scans)
        got = list(iter_frames(log, plan=plan, neighbour_scans=True))
    assert not plan.indexed
    _same_plan(old_plan, plan)
    _same_frames(old, got)


def test_plan_from_another_log_is_not_misread(tmp_path, monkeypatch):
    """An indexed plan used on a log whose messages it does not describe streams (identity by log time)."""
    a = write_log(tmp_path / "a.mcap", frames(8), "mcap-ros2", chunk_size=500)
    b = write_log(tmp_path / "b.mcap", (make_frame(i, gap_ns=4_000_000) for i in range(8)), "mcap-ros2",
                  chunk_size=500, lidar_delay_ns=1)
    monkeypatch.setattr(sync, "INDEXED_READS", True)
    plan = plan_sync(a)
    with open_log(b) as log:
        got = list(iter_frames(log, plan=plan))
    assert plan.indexed and [f.meta["scan_log_time_ns"] for f in got] == [T0 + i * LIDAR_PERIOD + 1 for i in range(8)]


@pytest.mark.parametrize("fmt", ["ros1-bag", "ros2-db3"])
@pytest.mark.parametrize("tied", [False, True])
def test_time_range_reads_equal_streaming(tmp_path, monkeypatch, fmt, tied):
    """ROS1 bags and db3 plan by streaming, then read the chosen messages by time range; with ties a bag
    still does (rank in the window), db3 streams (SQL order among ties is not promised)."""
    name = "log.bag" if fmt == "ros1-bag" else "bag_db3"
    path = _tied_log(tmp_path / name, fmt, chunk_size=None) if tied else write_log(tmp_path / name, frames(20), fmt)
    want = [0, 1, 3, 4, 5, 6, 7, 10, 11, 15, 16, 19]
    for kw in ({"frame_indices": want, "neighbour_scans": True}, {"frame_indices": want}, {"neighbour_scans": True}):
        old_plan, old, _ = _read(path, False, monkeypatch, tolerance_ns=60_000_000, **dict(kw))
        monkeypatch.setattr(sync, "INDEXED_READS", True)
        with open_log(path) as log:
            plan = plan_sync(log, tolerance_ns=60_000_000)
            streams = tied and fmt == "ros2-db3"
            if not streams:  # nothing may stream the log: only time-range reads
                monkeypatch.setattr(log, "raw_messages", lambda topics: pytest.fail("streamed"))
            new = list(iter_frames(log, plan=plan, **kw))
        assert log.time_range_reads and not plan.indexed
        _same_plan(old_plan, plan)
        _same_frames(old, new)
        assert len(new) > 8


def test_a_corrupt_chunk_fails_as_streaming_does(tmp_path, monkeypatch):
    """Bytes that go into a frame come from CRC-checked chunks: a corrupt one fails like the streaming read
    (rosbags' checksum error), not with a silently wrong frame."""
    path = write_log(tmp_path / "c.mcap", frames(30, n_points=3000), "mcap-ros2", chunk_size=20_000)
    with open_log(path) as log:
        chunk = log.mcap_index().chunks[15]
    data = bytearray(path.read_bytes())
    start = chunk.chunk_start_offset + 9 + 28 + 4 + len(chunk.compression) + 8
    data[start + 200 : start + 400] = bytes(b ^ 0x55 for b in data[start + 200 : start + 400])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    errors = []
    for indexed in (False, True):
        monkeypatch.setattr(sync, "INDEXED_READS", indexed)
        with pytest.raises(Exception) as err, open_log(bad) as log:
            list(iter_frames(log, plan=plan_sync(log), neighbour_scans=True))
        errors.append((type(err.value), str(err.value)))
    assert errors[0] == errors[1]
