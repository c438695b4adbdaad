"""Read and write point clouds as PLY (ASCII, binary little- and big-endian).

Only the ``vertex`` element is read into arrays; other elements (faces, ...) before it
are skipped when they have fixed-size properties, and anything after it is ignored.
H3D/HID clouds carry ``x y z`` plus ``radius`` and ``confidence``; the first of those is
believed to be the return intensity, hence :data:`INTENSITY_FIELDS`' order.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from scenarios.atomic import atomic_path

PLY_TYPES: dict[str, str] = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
"""PLY scalar type names -> numpy type codes (without byte order)."""

_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
                 "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip

INTENSITY_FIELDS = ("intensity", "reflectance", "reflectivity", "remission", "radius")
"""Fields tried, in order, as intensity by ``read_points(..., intensity_field="auto")``."""


class PlyError(ValueError):
    """A PLY file is malformed, truncated or lacks a needed field."""


def _parse_header(f, path: Path):
    first = f.readline()
    if first.strip() != b"ply":
        raise PlyError(f"{path}: not a PLY file (first line {first[:20]!r}, expected b'ply')")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str | None, str]]]] = []
    while True:
        line = f.readline()
        if not line:
            raise PlyError(f"{path}: truncated header (no 'end_header')")
        words = line.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            if len(words) < 2 or words[1] not in (
                "ascii",
                "binary_little_endian",
                "binary_big_endian",
            ):
                raise PlyError(f"{path}: unknown format line {line.strip()!r}")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise PlyError(f"{path}: bad element line {line.strip()!r}")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise PlyError(f"{path}: property before any element")
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], words[2], words[3]))
            elif len(words) == 3 and words[1] in PLY_TYPES:
                elements[-1][2].append((words[2], None, words[1]))
            else:
                raise PlyError(f"{path}: bad property line {line.strip()!r}")
        else:
            raise PlyError(f"{path}: unknown header line {line.strip()!r}")
    if fmt is None:
        raise PlyError(f"{path}: header has no 'format' line")
    return fmt, elements


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Read the vertex element of a PLY file.

    Returns:
        property name -> ``(N,)`` array (dtype as stored, native byte order).

    Raises:
        FileNotFoundError: no such file.
        PlyError: malformed header, no vertex element, truncated data.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no PLY file at {path}")
    with open(path, "rb") as f:
        fmt, elements = _parse_header(f, path)
        names = [e[0] for e in elements]
        if "vertex" not in names:
            raise PlyError(f"{path}: no 'vertex' element (elements: {names})")
        k = names.index("vertex")
        if any(lt is not None for e in elements[: k + 1] for _, lt, _ in e[2]):
            raise PlyError(f"{path}: list properties before/in 'vertex' are not supported")
        order = ">" if fmt == "binary_big_endian" else "<"
        if fmt == "ascii":
            skip = sum(e[1] for e in elements[:k])
            for _ in range(skip):
                if not f.readline():
                    raise PlyError(f"{path}: truncated before the vertex element")
            props, count = elements[k][2], elements[k][1]
            try:
                table = np.loadtxt(
                    f, dtype=np.float64, max_rows=count, usecols=range(len(props)), ndmin=2
                )
            except ValueError as e:
                raise PlyError(f"{path}: bad ASCII vertex data: {e}") from None
            if count == 0:
                table = np.zeros((0, len(props)))
            if table.shape[0] < count:
                raise PlyError(f"{path}: truncated: {table.shape[0]} of {count} vertices present")
            return {name: table[:, j].astype(PLY_TYPES[t]) for j, (name, _, t) in enumerate(props)}
        for _, count, props in elements[:k]:
            dt = np.dtype([(n, order + PLY_TYPES[t]) for n, _, t in props])
            f.seek(dt.itemsize * count, os.SEEK_CUR)
        props, count = elements[k][2], elements[k][1]
        dt = np.dtype([(n, order + PLY_TYPES[t]) for n, _, t in props])
        left = os.fstat(f.fileno()).st_size - f.tell()
        if dt.itemsize * count > left:  # checked first: a huge count must not allocate
            raise PlyError(
                f"{path}: truncated: {max(left, 0)} bytes of vertex data, expected "
                f"{dt.itemsize * count} ({count} vertices x {dt.itemsize} bytes)"
            )
        data = f.read(dt.itemsize * count)
        if len(data) < dt.itemsize * count:
            raise PlyError(
                f"{path}: truncated: {len(data)} bytes of vertex data, expected "
                f"{dt.itemsize * count} ({count} vertices x {dt.itemsize} bytes)"
            )
        arr = np.frombuffer(data, dtype=dt, count=count)
        return {n: arr[n].astype(arr[n].dtype.newbyteorder("=")) for n, _, _ in props}


def read_points(path: str | Path, intensity_field: str | None = "auto") -> np.ndarray:
    """Read a PLY cloud as ``(N, 4)`` float32 ``[x, y, z, intensity]``.

    Args:
        path: the file.
        intensity_field: the field to use as intensity; "auto" takes the first present
            of :data:`INTENSITY_FIELDS`; None uses 0 for every point.

    Raises:
        PlyError: no x/y/z, or the intensity field is missing.
    """
    fields = read_ply(path)
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise PlyError(f"{path}: no {'/'.join(missing)} field(s); fields are {sorted(fields)}")
    n = len(fields["x"])
    out = np.zeros((n, 4), np.float32)
    for j, c in enumerate("xyz"):
        out[:, j] = fields[c]
    if intensity_field == "auto":
        intensity_field = next((f for f in INTENSITY_FIELDS if f in fields), None)
        if intensity_field is None:
            raise PlyError(
                f"{path}: none of {list(INTENSITY_FIELDS)} present (fields {sorted(fields)}); "
                "pass intensity_field=<name>, or None for zero intensity"
            )
    if intensity_field is not None:
        if intensity_field not in fields:
            raise PlyError(f"{path}: no field {intensity_field!r}; fields are {sorted(fields)}")
        out[:, 3] = fields[intensity_field]
    return out


def write_ply(path: str | Path, fields: dict[str, np.ndarray], binary: bool = True) -> None:
    """Write a vertex-only PLY atomically (temporary file, then ``os.replace``).

    Args:
        path: destination.
        fields: property name -> ``(N,)`` array; all the same length; dtypes must map to
            PLY scalar types (int8..uint32, float32, float64; int64 is written as int32
            if it fits, float16 as float32).
        binary: binary little-endian if True, else ASCII.
    """
    if not fields:
        raise ValueError("write_ply needs at least one field")
    cols: dict[str, np.ndarray] = {}
    n = None
    for name, a in fields.items():
        a = np.asarray(a)
        if a.ndim != 1:
            raise ValueError(f"field {name!r} must be 1-D, got shape {a.shape}")
        if n is not None and len(a) != n:
            raise ValueError(f"field {name!r} has {len(a)} values, others {n}")
        n = len(a)
        if a.dtype == np.int64 or a.dtype == np.uint64:
            info = np.iinfo(np.int32)
            if len(a) and (a.min() < info.min or a.max() > info.max):
                raise ValueError(f"field {name!r} does not fit int32")
            a = a.astype(np.int32)
        elif a.dtype == np.float16:
            a = a.astype(np.float32)
        elif a.dtype == np.bool_:
            a = a.astype(np.uint8)
        code = a.dtype.str[1:]
        if code not in _NUMPY_TO_PLY:
            raise ValueError(f"field {name!r} has dtype {a.dtype} with no PLY type")
        if not name.isidentifier():
            raise ValueError(f"field name {name!r} is not a plain identifier")
        cols[name] = a
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    header += [f"element vertex {n}"]
    header += [f"property {_NUMPY_TO_PLY[a.dtype.str[1:]]} {k}" for k, a in cols.items()]
    header += ["end_header"]
    with atomic_path(path, fsync=False) as tmp, open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        if binary:
            dt = np.dtype([(k, "<" + a.dtype.str[1:]) for k, a in cols.items()])
            rec = np.empty(n, dtype=dt)
            for k, a in cols.items():
                rec[k] = a
            f.write(rec.tobytes())
        else:
            digits = {"f4": "%.9g", "f8": "%.17g"}  # enough to round-trip exactly
            fmts = [digits.get(a.dtype.str[1:], "%d") for a in cols.values()]
            table = np.column_stack([a.astype(np.float64) for a in cols.values()])
            np.savetxt(f, table, fmt=fmts, delimiter=" ")
