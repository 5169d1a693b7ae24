"""Adapters and the PCD reader on files written here (KITTI layout, frames.json, PCD in all three encodings)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calib.errors import InputError
from calib.evaluate.data import parse_data, read_kitti_calib
from calib.io.pcd import lzf_decompress, read_pcd_xyzi


def lzf_compress(data: bytes) -> bytes:
    """A small greedy LZF encoder (liblzf format) so the decoder meets real back references."""
    out, lit, i, n, table = bytearray(), bytearray(), 0, len(data), {}

    def flush():
        for k in range(0, len(lit), 32):
            chunk = lit[k:k + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        lit.clear()

    while i < n:
        key = data[i:i + 3]
        ref = table.get(key) if len(key) == 3 else None
        table[key] = i
        if ref is not None and 0 < i - ref <= 8192:
            length = 3
            while i + length < n and length < 264 and data[ref + length] == data[i + length]:
                length += 1
            flush()
            off, ln = i - ref - 1, length - 2
            if ln < 7:
                out.append((ln << 5) | (off >> 8))
            else:
                out.extend([(7 << 5) | (off >> 8), ln - 7])
            out.append(off & 0xFF)
            i += length
        else:
            lit.append(data[i])
            i += 1
    flush()
    return bytes(out)


def test_lzf_roundtrip_with_long_and_overlapping_references():
    rng = np.random.default_rng(0)
    data = bytes(rng.integers(0, 4, 3000, dtype=np.uint8)) + b"\x07" * 500 + bytes(range(256)) * 3
    comp = lzf_compress(data)
    assert len(comp) < 0.6 * len(data)  # back references were used (the 0x07 run: overlapping, long)
    assert lzf_decompress(comp, len(data)) == data
    with pytest.raises(InputError):
        lzf_decompress(comp, len(data) + 1)


def _header(fields, sizes, types, n, kind):
    return (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
            f"TYPE {' '.join(types)}\nCOUNT {' '.join('1' for _ in fields)}\nWIDTH {n}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {kind}\n").encode()


@pytest.mark.parametrize("kind", ["ascii", "binary", "binary_compressed"])
def test_pcd_reader(tmp_path, kind):
    rng = np.random.default_rng(1)
    n = 500
    xyz = rng.uniform(-50, 50, (n, 3)).astype(np.float32)
    xyz[7] = np.nan  # dropped
    inten = rng.integers(0, 255, n).astype(np.float32)
    ring = rng.integers(0, 64, n).astype(np.uint16)
    fields, sizes, types = ["x", "y", "z", "intensity", "ring"], [4, 4, 4, 4, 2], ["F", "F", "F", "F", "U"]
    head = _header(fields, sizes, types, n, kind)
    if kind == "ascii":
        body = "\n".join(f"{a:.9g} {b:.9g} {c:.9g} {d:g} {r}" for (a, b, c), d, r in zip(xyz, inten, ring)).encode()
    else:
        dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("ring", "<u2")])
        rec = np.zeros(n, dt)
        rec["x"], rec["y"], rec["z"], rec["intensity"], rec["ring"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], inten, ring
        if kind == "binary":
            body = rec.tobytes()
        else:  # PCL lays the columns out one after another, then LZF
            raw = b"".join(rec[f].tobytes() for f in fields)
            comp = lzf_compress(raw)
            body = np.array([len(comp), len(raw)], "<u4").tobytes() + comp
    p = tmp_path / f"c_{kind}.pcd"
    p.write_bytes(head + body)
    got, gi = read_pcd_xyzi(p)
    keep = np.ones(n, bool)
    keep[7] = False
    assert got.shape == (n - 1, 3)
    np.testing.assert_allclose(got, xyz[keep], rtol=1e-6)
    np.testing.assert_array_equal(gi, inten[keep])


def _write_kitti(root, T_velo_cam0, P2):
    seq = root / "sequences" / "09"
    (seq / "velodyne").mkdir(parents=True)
    (seq / "image_2").mkdir()
    P0 = np.hstack([P2[:, :3], np.zeros((3, 1))])
    lines = [f"P0: {' '.join(map(str, P0.ravel()))}", f"P2: {' '.join(map(str, P2.ravel()))}",
             f"Tr: {' '.join(map(str, T_velo_cam0[:3].ravel()))}"]
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    for i in range(3):
        np.random.default_rng(i).random((100, 4)).astype("<f4").tofile(seq / "velodyne" / f"{i:06d}.bin")
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), np.full((37, 124, 3), 80, np.uint8))
    return seq


def test_kitti_adapter(tmp_path):
    Tr = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.2], [1, 0, 0, -0.3], [0, 0, 0, 1]], float)
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    P2 = K @ np.hstack([np.eye(3), np.array([[0.06], [0.0], [0.0]])])  # camera 2 is 6 cm off camera 0
    _write_kitti(tmp_path, Tr, P2)
    K2, T = read_kitti_calib(tmp_path / "sequences" / "09" / "calib.txt")
    np.testing.assert_allclose(K2, K)
    np.testing.assert_allclose(T[:3, 3], Tr[:3, 3] + [0.06, 0, 0])
    refs = parse_data(f"kitti:{tmp_path}@09")
    assert [r.key for r in refs] == ["kitti/09/000000", "kitti/09/000001", "kitti/09/000002"]
    s = refs[1].load()
    assert s.xyz.shape == (100, 3) and s.camera.width == 124 and s.group == "kitti/09"
    with pytest.raises(InputError, match="no KITTI"):
        parse_data(f"kitti:{tmp_path}@05")


def test_frames_adapter_and_groups(tmp_path):
    T = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.2], [1, 0, 0, -0.3], [0, 0, 0, 1]], float)
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((20, 30, 3), np.uint8))
    np.random.default_rng(0).random((50, 5)).astype("<f4").tofile(tmp_path / "a.bin")
    entry = {"source": "rig", "frame_id": "0", "points": "a.bin", "points_format": "nuscenes_bin_xyzir",
             "image": "a.png", "image_size": [30, 20], "K": [[20, 0, 15], [0, 20, 10], [0, 0, 1]],
             "dist": [0.1, 0, 0, 0], "T_lidar_to_cam": T.tolist()}
    other = dict(entry, frame_id="1", T_lidar_to_cam=(T + np.diag([0, 0, 0, 0])).tolist())
    moved = dict(entry, frame_id="2", T_lidar_to_cam=(T + np.array([[0, 0, 0, 0.5]] + [[0] * 4] * 3)).tolist())
    (tmp_path / "frames.json").write_text(json.dumps([entry, other, moved]))
    samples = [r.load() for r in parse_data(f"frames:{tmp_path / 'frames.json'}")]
    assert samples[0].key == "rig/0" and samples[0].camera.distortion_model == "plumb_bob"
    assert samples[0].xyz.shape == (50, 3) and samples[0].intensity.shape == (50,)
    assert samples[0].group == samples[1].group != samples[2].group  # same extrinsic, same group
    (tmp_path / "frames.json").write_text(json.dumps([dict(entry, image_size=[31, 20])]))
    with pytest.raises(InputError, match="image_size"):
        parse_data(f"frames:{tmp_path / 'frames.json'}")[0].load()
    with pytest.raises(InputError):
        parse_data("bogus:1")


def test_nuscenes_without_devkit_names_the_fix(tmp_path):
    try:
        import nuscenes  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match="nuscenes-devkit"):
            parse_data(f"nuscenes:{tmp_path}")
    else:
        pytest.skip("nuscenes-devkit is installed; the missing-devkit message cannot be provoked")
