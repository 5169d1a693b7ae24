"""Pair LiDAR scans with camera images by stamp, then decode only the chosen pairs.

Two passes. ``plan_sync`` reads stamps only (header stamps parsed from the first bytes of each raw
message, no pixel or point decoding) and the first CameraInfo of the camera, and pairs every scan with the
nearest image within a tolerance (default: half the LiDAR period, the median scan-stamp difference).
``iter_frames`` then decodes only the messages of the chosen pairs, holding raw bytes of at most the pairs
in flight.

On one indexed MCAP file (``Log.mcap_index``) neither pass streams the log: ``plan_sync`` reads each
message's 16 header bytes through the message index, inflating each chunk only up to its last wanted
header, and records every message's log time in the plan; ``iter_frames`` finds each wanted message from
its log time and rank and inflates only the chunks that hold one, so its cost follows the frames wanted,
not the log's length. Other rosbags logs (ROS1 bag, ROS2 db3) still plan by streaming, but iter_frames
reads each wanted message by a time-range read where that cannot differ from streaming
(``calib.io.frame_reads``). Same plans and frames, bit for bit; anything the index cannot vouch for
streams as before (``INDEXED_READS = False`` forces that, for comparisons).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib.errors import IntrinsicsError, LogError, SyncError
from calib.io.camera_info import camera_from_info, load_intrinsics_file
from calib.io.frame_reads import indexed_jobs, windowed_jobs
from calib.io.image import decode_compressed_image, decode_image
from calib.io.log import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, POINTCLOUD2, Log, camera_info_topic, open_log
from calib.io.mcap_index import IndexMismatch, McapIndex
from calib.io.pointcloud import decode_pointcloud2
from calib.types import CameraModel, Frame

_NEIGHBOUR = "neighbour scan"  # key of the extra raw scan in a pending pair
DEFAULT_TOLERANCE_NS = 50_000_000  # used only when the log has a single scan (no period to measure)
INDEXED_READS = True  # False: always stream every message (the reference path tests and tools/bench_read.py compare)


@dataclass(frozen=True)
class SyncPair:
    """One planned frame: the ``scan_seq``-th message of the LiDAR topic with the ``image_seq``-th image."""

    index: int
    scan_seq: int
    image_seq: int
    scan_stamp_ns: int
    image_stamp_ns: int  # less the camera's latency, where one is given (plan_sync): the exposure
    gap_ns: int  # image stamp minus scan stamp (on the clock chosen for sync; the exposure's, with a latency)


@dataclass
class SyncPlan:
    """The pairs chosen from stamps alone, with the statistics the user is shown."""

    camera_topic: str
    lidar_topic: str
    camera_info_topic: str | None
    camera: CameraModel | None
    intrinsics_source: str
    pairs: list[SyncPair]
    tolerance_ns: int
    lidar_period_ns: int | None
    camera_period_ns: int | None
    num_scans: int
    num_images: int
    dropped: int  # scans with no image within tolerance (or whose nearest image went to a closer scan)
    use_receive_time: bool
    gap_stats_ms: dict[str, float] = field(default_factory=dict)  # |gap| of kept pairs: min, median, p90, max
    gap_phase: dict[str, float] = field(default_factory=dict)  # where in the LiDAR's period the images fall (gap_phase)
    camera_frame_id: str = ""  # header.frame_id of the first image / scan (to look up a tf_static prior)
    lidar_frame_id: str = ""
    # log time of every message on the camera / LiDAR topic in log order (iter_frames addresses the chosen
    # messages by them), and whether they came from a checked MCAP index (see the module docstring)
    image_log_ns: np.ndarray | None = field(default=None, repr=False, compare=False)
    scan_log_ns: np.ndarray | None = field(default=None, repr=False, compare=False)
    indexed: bool = field(default=False, compare=False)

    def describe(self) -> str:
        """One line for logs and the CLI."""
        g = self.gap_stats_ms
        stats = f"gap min/median/p90/max {g['min']:.1f}/{g['median']:.1f}/{g['p90']:.1f}/{g['max']:.1f} ms" if g else "no gaps"
        return (f"{len(self.pairs)} pairs from {self.num_scans} scans on {self.lidar_topic} and {self.num_images} images on "
                f"{self.camera_topic} (tolerance {self.tolerance_ns / 1e6:.1f} ms, {self.dropped} scans dropped, {stats})")


def gap_stats_ms(gaps_ns: np.ndarray) -> dict[str, float]:
    """min / median / p90 / max of |gap| in milliseconds; empty for no gaps."""
    if gaps_ns.size == 0:
        return {}
    a = np.abs(gaps_ns.astype(np.float64)) / 1e6
    return {"min": float(a.min()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def gap_phase(gaps_ns: np.ndarray, lidar_period_ns: int | None) -> dict[str, float]:
    """Where in the LiDAR's period its images fall: ``gap_phase_ns``, the circular mean of the pairs' gaps modulo
    the period (-period/2..period/2), and ``gap_coherence``, its resultant length (1: every image at one point of
    the sweep, a camera triggered by the LiDAR; near 0: a free-running camera). Empty without a period."""
    if not lidar_period_ns or not len(gaps_ns):
        return {}
    angle = 2 * np.pi * np.asarray(gaps_ns, np.float64) / lidar_period_ns
    mean = np.mean(np.exp(1j * angle))
    return {"gap_phase_ns": float(np.angle(mean) / (2 * np.pi) * lidar_period_ns), "gap_coherence": float(abs(mean))}


def _median_period(stamps: np.ndarray) -> int | None:
    d = np.diff(np.sort(stamps))
    d = d[d > 0]
    return int(np.median(d)) if d.size else None


def choose_topics(log: Log, camera_topic: str | None, lidar_topic: str | None) -> tuple[str, str]:
    """The camera and LiDAR topics, discovered by message type. Raises LogError when missing or ambiguous."""
    lidars = log.topics_of_type(POINTCLOUD2)
    raw = log.topics_of_type(IMAGE)
    compressed = log.topics_of_type(COMPRESSED_IMAGE)
    if lidar_topic is None:
        if not lidars:
            raise LogError(f"{log.path} has no sensor_msgs/PointCloud2 topic: record the LiDAR's point cloud topic")
        if len(lidars) > 1:
            raise LogError(f"several PointCloud2 topics ({', '.join(lidars)}): pass --lidar {lidars[0]}")
        lidar_topic = lidars[0]
    elif lidar_topic not in log.topics or log.topics[lidar_topic].msgtype != POINTCLOUD2:
        raise LogError(f"{lidar_topic} is not a PointCloud2 topic of {log.path}: pass one of {', '.join(lidars) or '(none)'}")
    cameras = raw + [c for c in compressed if c.rstrip("/").removesuffix("/compressed") not in raw]
    if camera_topic is None:
        if not cameras:
            raise LogError(f"{log.path} has no sensor_msgs/Image or CompressedImage topic: record the camera's image topic")
        if len(cameras) > 1:
            raise LogError(f"several camera topics ({', '.join(cameras)}): pass --camera {cameras[0]}")
        camera_topic = cameras[0]
    elif camera_topic not in log.topics or log.topics[camera_topic].msgtype not in (IMAGE, COMPRESSED_IMAGE):
        raise LogError(f"{camera_topic} is not an image topic of {log.path}: pass one of {', '.join(raw + compressed) or '(none)'}")
    return camera_topic, lidar_topic


def find_camera_info_topic(log: Log, camera_topic: str) -> str | None:
    """CameraInfo topic of a camera: ``<ns>/camera_info`` first, else the only CameraInfo topic if there is one."""
    infos = log.topics_of_type(CAMERA_INFO)
    want = camera_info_topic(camera_topic)
    if want in infos:
        return want
    return infos[0] if len(infos) == 1 else None


def match_nearest(scan_ns: np.ndarray, image_ns: np.ndarray, tolerance_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """For each scan, the index of the nearest image, or -1 when beyond tolerance; plus the signed gaps.

    One image serves at most one scan (the closest); the others are dropped rather than silently reusing it.
    """
    n = scan_ns.size
    if image_ns.size == 0:
        return np.full(n, -1), np.zeros(n, np.int64)
    order = np.argsort(image_ns, kind="stable")
    sorted_img = image_ns[order]
    pos = np.searchsorted(sorted_img, scan_ns)
    lo = np.clip(pos - 1, 0, sorted_img.size - 1)
    hi = np.clip(pos, 0, sorted_img.size - 1)
    pick = np.where(np.abs(sorted_img[lo] - scan_ns) <= np.abs(sorted_img[hi] - scan_ns), lo, hi)
    gaps = sorted_img[pick] - scan_ns
    match = np.where(np.abs(gaps) <= tolerance_ns, order[pick], -1)
    best: dict[int, int] = {}  # image -> scan with the smallest |gap|
    for s in np.flatnonzero(match >= 0):
        img = int(match[s])
        if img not in best or abs(gaps[s]) < abs(gaps[best[img]]):
            best[img] = int(s)
    keep = np.full(n, -1)
    for img, s in best.items():
        keep[s] = img
    return keep, gaps


def _resolve_intrinsics(intrinsics: CameraModel | str | Path | None) -> tuple[CameraModel | None, str]:
    if intrinsics is None:
        return None, ""
    if isinstance(intrinsics, CameraModel):
        return intrinsics, "given"
    return load_intrinsics_file(intrinsics), str(intrinsics)


def plan_sync(
    log: Log | str | Path,
    camera_topic: str | None = None,
    lidar_topic: str | None = None,
    intrinsics: CameraModel | str | Path | None = None,
    use_receive_time: bool = False,
    tolerance_ns: int | None = None,
    latency_ns: int = 0,
) -> SyncPlan:
    """First pass over stamps only; see the module docstring. Raises LogError / SyncError.

    ``camera`` in the plan is the given intrinsics, else the camera's first CameraInfo, else None (the
    error is raised by ``iter_frames``, so ``calib topics`` can still report the log). ``latency_ns``: the
    camera's stamps minus its exposures (calib.latency_check): images are paired, and their gaps taken, at
    stamp - latency.
    """
    if not isinstance(log, Log):
        with open_log(log) as opened:
            return plan_sync(opened, camera_topic, lidar_topic, intrinsics, use_receive_time, tolerance_ns, latency_ns)
    camera_topic, lidar_topic = choose_topics(log, camera_topic, lidar_topic)
    info_topic = find_camera_info_topic(log, camera_topic)
    camera, source = _resolve_intrinsics(intrinsics)
    info_topics = [info_topic] if info_topic and camera is None else []
    stamps, infos, frame_ids, log_ns, indexed = _collect(log, [camera_topic, lidar_topic], info_topics, use_receive_time)
    if camera is None and info_topic:
        info = infos.get(info_topic)
        if isinstance(info, Exception):
            raise info
        camera, source = info, info_topic
    image_ns = stamps[camera_topic] - np.int64(latency_ns) if latency_ns else stamps[camera_topic]
    plan = plan_from_stamps(image_ns, stamps[lidar_topic], camera_topic, lidar_topic, info_topic, camera,
                            source, use_receive_time, tolerance_ns)
    plan.camera_frame_id, plan.lidar_frame_id = frame_ids.get(camera_topic, ""), frame_ids.get(lidar_topic, "")
    plan.image_log_ns, plan.scan_log_ns, plan.indexed = log_ns[camera_topic], log_ns[lidar_topic], indexed
    return plan


def collect_stamps(
    log: Log, topics: list[str], info_topics: list[str], use_receive_time: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, CameraModel | IntrinsicsError], dict[str, str]]:
    """One pass: stamps (ns, int64, in log order) of ``topics``, the first CameraInfo of each info topic and
    the header frame_id of each topic's first message.

    The messages of ``topics`` must start with a std_msgs/Header (Image, CompressedImage, PointCloud2,
    CameraInfo).

    Header stamps are parsed from the raw bytes (``Log.header_stamp_ns``); only CameraInfo is deserialized.
    """
    stamps, infos, frame_ids, _log_ns, _indexed = _collect(log, topics, info_topics, use_receive_time)
    return stamps, infos, frame_ids


_Collected = tuple[dict[str, np.ndarray], dict[str, CameraModel | IntrinsicsError], dict[str, str], dict[str, np.ndarray], bool]


def _collect(log: Log, topics: list[str], info_topics: list[str], use_receive_time: bool) -> _Collected:
    """``collect_stamps`` plus each topic's log times and whether they came from the MCAP index."""
    index = log.mcap_index() if INDEXED_READS else None
    if index is not None:
        try:
            return _collect_indexed(log, index, topics, info_topics, use_receive_time)
        except IndexMismatch:
            pass  # the index cannot vouch for what the reader yields: stream
    stamps: dict[str, list[int]] = {t: [] for t in topics}
    log_ns: dict[str, list[int]] = {t: [] for t in topics}
    infos: dict[str, CameraModel | IntrinsicsError] = {}
    frame_ids: dict[str, str] = {}
    for topic, t_ns, raw in log.raw_messages(sorted(set(topics) | set(info_topics))):
        if topic in stamps:
            if topic not in frame_ids:
                frame_ids[topic] = log.header_frame_id(topic, raw).lstrip("/")
            stamps[topic].append(int(t_ns) if use_receive_time else log.header_stamp_ns(topic, raw))
            log_ns[topic].append(int(t_ns))
        if topic in info_topics and topic not in infos:
            _read_info(log, topic, raw, infos)
    return _arrays(stamps), infos, frame_ids, _arrays(log_ns), False


def _arrays(lists: dict[str, list[int]]) -> dict[str, np.ndarray]:
    return {t: np.asarray(v, dtype=np.int64) for t, v in lists.items()}


def _read_info(log: Log, topic: str, raw: bytes | memoryview, infos: dict) -> None:
    try:
        infos[topic] = camera_from_info(log.decode(topic, raw), topic)
    except IntrinsicsError as err:
        infos[topic] = err


def _collect_indexed(log: Log, index: McapIndex, topics: list[str], info_topics: list[str],
                     use_receive_time: bool) -> _Collected:
    """``_collect`` through the MCAP message index: 16 header bytes per message, whole first messages.

    Raises IndexMismatch when a topic's indexed count is not the log's count (messages the index misses).
    """
    topics = list(dict.fromkeys(topics))
    refs = {t: index.refs(t) for t in sorted(set(topics) | set(info_topics))}
    for t, r in refs.items():
        if t in log.topics and len(r) != log.topics[t].count:
            raise IndexMismatch(f"{t}: {len(r)} indexed messages, {log.topics[t].count} in the log")
    heads = [] if use_receive_time else index.heads([(t, r) for t in topics for r in refs[t]])
    stamps: dict[str, list[int]] = {}
    frame_ids: dict[str, str] = {}
    for t in topics:
        if refs[t]:
            frame_ids[t] = log.header_frame_id(t, index.read(t, refs[t][0])).lstrip("/")
        if use_receive_time:
            stamps[t] = [r.log_ns for r in refs[t]]
        else:
            stamps[t] = [log.header_stamp_ns(t, h) for h in heads[: len(refs[t])]]
            heads = heads[len(refs[t]):]
    infos: dict[str, CameraModel | IntrinsicsError] = {}
    for t in info_topics:
        if refs[t]:
            _read_info(log, t, index.read(t, refs[t][0]), infos)
    log_ns = {t: [r.log_ns for r in refs[t]] for t in topics}
    return _arrays(stamps), infos, frame_ids, _arrays(log_ns), True


def plan_from_stamps(
    image_ns: np.ndarray, scan_ns: np.ndarray, camera_topic: str, lidar_topic: str, info_topic: str | None,
    camera: CameraModel | None, source: str, use_receive_time: bool, tolerance_ns: int | None,
) -> SyncPlan:
    """Pair scans with images from stamps alone (see ``match_nearest``)."""
    lidar_period = _median_period(scan_ns)
    if tolerance_ns is None:
        tolerance_ns = lidar_period // 2 if lidar_period else DEFAULT_TOLERANCE_NS
    match, gaps = match_nearest(scan_ns, image_ns, int(tolerance_ns))
    kept = np.flatnonzero(match >= 0)
    pairs = [SyncPair(i, int(s), int(match[s]), int(scan_ns[s]), int(image_ns[match[s]]), int(gaps[s]))
             for i, s in enumerate(kept)]
    return SyncPlan(
        camera_topic=camera_topic, lidar_topic=lidar_topic, camera_info_topic=info_topic, camera=camera,
        intrinsics_source=source, pairs=pairs, tolerance_ns=int(tolerance_ns), lidar_period_ns=lidar_period,
        camera_period_ns=_median_period(image_ns), num_scans=int(scan_ns.size), num_images=int(image_ns.size),
        dropped=int(scan_ns.size - kept.size), use_receive_time=use_receive_time,
        gap_stats_ms=gap_stats_ms(np.array([p.gap_ns for p in pairs], dtype=np.int64)),
        gap_phase=gap_phase(np.array([p.gap_ns for p in pairs], dtype=np.int64), lidar_period),
    )


def _check_plan(plan: SyncPlan) -> None:
    if plan.camera is None:
        raise IntrinsicsError(f"no CameraInfo for {plan.camera_topic}: pass --intrinsics cam.yaml")
    if not plan.pairs:
        if plan.num_scans == 0 or plan.num_images == 0:
            raise SyncError(f"{plan.lidar_topic} has {plan.num_scans} scans and {plan.camera_topic} {plan.num_images} "
                            "images: record both sensors")
        clock = "receive" if plan.use_receive_time else "header"
        raise SyncError(f"no scan on {plan.lidar_topic} has an image on {plan.camera_topic} within "
                        f"{plan.tolerance_ns / 1e6:.1f} ms ({clock} stamps): raise --sync-tolerance-ms or "
                        f"{'drop' if plan.use_receive_time else 'pass'} --receive-time")


def iter_frames(
    log: Log | str | Path,
    camera_topic: str | None = None,
    lidar_topic: str | None = None,
    intrinsics: CameraModel | str | Path | None = None,
    use_receive_time: bool = False,
    tolerance_ns: int | None = None,
    frame_indices: list[int] | set[int] | None = None,
    plan: SyncPlan | None = None,
    neighbour_scans: bool = False,
) -> Iterator[Frame]:
    """Yield synchronized Frames (decoded cloud, RGB image, intrinsics), streaming.

    ``plan`` (from ``plan_sync``) skips the first pass; ``frame_indices`` restricts decoding to those pair
    indices (Frame.index is the pair index). Frames come in log order. Raises IntrinsicsError / SyncError.
    ``neighbour_scans``: also decode the scan before each frame's scan on the LiDAR topic (after it, for the
    first scan) into ``Frame.meta["neighbour_cloud"]`` (what scan-to-scan ego-motion needs); a log with a
    single scan has none.
    """
    if not isinstance(log, Log):
        with open_log(log) as opened:
            yield from iter_frames(opened, camera_topic, lidar_topic, intrinsics, use_receive_time, tolerance_ns,
                                   frame_indices, plan, neighbour_scans)
        return
    if plan is None:
        plan = plan_sync(log, camera_topic, lidar_topic, intrinsics, use_receive_time, tolerance_ns)
    elif intrinsics is not None:
        camera, source = _resolve_intrinsics(intrinsics)
        plan = replace(plan, camera=camera, intrinsics_source=source)
    _check_plan(plan)
    wanted = None if frame_indices is None else {int(i) for i in frame_indices}
    pairs = plan.pairs if wanted is None else [p for p in plan.pairs if p.index in wanted]
    need = 3 if neighbour_scans and plan.num_scans > 1 else 2  # image, scan[, neighbour scan]
    got = None
    if INDEXED_READS:
        got = indexed_jobs(log, plan, pairs, need, _NEIGHBOUR) or windowed_jobs(log, plan, pairs, need, _NEIGHBOUR)
    if got is not None:
        jobs, read = got
        for at, (pair, parts) in enumerate(jobs):
            try:
                halves = {key: read(part) for key, part in parts.items()}
            except IndexMismatch:  # the log disagrees with its index: stream the pairs left (same order)
                pairs = [p for p, _ in jobs[at:]]
                break
            yield _decode_pair(log, plan, pair, halves)
        else:
            return
    yield from _stream_frames(log, plan, pairs, need)


def _stream_frames(log: Log, plan: SyncPlan, pairs: list[SyncPair], need: int) -> Iterator[Frame]:
    """Decode ``pairs`` streaming every message of both topics up to the last one wanted."""
    by_scan = {p.scan_seq: p for p in pairs}
    by_image = {p.image_seq: p for p in pairs}
    pending: dict[int, dict[str, tuple[int, bytes]]] = {}  # pair index -> raw parts
    seq = {plan.camera_topic: -1, plan.lidar_topic: -1}
    remaining = len(pairs)
    previous_scan: tuple[int, tuple[int, bytes]] | None = None  # (seq, part) of the last scan a pair wants next

    def put(pair: SyncPair, key: str, part: tuple[int, bytes]) -> dict | None:
        """Add one part of a pair; the pair's parts once it is complete."""
        parts = pending.setdefault(pair.index, {})
        parts[key] = part
        return pending.pop(pair.index) if len(parts) == need else None

    for topic, log_ns, raw in log.raw_messages([plan.camera_topic, plan.lidar_topic]):
        if remaining == 0:
            break
        seq[topic] += 1
        k = seq[topic]
        scan = topic == plan.lidar_topic
        pair = (by_scan if scan else by_image).get(k)
        as_neighbour = scan and need == 3 and (k + 1 in by_scan or (k == 1 and 0 in by_scan))
        if pair is None and not as_neighbour:
            continue
        part = (int(log_ns), bytes(raw))  # one copy: readers may reuse their buffers
        done = []
        if scan and need == 3:
            if k == 1 and 0 in by_scan:  # the first scan's neighbour is the one after it
                done.append((by_scan[0], put(by_scan[0], _NEIGHBOUR, part)))
            if pair is not None and previous_scan is not None and previous_scan[0] == k - 1:
                put(pair, _NEIGHBOUR, previous_scan[1])  # cannot complete the pair: its own scan comes next
            previous_scan = (k, part) if k + 1 in by_scan else None
        if pair is not None:
            done.append((pair, put(pair, topic, part)))
        for p, parts in done:
            if parts is not None:
                remaining -= 1
                yield _decode_pair(log, plan, p, parts)


def _decode_pair(log: Log, plan: SyncPlan, pair: SyncPair, halves: dict[str, tuple[int, bytes | memoryview]]) -> Frame:
    scan_log_ns, scan_raw = halves[plan.lidar_topic]
    image_log_ns, image_raw = halves[plan.camera_topic]
    cloud = decode_pointcloud2(log.decode(plan.lidar_topic, scan_raw))
    msg = log.decode(plan.camera_topic, image_raw)
    image = decode_compressed_image(msg) if log.topics[plan.camera_topic].msgtype == COMPRESSED_IMAGE else decode_image(msg)
    camera = plan.camera
    assert camera is not None
    if camera.width and camera.height and (camera.width, camera.height) != (image.width, image.height):
        raise IntrinsicsError(f"intrinsics from {plan.intrinsics_source} are for {camera.width}x{camera.height} but "
                              f"{plan.camera_topic} images are {image.width}x{image.height}: pass matching --intrinsics")
    meta = {"scan_log_time_ns": scan_log_ns, "image_log_time_ns": image_log_ns, "scan_seq": pair.scan_seq,
            "image_seq": pair.image_seq, "lidar_period_ns": plan.lidar_period_ns, **plan.gap_phase}
    if _NEIGHBOUR in halves:
        meta["neighbour_cloud"] = decode_pointcloud2(log.decode(plan.lidar_topic, halves[_NEIGHBOUR][1]), xyz_only=True)
    return Frame(
        index=pair.index, cloud=cloud, image=image, camera=camera, gap_ns=pair.gap_ns, camera_topic=plan.camera_topic,
        lidar_topic=plan.lidar_topic, meta=meta,
    )
