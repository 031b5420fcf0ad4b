"""Simulation outputs: legacy-VTK snapshots for ParaView (spheres, walls) and a compact NPZ trajectory of clump poses.

Legacy VTK (``# vtk DataFile Version 3.0``, binary, big-endian) is written by hand: the format is
a header and raw arrays, so a dependency (pyevtk, meshio) would buy nothing.  Spheres are a
POLYDATA of vertices with point data ``radius`` (m), ``clump_id``, ``material`` and ``velocity``
(m/s, of the sphere centre); ParaView draws them with a Glyph filter (sphere, scale by radius,
scale factor 2).  Walls are a POLYDATA of triangles.  The provenance goes into the VTK title
line (256 characters at most) and, fully, into the trajectory's ``meta`` entry.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from gingercal._version import __version__
from gingercal.dem.walls import wall_triangles
from gingercal.errors import FileFormatError
from gingercal.io.atomic import atomic_write_bytes
from gingercal.io.provenance import provenance

TRAJECTORY_FORMAT = "gingercal.dem.trajectory"
TRAJECTORY_VERSION = 1


def _title(kind: str, sim) -> bytes:
    t = f"gingercal {__version__} {kind} t={sim.time:.9g} s step={sim.step} rolling={sim.settings.rolling_model}"
    return t[:255].encode("ascii", "replace") + b"\n"


def _be(a: np.ndarray, dtype: str) -> bytes:
    return np.ascontiguousarray(a, dtype=dtype).tobytes()


def write_spheres_vtk(path: str | os.PathLike, sim) -> Path:
    """Write the spheres of ``sim`` (a :class:`~gingercal.dem.simulation.Simulation`) as legacy VTK."""
    a = sim.a
    x = a["sx"]
    m = x.shape[0]
    c = a["sclump"]
    w = sim.omega_world()
    arm = x - a["cpos"][c]
    v = a["cvel"][c] + np.cross(w[c], arm)
    buf = io.BytesIO()
    buf.write(b"# vtk DataFile Version 3.0\n" + _title("spheres", sim) + b"BINARY\nDATASET POLYDATA\n")
    buf.write(f"POINTS {m} double\n".encode())
    buf.write(_be(x, ">f8") + b"\n")
    buf.write(f"VERTICES {m} {2 * m}\n".encode())
    buf.write(_be(np.column_stack([np.ones(m), np.arange(m)]), ">i4") + b"\n")
    buf.write(f"POINT_DATA {m}\nSCALARS radius double 1\nLOOKUP_TABLE default\n".encode())
    buf.write(_be(a["sr"], ">f8") + b"\n")
    # clump ids of the input state (the engine may number its clumps in spatial order: Simulation.order)
    buf.write(b"SCALARS clump_id int 1\nLOOKUP_TABLE default\n" + _be(sim.order[c], ">i4") + b"\n")
    buf.write(b"SCALARS material int 1\nLOOKUP_TABLE default\n" + _be(a["smat"], ">i4") + b"\n")
    buf.write(b"VECTORS velocity double\n" + _be(v, ">f8") + b"\n")
    return atomic_write_bytes(path, buf.getvalue())


def write_walls_vtk(path: str | os.PathLike, sim, plane_size: float = 1.0) -> Path:
    """Write every wall of ``sim`` in its current pose as a legacy-VTK triangle mesh (infinite planes as squares)."""
    tris = wall_triangles(sim.a, plane_size=plane_size)
    t = tris.shape[0]
    buf = io.BytesIO()
    buf.write(b"# vtk DataFile Version 3.0\n" + _title("walls", sim) + b"BINARY\nDATASET POLYDATA\n")
    buf.write(f"POINTS {3 * t} double\n".encode())
    buf.write(_be(tris.reshape(-1, 3), ">f8") + b"\n")
    buf.write(f"POLYGONS {t} {4 * t}\n".encode())
    buf.write(_be(np.column_stack([np.full(t, 3), np.arange(3 * t).reshape(t, 3)]), ">i4") + b"\n")
    return atomic_write_bytes(path, buf.getvalue())


def read_vtk_points(path: str | os.PathLike) -> np.ndarray:
    """The POINTS of a binary legacy-VTK file written here, (n, 3) float64 (for tests and tools)."""
    data = Path(path).read_bytes()
    head = data.index(b"POINTS ")
    line_end = data.index(b"\n", head)
    n = int(data[head:line_end].split()[1])
    return np.frombuffer(data[line_end + 1: line_end + 1 + 24 * n], dtype=">f8").reshape(n, 3).astype(np.float64)


class Trajectory:
    """Clump poses recorded over a run: time (k,), position (k, n, 3) float32 m, quaternion (k, n, 4) float32.

    float32 keeps 7 significant digits: 0.1 µm on a 1 m scene, compact enough for 1e5 clumps.
    """

    def __init__(self) -> None:
        self.times: list[float] = []
        self.pos: list[np.ndarray] = []
        self.quat: list[np.ndarray] = []

    def record(self, sim) -> None:
        # in the input state's clump order (the engine's may differ: Simulation.order)
        inv = sim.input_index()
        pos, quat = sim.a["cpos"], sim.a["cquat"]
        self.times.append(sim.time)
        self.pos.append((pos if inv is None else pos[inv]).astype(np.float32))
        self.quat.append((quat if inv is None else quat[inv]).astype(np.float32))

    def save(self, path: str | os.PathLike, sim, parameters: dict | None = None) -> Path:
        """Write the NPZ (``time``, ``position``, ``quaternion``, ``clump_start``, ``sphere_offset``,
        ``sphere_radius`` and a JSON ``meta`` with format, version and provenance)."""
        meta = {"format": TRAJECTORY_FORMAT, "format_version": TRAJECTORY_VERSION, "units": "SI (m, s)",
                "quaternion": "(w, x, y, z), body -> world", "rolling_model": sim.settings.rolling_model,
                "provenance": provenance("dem trajectory", parameters={**sim.settings.to_dict(), **(parameters or {})})}
        buf = io.BytesIO()
        n = sim.a["cpos"].shape[0]
        st = sim.state()  # the spheres of each clump in the input order, as the recorded poses
        np.savez_compressed(
            buf, meta=np.array(json.dumps(meta)), time=np.array(self.times, dtype=np.float64),
            position=np.array(self.pos, dtype=np.float32).reshape(-1, n, 3),
            quaternion=np.array(self.quat, dtype=np.float32).reshape(-1, n, 4),
            clump_start=st.clump_start, sphere_offset=st.sphere_offset, sphere_radius=st.sphere_radius)
        return atomic_write_bytes(path, buf.getvalue())


def load_trajectory(path: str | os.PathLike) -> dict:
    """Read a trajectory NPZ; checks ``format`` and ``format_version``."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise FileFormatError(f"{path}: file not found") from None
    except Exception as exc:
        raise FileFormatError(f"{path}: not a readable NPZ file ({exc})") from None
    meta = json.loads(str(d.pop("meta", "{}")))
    if meta.get("format") != TRAJECTORY_FORMAT or meta.get("format_version") != TRAJECTORY_VERSION:
        raise FileFormatError(f"{path}: format {meta.get('format')!r} v{meta.get('format_version')}, expected "
                              f"{TRAJECTORY_FORMAT!r} v{TRAJECTORY_VERSION}")
    d["meta"] = meta
    return d
