"""Read one MCAP file through its chunk and message indexes: header stamps and single messages without
inflating whole chunks.

Why: the readers behind ``Log.raw_messages`` decompress every chunk of a topic and build a Python object
(and a copy) per message. ``plan_sync`` needs only the 16 header bytes of each message and ``iter_frames``
only the ~80 chosen pairs of a log of thousands. The message index (uncompressed, right after each chunk)
gives every message's log time and its offset in the decompressed chunk, so a chunk is decompressed as a
stream only up to the last byte wanted (a scan's header sits at the start of its record; its points, at
the end of the chunk, are never inflated) and chunks without wanted messages are never read.

Order: both readers behind Log (rosbags' McapReader, mcap's SeekingReader with ``log_time_order``) yield
messages in (log time, chunk offset, position in chunk) order, and so do ``refs`` here, so the k-th ref of
a topic is the k-th message ``raw_messages`` yields for it. Whatever the indexes cannot vouch for (no
chunk index, a chunk without message index, a count that differs from the log's, a record that is not the
indexed message, an unknown compression) raises IndexMismatch, and the caller streams as before.
"""

from __future__ import annotations

import struct
import zlib
from collections import OrderedDict
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import numpy as np

_MESSAGE_OP = 0x05
_INDEX_OP = 0x07
_RECORD_HEAD = 31  # opcode u8, length u64, channel_id u16, sequence u32, log_time u64, publish_time u64
_FIRST_READ, _READ_SIZE = 1 << 13, 1 << 20  # compressed bytes read at a time: 8 KiB first, doubling to 1 MiB
_CURSORS = 4  # decompressed chunk prefixes kept (a pair's image, scan and neighbour scan span 1-3 chunks)


class IndexMismatch(Exception):
    """The indexes cannot say exactly what the streaming readers would yield: stream instead."""


class Ref(NamedTuple):
    """Where one message is; sorts in the readers' order (log time, chunk offset, record offset)."""

    log_ns: int
    chunk_offset: int
    offset: int  # of the message record in the decompressed chunk
    chunk: int  # position in McapIndex.chunks


class _Source:
    """A bounded reader over the compressed bytes of one chunk, with its own file position (several
    chunks can be open at once on one file)."""

    def __init__(self, f: BinaryIO, start: int, size: int, stats: dict[str, int]) -> None:
        self.f, self.pos, self.end, self.stats = f, start, start + size, stats
        self.step = _FIRST_READ

    def read(self, n: int = -1) -> bytes:
        """Up to ``n`` bytes; the first reads are short and grow, so a header near the start of a chunk
        costs a few KiB of file, not the chunk."""
        n = self.end - self.pos if n is None or n < 0 else min(n, self.end - self.pos)
        n, self.step = min(n, self.step), min(2 * self.step, _READ_SIZE)
        if n <= 0:
            return b""
        self.f.seek(self.pos)
        data = self.f.read(n)
        self.pos += len(data)
        self.stats["bytes_read"] += len(data)
        return data


class _Cursor:
    """The decompressed prefix of one chunk, extended on demand (never inflates past what was asked)."""

    def __init__(self, f: BinaryIO, chunk: Any, stats: dict[str, int]) -> None:
        head_size = 9 + 28 + 4 + len(chunk.compression) + 8
        f.seek(chunk.chunk_start_offset)
        head = f.read(head_size)
        if len(head) < head_size or head[0] != 0x06:
            raise IndexMismatch(f"no chunk record at {chunk.chunk_start_offset}")
        usize, crc, n = struct.unpack_from("<QII", head, 25)
        (records,) = struct.unpack_from("<Q", head, head_size - 8)
        if (usize, n, head[41 : 41 + n].decode("utf-8", "replace"), records) != (
                chunk.uncompressed_size, len(chunk.compression), chunk.compression, chunk.compressed_size):
            raise IndexMismatch(f"the chunk at {chunk.chunk_start_offset} is not the one indexed")
        self.src, self.stats = _Source(f, chunk.chunk_start_offset + head_size, chunk.compressed_size, stats), stats
        self.size, self.crc = chunk.uncompressed_size, crc
        self.buf = bytearray()
        self.checked = False
        self.compression = chunk.compression
        if chunk.compression == "zstd":
            import zstandard  # what mcap's own reader uses

            self._zstd = zstandard.ZstdDecompressor().stream_reader(self.src, read_size=_READ_SIZE)
        elif chunk.compression == "lz4":
            import lz4.frame

            self._lz4 = lz4.frame.LZ4FrameDecompressor()
        elif chunk.compression:
            raise IndexMismatch(f"unknown chunk compression {chunk.compression!r}")
        stats["chunks_opened"] += 1

    def upto(self, end: int) -> bytearray:
        """The prefix, at least ``end`` bytes long (or the whole chunk)."""
        end = min(end, self.size)
        while len(self.buf) < end:
            try:
                if self.compression == "zstd":
                    got = self._zstd.read(end - len(self.buf))
                elif self.compression == "lz4":
                    piece = self.src.read(_READ_SIZE)
                    got = self._lz4.decompress(piece) if piece else b""
                    if piece and not got:
                        continue  # inside an lz4 block: more input before any output
                else:
                    got = self.src.read(end - len(self.buf))
            except Exception as err:  # noqa: BLE001 - a corrupt chunk: streaming reports it in its own words
                raise IndexMismatch(f"cannot inflate the chunk ({err})") from err
            if not got:
                raise IndexMismatch("chunk ends before its indexed messages")
            self.buf += got
            self.stats["bytes_inflated"] += len(got)
        return self.buf

    def check(self) -> None:
        """Inflate the whole chunk and check its CRC (what rosbags' reader does for every chunk it reads)."""
        if not self.checked:
            self.upto(self.size)
            if self.crc and zlib.crc32(self.buf) != self.crc:
                raise IndexMismatch("chunk checksum mismatch")
            self.checked = True


class McapIndex:
    """The chunk index of one MCAP file and the message index of its chunks, read on demand.

    ``stats`` counts chunks opened for decompression, chunk bytes read from the file, bytes inflated and
    message-index reads, so tests and the benchmark can see what was skipped. Raises IndexMismatch when
    the file has no chunk index. ``summary``: the file's mcap Summary when the caller has read it already.
    """

    def __init__(self, path: str | Path, summary: Any | None = None) -> None:
        self.path = Path(path)
        self._file = self.path.open("rb")
        try:
            if summary is None:
                from mcap.reader import make_reader

                summary = make_reader(self._file).get_summary()
            if summary is None or not summary.chunk_indexes:
                raise IndexMismatch("no chunk index")
        except Exception:
            self._file.close()
            raise
        self.chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        self._starts = np.array([c.message_start_time for c in self.chunks], dtype=np.int64)
        self._ends = np.array([c.message_end_time for c in self.chunks], dtype=np.int64)
        self.channels: dict[str, set[int]] = {}
        for cid, ch in summary.channels.items():
            self.channels.setdefault(ch.topic, set()).add(cid)
        self._message_index: dict[int, dict[int, list[tuple[int, int]]]] = {}
        self._cursors: OrderedDict[int, _Cursor] = OrderedDict()
        self.stats = {"chunks_opened": 0, "bytes_read": 0, "bytes_inflated": 0, "index_reads": 0}

    def close(self) -> None:
        self._cursors.clear()
        self._file.close()

    # --- the message index ------------------------------------------------------------------------
    def _entries(self, i: int) -> dict[int, list[tuple[int, int]]]:
        """``channel id -> [(log_ns, offset)]`` of chunk ``i`` (one read of the chunk's message index)."""
        got = self._message_index.get(i)
        if got is not None:
            return got
        chunk = self.chunks[i]
        base = chunk.chunk_start_offset + chunk.chunk_length
        self._file.seek(base)
        block = self._file.read(chunk.message_index_length)
        self.stats["index_reads"] += 1
        got = {}
        for cid, offset in chunk.message_index_offsets.items():
            pos = offset - base
            if pos < 0 or pos + 15 > len(block) or block[pos] != _INDEX_OP:
                raise IndexMismatch(f"bad message index in the chunk at {chunk.chunk_start_offset}")
            (rec_cid, n) = struct.unpack_from("<HI", block, pos + 9)
            if rec_cid != cid or pos + 15 + n > len(block):
                raise IndexMismatch(f"bad message index in the chunk at {chunk.chunk_start_offset}")
            flat = np.frombuffer(block, dtype="<u8", count=n // 8, offset=pos + 15).reshape(-1, 2)
            got[cid] = [(int(t), int(o)) for t, o in flat]
        self._message_index[i] = got
        return got

    def _check_indexed(self, i: int) -> None:
        if not self.chunks[i].message_index_offsets:  # mcap's reader would scan it, rosbags' would skip it
            raise IndexMismatch(f"the chunk at {self.chunks[i].chunk_start_offset} has no message index")

    def refs(self, topic: str) -> list[Ref]:
        """Every message of ``topic``, in the readers' order (reads every chunk's message index)."""
        cids = self.channels.get(topic, set())
        out: list[Ref] = []
        for i, chunk in enumerate(self.chunks):
            self._check_indexed(i)
            if not cids.intersection(chunk.message_index_offsets):
                continue
            entries = self._entries(i)
            for cid in cids.intersection(entries):
                out.extend(Ref(t, chunk.chunk_start_offset, o, i) for t, o in entries[cid])
        out.sort()
        return out

    def ref_at(self, topic: str, seq: int, log_ns: np.ndarray) -> Ref:
        """The ``seq``-th message of ``topic``, given the log time of each of its messages in order.

        Only chunks whose time range holds ``log_ns[seq]`` are looked at (their message index only); ties
        in log time are told apart by rank, so the identity is exact.
        """
        t = int(log_ns[seq])
        rank = seq - int(np.searchsorted(log_ns, t, side="left"))  # log_ns is in log order: non-decreasing
        cids = self.channels.get(topic, set())
        same: list[Ref] = []
        for i in np.flatnonzero((self._starts <= t) & (self._ends >= t)):
            i = int(i)
            self._check_indexed(i)
            if not cids.intersection(self.chunks[i].message_index_offsets):
                continue
            entries = self._entries(i)
            off = self.chunks[i].chunk_start_offset
            same.extend(Ref(t, off, o, i) for cid in cids.intersection(entries) for lt, o in entries[cid] if lt == t)
        same.sort()
        if rank >= len(same):
            raise IndexMismatch(f"message {seq} of {topic} is not in the index")
        return same[rank]

    # --- reading messages -------------------------------------------------------------------------
    def _cursor(self, i: int) -> _Cursor:
        cur = self._cursors.get(i)
        if cur is None:
            cur = self._cursors[i] = _Cursor(self._file, self.chunks[i], self.stats)
            while len(self._cursors) > _CURSORS:
                self._cursors.popitem(last=False)
        else:
            self._cursors.move_to_end(i)
        return cur

    def _record(self, ref: Ref, cids: set[int], want: int | None) -> bytes:
        """The data of the message at ``ref`` (its first ``want`` bytes; all of it, from a CRC-checked chunk,
        for None), after checking that the record is the indexed message."""
        cur = self._cursor(ref.chunk)
        if want is None:
            cur.check()
        buf = cur.upto(ref.offset + _RECORD_HEAD)
        op, length, cid, _seq, log_ns = struct.unpack_from("<BQHIQ", buf, ref.offset)
        if op != _MESSAGE_OP or cid not in cids or log_ns != ref.log_ns or length < 22:
            raise IndexMismatch(f"the record at {ref.offset} of the chunk at {ref.chunk_offset} is not the indexed message")
        size = length - 22
        start = ref.offset + _RECORD_HEAD
        stop = start + (size if want is None else min(want, size))
        buf = cur.upto(stop)
        if len(buf) < stop:
            raise IndexMismatch("a message runs past the end of its chunk")
        with memoryview(buf) as view:
            return bytes(view[start:stop])  # one copy, as raw_messages consumers make

    def read(self, topic: str, ref: Ref) -> bytes:
        """The raw bytes of one message of ``topic``. Its chunk is inflated whole to check its CRC: a frame
        is never decoded from bytes the streaming reader would have refused."""
        return self._record(ref, self.channels.get(topic, set()), None)

    def heads(self, items: list[tuple[str, Ref]], n: int = 16) -> list[bytes]:
        """The first ``n`` bytes of each message (fewer for a shorter one), chunks visited in file order so
        each chunk is inflated once and only up to its last wanted header."""
        out: list[bytes] = [b""] * len(items)
        for j in sorted(range(len(items)), key=lambda j: (items[j][1].chunk_offset, items[j][1].offset)):
            topic, ref = items[j]
            out[j] = self._record(ref, self.channels.get(topic, set()), n)
        return out
