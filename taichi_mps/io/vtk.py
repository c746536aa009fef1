"""VTK XML PolyData (.vtp) particle snapshots and a .pvd time series for ParaView.

A small writer rather than a dependency: the format needed is one fixed layout (points,
one vertex cell per particle, point data arrays), written binary (base64, UInt64 headers)
so files stay compact, and :func:`read_vtp` parses it back for the tests.
"""
import base64
import os
import xml.etree.ElementTree as ET

import numpy as np

from .atomic import write_bytes, write_text

_TYPES = {np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64",
          np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}


def _array(name, arr, ncomp):
    arr = np.ascontiguousarray(arr)
    raw = arr.tobytes()
    blob = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return (f'<DataArray type="{_TYPES[arr.dtype]}" Name="{name}" NumberOfComponents="{ncomp}" '
            f'format="binary">{blob}</DataArray>')


def _pad3(a):
    if a.shape[1] == 3:
        return a
    return np.concatenate([a, np.zeros((len(a), 3 - a.shape[1]), a.dtype)], axis=1)


def write_vtp(path, x, fields: dict):
    """Write particles ``x`` (N, 2|3) with point data ``fields`` (name -> (N,) or (N, k))."""
    n = len(x)
    pts = _pad3(np.asarray(x))
    parts = ['<?xml version="1.0"?>',
             '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
             "<PolyData>", f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}">', "<PointData>"]
    for name, arr in fields.items():
        arr = np.asarray(arr)
        if arr.ndim == 2 and arr.shape[1] == 2:
            arr = _pad3(arr)  # ParaView draws vectors with 3 components
        parts.append(_array(name, arr, 1 if arr.ndim == 1 else arr.shape[1]))
    parts += ["</PointData>", "<Points>", _array("Points", pts, 3), "</Points>", "<Verts>",
              _array("connectivity", np.arange(n, dtype=np.int64), 1),
              _array("offsets", np.arange(1, n + 1, dtype=np.int64), 1),
              "</Verts>", "</Piece>", "</PolyData>", "</VTKFile>"]
    write_bytes(path, ("\n".join(parts) + "\n").encode("ascii"))


class VTKError(ValueError):
    """A snapshot or collection file that cannot be read (names the file and why)."""


def read_vtp(path) -> dict:
    """Read a file written by :func:`write_vtp`: {"Points": (N,3), name: array, ...};
    raises :class:`VTKError` on a truncated or foreign file."""
    try:
        root = ET.parse(path).getroot()
        out = {}
        for da in root.iter("DataArray"):
            dtype = {v: k for k, v in _TYPES.items()}[da.get("type")]
            raw = base64.b64decode(da.text.strip())
            nbytes = int(np.frombuffer(raw[:8], np.uint64)[0])
            if nbytes > len(raw) - 8 or nbytes % np.dtype(dtype).itemsize:
                raise ValueError(f"array '{da.get('Name')}' is truncated")
            arr = np.frombuffer(raw[8:8 + nbytes], dtype)
            ncomp = int(da.get("NumberOfComponents", "1"))
            out[da.get("Name")] = arr.reshape(-1, ncomp) if ncomp > 1 else arr
    except (OSError, ET.ParseError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise VTKError(f"{path}: not a readable snapshot ({exc})") from None
    if "Points" not in out:
        raise VTKError(f"{path}: not a readable snapshot (no points)")
    return out


def write_pvd(path, entries):
    """``entries``: list of (time, relative .vtp path)."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "<Collection>"]
    for t, f in entries:
        # repr: the exact float, so a resume compares the very time it wrote
        lines.append(f'<DataSet timestep="{float(t)!r}" group="" part="0" file="{f}"/>')
    lines += ["</Collection>", "</VTKFile>"]
    write_text(path, "\n".join(lines) + "\n")


def read_pvd(path):
    """[(time, path of the .vtp)] of a collection; raises :class:`VTKError`."""
    try:
        root = ET.parse(path).getroot()
        base = os.path.dirname(path)
        return [(float(d.get("timestep")), os.path.join(base, d.get("file"))) for d in root.iter("DataSet")]
    except (OSError, ET.ParseError, ValueError, TypeError) as exc:
        raise VTKError(f"{path}: not a readable collection ({exc})") from None
