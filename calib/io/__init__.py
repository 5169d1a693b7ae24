"""Log reading and writing: the only package that touches ROS bags and MCAP files.

Entry points: ``open_log`` (any format), ``plan_sync`` / ``iter_frames`` (synchronized Frames, streaming),
``read_static_transforms``, ``load_intrinsics_file``, ``summarize_log`` / ``format_summary`` (``calib topics``),
``write_log`` (real logs from Frames).
"""

from calib.io.camera_info import camera_from_info, load_intrinsics_file
from calib.io.log import Log, TopicInfo, open_log
from calib.io.summary import format_summary, summarize_log
from calib.io.sync import SyncPair, SyncPlan, iter_frames, plan_sync
from calib.io.tf import read_static_transforms
from calib.io.write import FORMATS, LogWriter, write_log

__all__ = [
    "FORMATS", "Log", "LogWriter", "SyncPair", "SyncPlan", "TopicInfo", "camera_from_info", "format_summary",
    "iter_frames", "load_intrinsics_file", "open_log", "plan_sync", "read_static_transforms", "summarize_log",
    "write_log",
]
