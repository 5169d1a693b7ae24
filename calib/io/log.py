"""Open any supported drive log behind one streaming interface.

Formats: ROS1 ``.bag``; ROS2 bag folders (sqlite3 ``.db3`` or mcap storage); bare ``.db3``; bare ``.mcap``
with ROS2 (CDR) messages; bare ``.mcap`` with ROS1 messages. rosbags' ``AnyReader`` reads everything it
can; MCAP files it refuses (the ``ros1`` profile, files without rosbag2 metadata) are read with the
``mcap`` reader and the mcap-ros1-support / mcap-ros2-support decoders.

Nothing here holds more than one message at a time: ``raw_messages`` yields undecoded bytes in log-time
order and ``decode`` turns one into a message object (attribute access; ROS1 or ROS2 field names).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib.errors import LogError

# Message types we look for, normalised to the ``pkg/msg/Name`` spelling.
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf", "/tf_static")

_MAGIC_BAG = b"#ROSBAG V2.0"
_MAGIC_MCAP = b"\x89MCAP0\r\n"
_MAGIC_SQLITE = b"SQLite format 3\x00"


def normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Image`` (ROS1, MCAP schemas) -> ``sensor_msgs/msg/Image`` (rosbags' spelling)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def camera_info_topic(image_topic: str) -> str:
    """Where CameraInfo lives for an image topic: ``/cam/image_raw[/compressed]`` -> ``/cam/camera_info``."""
    base = image_topic.rstrip("/")
    if base.endswith("/compressed"):
        base = base[: -len("/compressed")]
    ns = base.rsplit("/", 1)[0]
    return f"{ns}/camera_info"


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log. ``count`` is the number of messages; ``serialization`` is ``ros1`` or ``cdr``."""

    name: str
    msgtype: str
    count: int
    serialization: str


def _sniff(path: Path) -> str:
    """Return the container kind from magic bytes: ``bag``, ``mcap``, ``db3`` or ``dir``."""
    if path.is_dir():
        if (path / "metadata.yaml").exists() or any(path.glob("*.db3")) or any(path.glob("*.mcap")):
            return "dir"
        raise LogError(f"{path} is a folder without metadata.yaml, .db3 or .mcap: pass a ROS2 bag folder or a log file")
    with path.open("rb") as f:
        head = f.read(16)
    if head.startswith(_MAGIC_BAG):
        return "bag"
    if head.startswith(_MAGIC_MCAP):
        return "mcap"
    if head.startswith(_MAGIC_SQLITE):
        return "db3"
    raise LogError(f"{path} is not a ROS1 bag, ROS2 bag or MCAP file (unknown header {head[:8]!r}): check the path")


class Log:
    """A log opened for streaming. Use as a context manager or call ``close()``.

    Attributes: ``path``, ``fmt`` (``ros1-bag``, ``ros2-db3``, ``ros2-mcap``, ``mcap-ros2``, ``mcap-ros1``),
    ``topics`` (name -> TopicInfo), ``start_ns`` / ``end_ns`` (log time of first / last message).
    """

    path: Path
    fmt: str
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int

    def raw_messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes | memoryview]]:
        """Yield ``(topic, log_time_ns, raw bytes)`` for the given topics in log-time order."""
        raise NotImplementedError

    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        """Deserialize one message of ``topic`` into an object with attribute access."""
        raise NotImplementedError

    time_range_reads = False  # raw_messages_between skips to the range (the backend has a time index)

    def raw_messages_between(self, topics: Iterable[str], start_ns: int, stop_ns: int) -> Iterator[tuple[str, int, bytes | memoryview]]:
        """``raw_messages`` with log time in ``[start_ns, stop_ns)``, in the same order."""
        for topic, log_ns, raw in self.raw_messages(topics):
            if start_ns <= log_ns < stop_ns:
                yield topic, log_ns, raw

    def close(self) -> None:
        raise NotImplementedError

    def mcap_index(self) -> Any:
        """A ``calib.io.mcap_index.McapIndex`` when the log is one MCAP file with a chunk index (so stamps and
        single messages can be read without inflating every chunk), else None. Opened once, closed with the
        log."""
        cached = getattr(self, "_mcap_index", None)
        if cached is None:
            from calib.io.mcap_index import McapIndex

            path = self._mcap_file()
            try:
                cached = McapIndex(path, getattr(self, "_summary", None)) if path is not None else False
            except Exception:  # noqa: BLE001 - no index (or one mcap cannot parse): the backend streams
                cached = False
            self._mcap_index = cached
        return cached or None

    def _mcap_file(self) -> Path | None:
        """The one MCAP file the backend reads, when it reads it as-is (see ``mcap_index``)."""
        return None

    def _close_index(self) -> None:
        index = getattr(self, "_mcap_index", None)
        if index:
            index.close()
        self._mcap_index = False

    def __enter__(self) -> Log:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics_of_type(self, *msgtypes: str) -> list[str]:
        """Names of topics whose type is one of ``msgtypes``, sorted."""
        return sorted(t.name for t in self.topics.values() if t.msgtype in msgtypes)

    def header_stamp_ns(self, topic: str, raw: bytes | memoryview) -> int:
        """Header stamp of a message whose first field is ``std_msgs/Header``, read without deserializing.

        ROS1: uint32 seq, uint32 secs, uint32 nsecs. CDR: 4-byte encapsulation header (byte 1 = 1 for
        little-endian), int32 sec, uint32 nanosec. This makes the sync pass cheap: no pixel or point decode.
        """
        buf = bytes(raw[:16])
        try:
            if self.topics[topic].serialization == "ros1":
                secs, nsecs = struct.unpack_from("<II", buf, 4)
            else:
                endian = "<" if buf[1] & 1 else ">"  # CDR_LE = 0x0001, PL_CDR_LE = 0x0003
                secs, nsecs = struct.unpack_from(endian + "iI", buf, 4)
        except struct.error as err:
            raise LogError(f"message on {topic} is truncated ({len(raw)} bytes): the log is corrupt") from err
        return int(secs) * 1_000_000_000 + int(nsecs)


    def header_frame_id(self, topic: str, raw: bytes | memoryview) -> str:
        """Header frame_id read from the raw bytes (uint32 length + chars right after the stamp, both
        serializations; CDR counts the terminating NUL). Empty string when the bytes are too short."""
        ros1 = self.topics[topic].serialization == "ros1"
        head = bytes(raw[:16])
        if len(head) < 16:
            return ""
        endian = "<" if ros1 or head[1] & 1 else ">"
        (n,) = struct.unpack_from(endian + "I", head, 12)
        if n > 4096:
            return ""
        text = bytes(raw[16 : 16 + n]).decode("utf-8", errors="replace")
        return text if ros1 else text.rstrip("\x00")


class _RosbagsLog(Log):
    """Backend on rosbags' AnyReader (ROS1 bags, ROS2 bags, rosbag2-style MCAP)."""

    def __init__(self, path: Path, kind: str) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        store = Stores.ROS1_NOETIC if kind == "bag" else Stores.ROS2_HUMBLE
        self._reader = AnyReader([path], default_typestore=get_typestore(store))
        self._reader.open()
        try:
            self._setup(kind)
        except Exception:
            self._reader.close()
            raise

    def _setup(self, kind: str) -> None:
        reader = self._reader
        if kind == "bag":
            self.fmt = "ros1-bag"
        elif kind == "dir":
            self.fmt = "ros2-mcap" if any(self.path.glob("*.mcap")) else "ros2-db3"
        else:
            self.fmt = "mcap-ros2" if kind == "mcap" else "ros2-db3"
        ser = "cdr" if reader.is2 else "ros1"
        self._conns: dict[str, list[Any]] = {}
        for conn in reader.connections:
            self._conns.setdefault(conn.topic, []).append(conn)
        self.topics = {
            name: TopicInfo(name, conns[0].msgtype, sum(c.msgcount for c in conns), ser)
            for name, conns in self._conns.items()
        }
        self.start_ns = reader.start_time if reader.message_count else 0
        self.end_ns = reader.end_time if reader.message_count else 0
        # one storage file: its messages come in log-time order, so a time range is a slice of the stream
        # (a folder of several files is read file after file)
        storages = getattr(getattr(reader.readers[0], "storage", None), "storages", None) if len(reader.readers) == 1 else None
        self.time_range_reads = len(reader.readers) == 1 and (kind == "bag" or storages is None or len(storages) == 1)

    def raw_messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes | memoryview]]:
        conns = [c for t in topics for c in self._conns.get(t, [])]
        if not conns:
            return
        for conn, log_time, raw in self._reader.messages(connections=conns):
            yield conn.topic, log_time, raw

    def raw_messages_between(self, topics: Iterable[str], start_ns: int, stop_ns: int) -> Iterator[tuple[str, int, bytes | memoryview]]:
        conns = [c for t in topics for c in self._conns.get(t, [])]
        if not conns:
            return
        for conn, log_time, raw in self._reader.messages(connections=conns, start=start_ns, stop=stop_ns):
            yield conn.topic, log_time, raw

    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        try:
            return self._reader.deserialize(raw, self.topics[topic].msgtype)
        except Exception as err:  # rosbags raises AnyReaderError, but also struct/index errors on bad bytes
            raise LogError(f"cannot decode a message on {topic} ({err}): the log is corrupt") from err

    def _mcap_file(self) -> Path | None:
        """A bare .mcap, or a bag folder with one uncompressed .mcap storage file (rosbags reads several one
        after the other and inflates per-message compression: not what the index addresses)."""
        if self.fmt == "mcap-ros2":
            return self.path
        if self.fmt != "ros2-mcap" or len(self._reader.readers) != 1:
            return None
        from rosbags.rosbag2.storage_mcap import McapReader

        storage = getattr(self._reader.readers[0], "storage", None)
        storages = getattr(storage, "storages", [])
        if len(storages) != 1 or not isinstance(storages[0], McapReader) or self._reader.readers[0].compression_mode:
            return None
        return Path(storages[0].path)

    def close(self) -> None:
        self._close_index()
        if self._reader.stack:
            self._reader.close()


class _McapLog(Log):
    """Backend on the mcap reader with the ROS1/ROS2 decoders (bare MCAP rosbags refuses)."""

    def __init__(self, path: Path) -> None:
        from mcap.reader import make_reader
        from mcap_ros1.decoder import DecoderFactory as Ros1Factory
        from mcap_ros2.decoder import DecoderFactory as Ros2Factory

        self.path = path
        self._file = path.open("rb")
        self._factories = [Ros1Factory(), Ros2Factory()]
        self._decoders: dict[str, Any] = {}
        try:
            self._reader = make_reader(self._file)
            header = self._reader.get_header()
            summary = self._reader.get_summary()
        except Exception as err:
            self._file.close()
            raise LogError(f"{path} is a corrupt MCAP file ({err}): re-record or repair it (mcap recover)") from err
        if summary is None:
            self._file.close()
            raise LogError(f"{path} has no MCAP summary section: run `mcap recover` on it and pass the result")
        self.fmt = "mcap-ros1" if header.profile == "ros1" else "mcap-ros2"
        self._summary = summary
        self._schemas = summary.schemas
        self._channels = summary.channels
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self.topics = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            msgtype = normalize_msgtype(schema.name) if schema else ""
            ser = "ros1" if ch.message_encoding == "ros1" else "cdr"
            prev = self.topics.get(ch.topic)
            count = counts.get(cid, 0) + (prev.count if prev else 0)
            self.topics[ch.topic] = TopicInfo(ch.topic, msgtype, count, ser)
        stats = summary.statistics
        self.start_ns = int(stats.message_start_time) if stats else 0
        self.end_ns = int(stats.message_end_time) if stats else 0

    def raw_messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes | memoryview]]:
        wanted = [t for t in topics if t in self.topics]
        if not wanted:
            return
        for _schema, channel, message in self._reader.iter_messages(topics=wanted, log_time_order=True):
            yield channel.topic, message.log_time, message.data

    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        decoder = self._decoders.get(topic)
        if decoder is None:
            channel = next(c for c in self._channels.values() if c.topic == topic)
            schema = self._schemas.get(channel.schema_id)
            for factory in self._factories:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is not None:
                    break
            if decoder is None:
                raise LogError(f"no decoder for encoding {channel.message_encoding!r} on {topic}: only ROS1/ROS2 MCAP is supported")
            self._decoders[topic] = decoder
        try:
            return decoder(bytes(raw))
        except Exception as err:
            raise LogError(f"cannot decode a message on {topic} ({err}): the log is corrupt") from err

    def _mcap_file(self) -> Path | None:
        return self.path

    def close(self) -> None:
        self._close_index()
        self._file.close()


def open_log(path: str | Path) -> Log:
    """Open a ROS1 bag, ROS2 bag folder, bare ``.db3`` or bare ``.mcap`` (ROS1 or ROS2 messages).

    Raises LogError (unknown or corrupt file) with the fix in the message.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path} does not exist: check the path")
    kind = _sniff(path)
    if kind == "bag" and path.suffix != ".bag":
        raise LogError(f"{path} is a ROS1 bag without the .bag suffix: rename it to {path.stem}.bag")
    if kind in ("mcap", "db3") and path.suffix != f".{kind}":
        raise LogError(f"{path} is a {kind.upper()} file without the .{kind} suffix: rename it to {path.stem}.{kind}")
    from rosbags.highlevel import AnyReaderError

    try:
        return _RosbagsLog(path, kind)
    except (AnyReaderError, Exception) as err:
        if kind == "mcap":
            # rosbags reads only rosbag2-style MCAP (ros2 profile); everything else goes to the mcap decoders.
            return _McapLog(path)
        if isinstance(err, LogError):
            raise
        fix = "run `rosbag reindex` on it" if kind == "bag" else "re-record or repair it"
        raise LogError(f"cannot open {path} ({err}): the log is corrupt or truncated; {fix}") from err
