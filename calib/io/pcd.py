"""A small PCD reader (ascii, binary, binary_compressed) for the evaluation adapters.

Belongs in calib/io (it reads files); it lives here until the lead moves it. numpy only, no open3d:
open3d's legacy reader drops the intensity field, which the classical baseline and the network need.

binary_compressed (PCL) stores, after the header, two uint32 (compressed size, uncompressed size) and an
LZF stream of the points laid out field by field (all x, then all y, ...), not point by point.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.io.pointcloud import finite_rows

_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
          ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def lzf_decompress(data: bytes, out_len: int) -> bytes:
    """Decompress an LZF stream (liblzf format, as PCL writes it) into exactly ``out_len`` bytes."""
    out = bytearray(out_len)
    i = o = 0
    n = len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            run = ctrl + 1
            if o + run > out_len or i + run > n:
                raise InputError("corrupt LZF data in PCD file: literal run past the end; re-export the cloud")
            out[o:o + run] = data[i:i + run]
            i += run
            o += run
        else:  # back reference: length (ctrl >> 5) + 2, extended by one byte when 7
            length = ctrl >> 5
            if length == 7:
                length += data[i]
                i += 1
            ref = o - ((ctrl & 0x1F) << 8) - data[i] - 1
            i += 1
            length += 2
            if ref < 0 or o + length > out_len:
                raise InputError("corrupt LZF data in PCD file: bad back reference; re-export the cloud")
            for k in range(length):  # byte by byte: the source may overlap the destination
                out[o + k] = out[ref + k]
            o += length
    if o != out_len:
        raise InputError(f"corrupt LZF data in PCD file: got {o} bytes, header says {out_len}")
    return bytes(out)


def _parse_header(raw: bytes, path: Path) -> tuple[dict, int]:
    header: dict = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{path}: PCD header has no DATA line; is this a PCD file?")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            return header, pos


def read_pcd(path: str | Path) -> dict[str, np.ndarray]:
    """Read a PCD file into ``{field name: (N,) or (N, count) array}``; points with NaN x/y/z are kept."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read PCD file {path}: {err.strerror}; check the path") from err
    h, pos = _parse_header(raw, path)
    try:
        names = h["FIELDS"]
        sizes = [int(s) for s in h["SIZE"]]
        types = h["TYPE"]
        counts = [int(c) for c in h.get("COUNT", ["1"] * len(names))]
        npts = int(h.get("POINTS", [int(h["WIDTH"][0]) * int(h.get("HEIGHT", ["1"])[0])])[0])
        kind = h["DATA"][0].lower()
        dtypes = [np.dtype("<" + _TYPES[(t.upper(), s)]) for t, s in zip(types, sizes)]
    except (KeyError, ValueError, IndexError) as err:
        raise InputError(f"{path}: malformed PCD header ({err}); re-export the cloud") from err
    fields: dict[str, np.ndarray] = {}
    if kind == "ascii":
        table = np.loadtxt(raw[pos:].decode("ascii").splitlines(), dtype=np.float64, ndmin=2)
        col = 0
        for name, dt, c in zip(names, dtypes, counts):
            fields[name] = table[:npts, col:col + c].astype(dt).squeeze(axis=1) if c == 1 else \
                table[:npts, col:col + c].astype(dt)
            col += c
    elif kind == "binary":
        dt = np.dtype([(f"f{i}", d, (c,)) for i, (d, c) in enumerate(zip(dtypes, counts))])
        arr = np.frombuffer(raw, dtype=dt, count=npts, offset=pos)
        for i, (name, c) in enumerate(zip(names, counts)):
            fields[name] = arr[f"f{i}"][:, 0].copy() if c == 1 else arr[f"f{i}"].copy()
    elif kind == "binary_compressed":
        csize, usize = np.frombuffer(raw, dtype="<u4", count=2, offset=pos)
        buf = lzf_decompress(raw[pos + 8:pos + 8 + int(csize)], int(usize))
        off = 0
        for name, d, c in zip(names, dtypes, counts):  # column-major: each field's values are contiguous
            a = np.frombuffer(buf, dtype=d, count=npts * c, offset=off).reshape(npts, c)
            fields[name] = a[:, 0].copy() if c == 1 else a.copy()
            off += npts * c * d.itemsize
    else:
        raise InputError(f"{path}: PCD DATA {kind!r} is not supported; use ascii, binary or binary_compressed")
    for axis in "xyz":
        if axis not in fields:
            raise InputError(f"{path}: PCD has no {axis!r} field (fields: {' '.join(names)})")
    return fields


def read_pcd_xyzi(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """xyz (N, 3) float32 (finite points only) and intensity (N,) float32 or None."""
    f = read_pcd(path)
    xyz = np.stack([f["x"], f["y"], f["z"]], axis=1).astype(np.float32)
    inten = next((f[k] for k in ("intensity", "reflectivity", "i") if k in f), None)
    ok = finite_rows(xyz)
    return xyz[ok], (None if inten is None else np.asarray(inten, dtype=np.float32)[ok])
