"""Streaming: iterating a long log keeps memory bounded (frames are not retained, the log is never loaded).

The peak traced memory while planning and iterating a 300-frame log must be no larger than for a 60-frame
log (plus slack for the reader's chunk buffers) and well below the log's size.
"""

from __future__ import annotations

import gc
import tracemalloc
import weakref

import pytest

from calib.io import iter_frames, open_log, plan_sync, write_log

from .helpers import frames


def _size(path):
    return sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size


def _peak_while_iterating(path) -> tuple[int, int]:
    gc.collect()
    tracemalloc.start()
    try:
        seen, alive = 0, []
        with open_log(path) as log:
            plan = plan_sync(log)
            for frame in iter_frames(log, plan=plan):
                seen += 1
                alive.append(weakref.ref(frame.cloud))
                del frame
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    gc.collect()
    assert sum(r() is not None for r in alive) == 0  # nothing kept a frame alive
    return peak, seen


@pytest.mark.parametrize("fmt,name", [("mcap-ros2", "log.mcap"), ("mcap-ros1", "log.mcap"), ("ros1-bag", "log.bag"),
                                      ("ros2-db3", "log_db3")])
def test_iterating_300_frames_is_bounded(tmp_path, fmt, name):
    kw = {"n_points": 2000, "size": (96, 128)}
    short = write_log(tmp_path / f"short_{name}", frames(60, **kw), fmt)
    long = write_log(tmp_path / f"long_{name}", frames(300, **kw), fmt)
    _peak_while_iterating(short)  # warm-up: one-time costs (typestore code generation, import caches)
    peak_short, n_short = _peak_while_iterating(short)
    peak_long, n_long = _peak_while_iterating(long)
    assert (n_short, n_long) == (60, 300)
    one_frame = 2000 * 20 + 96 * 128 * 3
    # 5x the frames, the same peak: what is held is a reader chunk or two and the frame in hand
    assert peak_long < 1.25 * peak_short + 4 * one_frame, (peak_short, peak_long)
    assert peak_long < _size(long) / 2, (peak_long, _size(long))
