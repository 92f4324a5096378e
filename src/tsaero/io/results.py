"""Writers for a run's results folder.

A run writes into a temporary sibling folder and renames it into place at the end, so a failed or interrupted run
never leaves a half-written folder that looks like a result.
"""
from __future__ import annotations

import base64
import csv
import json
import os
import shutil
import struct
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if hasattr(x, "__array__"):  # a jax array (a traced solver's scalar in a history entry): its numbers
        return jsonable(np.asarray(x))
    return x


@contextmanager
def atomic_file(path, mode: str = "w", **kwargs):
    """Open a sibling temporary file for writing and rename it onto `path` when the block ends, so a reader (a
    resuming run, another worker of a parallel sweep) never sees half a file; on an error `path` is untouched."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def log_appender(path):
    """A progress callback appending each message, time-stamped, to the file `path` as it comes (the folder is made
    at the first message, so a run that fails its input checks leaves none)."""
    path = Path(path)

    def append(msg):
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a") as f:
            f.write(f"{time.strftime('%H:%M:%S')} {msg}\n")

    return append


class ResultsFolder:
    """Context manager: files go to `<out>.partial/` and move to `<out>/` only if the block finishes."""

    def __init__(self, out):
        self.out = Path(out)
        self.tmp = self.out.with_name(self.out.name + ".partial")

    def __enter__(self):
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        if self.out.exists():
            shutil.rmtree(self.out)
        os.replace(self.tmp, self.out)
        return False

    def path(self, name: str) -> Path:
        return self.tmp / name

    def json(self, name: str, data) -> Path:
        p = self.path(name)
        p.write_text(json.dumps(jsonable(data), indent=2))
        return p

    def csv(self, name: str, header, rows) -> Path:
        p = self.path(name)
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for r in rows:
                w.writerow([jsonable(v) for v in r])
        return p


def write_vts(path, nodes, cell_data: dict):
    """A VTK XML structured grid (.vts, ParaView opens it): nodes (ni, nj+1, 2) of an i-periodic O-grid and cell
    arrays (ni, nj), or nodes (ni, nj+1, nk+1, 3) of an i-periodic O-H wing grid and cell arrays (ni, nj, nk);
    a cell array may carry a trailing component axis. The periodic seam is closed by repeating the first node
    column."""
    nodes = np.asarray(nodes)
    dim = nodes.ndim - 1
    if dim not in (2, 3) or nodes.shape[-1] != dim:
        raise ValueError(f"nodes: expected (ni, nj+1, 2) or (ni, nj+1, nk+1, 3), got shape {nodes.shape}")
    closed = np.concatenate([nodes, nodes[:1]], axis=0)  # (ni+1, nj+1[, nk+1], dim)
    if dim == 2:
        closed = closed[:, :, None]  # one k layer
    npi, npj, npk = closed.shape[:3]
    pts = np.zeros((npk, npj, npi, 3))
    pts[..., :dim] = np.transpose(closed, (2, 1, 0, 3))  # VTK order: i fastest, then j, then k
    ext = f"0 {npi - 1} 0 {npj - 1} 0 {npk - 1}"

    def b64(a):
        raw = np.ascontiguousarray(a, dtype="<f8").tobytes()
        return base64.b64encode(struct.pack("<Q", len(raw)) + raw).decode()

    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="StructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        f'<StructuredGrid WholeExtent="{ext}"><Piece Extent="{ext}">',
        '<Points><DataArray type="Float64" NumberOfComponents="3" format="binary">',
        b64(pts.reshape(-1)),
        "</DataArray></Points><CellData>",
    ]
    for name, arr in cell_data.items():
        a = np.asarray(arr)
        comps = 1 if a.ndim == dim else a.shape[-1]
        lead = tuple(range(dim))[::-1]  # (nk,) nj, ni: i fastest
        a = np.transpose(a, lead + tuple(range(dim, a.ndim)))
        lines.append(f'<DataArray type="Float64" Name="{name}" NumberOfComponents="{comps}" format="binary">')
        lines.append(b64(a.reshape(-1)))
        lines.append("</DataArray>")
    lines.append("</CellData></Piece></StructuredGrid></VTKFile>")
    Path(path).write_text("\n".join(lines))
