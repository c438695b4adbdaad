from __future__ import annotations

import numpy as np
import pytest

from sim.ply import PlyError, read_ply, read_points, write_ply


def fields(n: int = 50, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "x": rng.normal(size=n).astype(np.float32),
        "y": rng.normal(size=n).astype(np.float32),
        "z": rng.normal(size=n).astype(np.float64),
        "radius": rng.random(n).astype(np.float32),
        "confidence": rng.integers(0, 255, n).astype(np.uint8),
        "ring": rng.integers(0, 64, n).astype(np.int16),
    }


@pytest.mark.parametrize("binary", [True, False])
def test_round_trip(tmp_path, binary):
    f = fields()
    path = tmp_path / "c.ply"
    write_ply(path, f, binary=binary)
    back = read_ply(path)
    assert list(back) == list(f)
    for k in f:
        assert back[k].dtype == f[k].dtype
        np.testing.assert_array_equal(back[k], f[k])
    assert not list(tmp_path.glob("*.tmp"))


def big_endian_file(path, f: dict[str, np.ndarray]) -> None:
    names = {"f4": "float", "f8": "double", "u1": "uchar", "i2": "short"}
    header = ["ply", "format binary_big_endian 1.0", "comment made by hand"]
    header += ["element camera 2", "property float cx", "property float cy"]
    header += [f"element vertex {len(f['x'])}"]
    header += [f"property {names[a.dtype.str[1:]]} {k}" for k, a in f.items()]
    header += ["element face 0", "property list uchar int vertex_indices", "end_header"]
    dt = np.dtype([(k, ">" + a.dtype.str[1:]) for k, a in f.items()])
    rec = np.empty(len(f["x"]), dt)
    for k, a in f.items():
        rec[k] = a
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode())
        fh.write(np.zeros(4, ">f4").tobytes())  # the two cameras
        fh.write(rec.tobytes())


def test_big_endian_with_other_elements(tmp_path):
    f = fields(20)
    path = tmp_path / "be.ply"
    big_endian_file(path, f)
    back = read_ply(path)
    for k in f:
        np.testing.assert_array_equal(back[k], f[k])
        assert back[k].dtype.byteorder in ("=", "|")


def test_read_points_intensity_fields(tmp_path):
    f = fields(10)
    path = tmp_path / "h3d.ply"
    write_ply(path, f)
    pts = read_points(path)  # auto: H3D's "radius" is the intensity
    assert pts.shape == (10, 4) and pts.dtype == np.float32
    np.testing.assert_allclose(pts[:, 3], f["radius"])
    np.testing.assert_allclose(
        read_points(path, intensity_field="confidence")[:, 3], f["confidence"]
    )
    assert not read_points(path, intensity_field=None)[:, 3].any()
    with pytest.raises(PlyError, match="no field 'intensity'"):
        read_points(path, intensity_field="intensity")
    write_ply(tmp_path / "xyz.ply", {k: f[k] for k in "xyz"})
    with pytest.raises(PlyError, match="none of .*or None for zero intensity"):
        read_points(tmp_path / "xyz.ply")


def test_missing_xyz(tmp_path):
    path = tmp_path / "noz.ply"
    write_ply(path, {"x": np.zeros(3, np.float32), "y": np.zeros(3, np.float32)})
    with pytest.raises(PlyError, match="no z field"):
        read_points(path)


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_file(tmp_path, binary):
    path = tmp_path / "t.ply"
    write_ply(path, fields(100), binary=binary)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 200])
    with pytest.raises(PlyError, match="truncated"):
        read_ply(path)
    header_only = data[: data.index(b"end_header")]
    path.write_bytes(header_only)
    with pytest.raises(PlyError, match="truncated header"):
        read_ply(path)


def test_not_a_ply_and_missing_file(tmp_path):
    path = tmp_path / "x.ply"
    path.write_bytes(b"hello\n")
    with pytest.raises(PlyError, match="not a PLY file"):
        read_ply(path)
    with pytest.raises(FileNotFoundError):
        read_ply(tmp_path / "nope.ply")


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "keep.ply"
    write_ply(path, fields(5))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="has 4 values, others 5"):
        write_ply(path, {"x": np.zeros(5), "y": np.zeros(4)})
    with pytest.raises(ValueError, match="no PLY type"):
        write_ply(path, {"x": np.zeros(5, np.complex64)})
    assert path.read_bytes() == before
    assert not list(tmp_path.glob("*.tmp"))
