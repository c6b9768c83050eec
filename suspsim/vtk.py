"""Particle snapshots and the interaction network as VTK XML unstructured grids (.vtu).

`write_snapshot(folder, index, ...)` writes two files per snapshot, each atomically
(temporary file in the same folder, then os.replace: a reader, e.g. ParaView refreshing,
never sees a partial file):

- ``particles_{index:04d}.vtu``: one vertex cell per sphere, its point at the centre x;
  point data radius [m], velocity [m/s], angular_velocity [rad/s], force [N] and torque
  [N m] (totals on the sphere), group (0 free, 1 bottom plate, 2 top plate), glued (0/1),
  id (the sphere's index).
- ``network_{index:04d}.vtu``: one line cell per interaction with a non-zero force, with
  its own two points x_i and x_i + l, l = x_j − x_i the minimum-image branch vector
  (periodic in x and z). A line across a periodic boundary is therefore drawn with its true
  length, sticking out of the cell by less than a diameter, not across the box. Cell data:
  kind (KIND_CODES: 0 contact, 1 lubrication), force [N] (on j from i), force_magnitude
  [N], normal_force [N] (NORMAL_FORCE_SIGN), tangential_force [N] (magnitude), gap
  |l| − a_i − a_j [m] (negative = overlap), i, j (sphere ids).

Both files carry the cell size as field data: length (x period), width (z period), height
(top plate position) [m], and TimeValue [s] when `time` is given.

ParaView
--------
File > Open on the folder lists ``particles_..vtu`` and ``network_..vtu`` as two groups;
each opens as a time series, one step per file in the order of the number (with TimeValue,
the time axis is the simulated time in s).

- Spheres: select particles, Filters > Glyph; Glyph Type Sphere, Orientation Array No
  orientation, Scale Array radius, Scale Factor 2 (the glyph sphere has radius 0.5), Glyph
  Mode All Points (the default mode shows only a sample of the spheres). Colour by group,
  velocity, ...
- Network: select network, Filters > Tube (Radius a fraction of a sphere radius), colour
  by normal_force with a diverging map; Threshold on kind shows one kind. For tubes whose
  radius follows the force: Cell Data to Point Data first (each line has its own points,
  so nothing is averaged between lines), then Tube with Vary Radius By Scalar on
  force_magnitude.

meshio writes and reads the files; its VTU writer (5.3) drops field data, so the FieldData
element is inserted into the written XML here, and it cannot read a grid without cells, so
`read_network` handles an empty network itself.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

from .io import atomic_file
from .observables import branch_vectors

KIND_CODES = {"contact": 0, "lubrication": 1}
NORMAL_FORCE_SIGN = (
    "normal_force = F_j . l/|l| with F_j the force on j from i (= -force_on_i) and l = x_j - "
    "x_i the minimum-image branch: positive = compressive / repulsive (pushes the spheres "
    "apart), negative = tensile / attractive (e.g. lubrication suction while separating)"
)


@dataclass(frozen=True, eq=False)
class Particles:
    """Spheres of a particles_XXXX.vtu file.

    x, velocity, angular_velocity: ndarray [n, 3] [m], [m/s], [rad/s]; force, torque: [n, 3]
    [N], [N m]; radius: [n] [m]; group: [n] int (0 free, 1 bottom, 2 top); id: [n] int;
    length, width, height: cell size [m]; time: [s] or None when not written.
    """

    x: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    group: np.ndarray
    id: np.ndarray
    length: float
    width: float
    height: float
    time: float | None


@dataclass(frozen=True, eq=False)
class Network:
    """Interactions of a network_XXXX.vtu file, m lines.

    segments: ndarray [m, 2, 3] end points x_i and x_i + l [m]; kind: [m] int (KIND_CODES);
    force: [m, 3] force on j from i [N]; normal_force: [m] [N] (NORMAL_FORCE_SIGN);
    tangential_force: [m] magnitude [N]; gap: [m] [m]; i, j: [m] int sphere ids;
    length, width, height: cell size [m]; time: [s] or None when not written.
    """

    segments: np.ndarray
    kind: np.ndarray
    force: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    gap: np.ndarray
    i: np.ndarray
    j: np.ndarray
    length: float
    width: float
    height: float
    time: float | None

    @property
    def force_magnitude(self) -> np.ndarray:
        """|force| [N], [m]."""
        return np.linalg.norm(self.force, axis=1)


def snapshot_paths(folder: Path, index: int) -> tuple[Path, Path]:
    """(particles, network) file paths of snapshot `index`."""
    folder = Path(folder)
    return folder / f"particles_{index:04d}.vtu", folder / f"network_{index:04d}.vtu"


def write_snapshot(
    folder: Path,
    index: int,
    *,
    x: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    radius: np.ndarray,
    group: np.ndarray,
    force: np.ndarray,
    torque: np.ndarray,
    length: float,
    width: float,
    height: float,
    pairs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    time: float | None = None,
) -> tuple[Path, Path]:
    """Write particles_{index:04d}.vtu and network_{index:04d}.vtu into `folder`.

    x, v, omega: ndarray [n, 3] positions [m], velocities [m/s], angular velocities [rad/s];
    radius: [n] [m]; group: [n] int (0 free, 1 glued to the bottom plate, 2 to the top);
    force, torque: [n, 3] total force [N] and torque [N m] on each sphere;
    length, width: periodic lengths in x and z [m]; height: top plate position [m];
    pairs: kind name ("contact", "lubrication") -> (pi [p] int, pj [p] int, force_on_i
    [p, 3] N, the force of that kind on i from j); pairs whose force is exactly zero are
    skipped; time: simulated time [s], written as TimeValue for ParaView's time axis.
    Returns the two paths. The folder is created if needed.
    """
    x = _array(x, "x", (-1, 3))
    n = len(x)
    fields = {
        "radius": _array(radius, "radius", (n,)),
        "velocity": _array(v, "v", (n, 3)),
        "angular_velocity": _array(omega, "omega", (n, 3)),
        "force": _array(force, "force", (n, 3)),
        "torque": _array(torque, "torque", (n, 3)),
    }
    group = _array(group, "group", (n,), np.int32)
    fields.update(
        group=group, glued=(group != 0).astype(np.int32), id=np.arange(n, dtype=np.int32)
    )
    cell_size = {"length": float(length), "width": float(width), "height": float(height)}
    if time is not None:
        cell_size["TimeValue"] = float(time)

    particles_path, network_path = snapshot_paths(folder, index)
    particles_path.parent.mkdir(parents=True, exist_ok=True)
    particles = meshio.Mesh(
        x, [("vertex", np.arange(n, dtype=np.int64).reshape(n, 1))], point_data=fields
    )
    _write_vtu_atomic(particles, particles_path, cell_size)

    points, lines, cell_data = _network_arrays(
        x, fields["radius"], float(length), float(width), pairs
    )
    network = meshio.Mesh(points, [("line", lines)], cell_data=cell_data)
    _write_vtu_atomic(network, network_path, cell_size)
    return particles_path, network_path


def _network_arrays(
    x: np.ndarray,
    radius: np.ndarray,
    length: float,
    width: float,
    pairs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, dict[str, list[np.ndarray]]]:
    """Points [2m, 3], line connectivity [m, 2] and the cell data of the network."""
    # each column starts with an empty piece so that no pairs concatenate to empty arrays
    columns = {
        "kind": [np.zeros(0, np.int32)],
        "i": [np.zeros(0, np.int64)],
        "j": [np.zeros(0, np.int64)],
        "force": [np.zeros((0, 3))],
        "l": [np.zeros((0, 3))],
    }
    for name, (pi, pj, force_on_i) in pairs.items():
        if name not in KIND_CODES:
            raise ValueError(
                f"unknown interaction kind {name!r}; expected one of {list(KIND_CODES)}"
            )
        pi = np.asarray(pi, dtype=np.int64).reshape(-1)
        pj = np.asarray(pj, dtype=np.int64).reshape(-1)
        force_on_i = _array(force_on_i, f"pairs[{name!r}] force", (len(pi), 3))
        if len(pj) != len(pi):
            raise ValueError(f"pairs[{name!r}]: pi and pj have lengths {len(pi)} and {len(pj)}")
        keep = np.any(force_on_i != 0.0, axis=1)
        pi, pj = pi[keep], pj[keep]
        columns["kind"].append(np.full(len(pi), KIND_CODES[name], np.int32))
        columns["i"].append(pi)
        columns["j"].append(pj)
        columns["force"].append(-force_on_i[keep])
        columns["l"].append(branch_vectors(x, pi, pj, length, width))
    kind, pi, pj, force_on_j, branch = (
        np.concatenate(columns[k]) for k in ("kind", "i", "j", "force", "l")
    )
    m = len(kind)
    distance = np.linalg.norm(branch, axis=1)
    # coincident centres have no direction: their normal and tangential parts are left at 0
    unit = np.divide(
        branch, distance[:, None], out=np.zeros_like(branch), where=distance[:, None] > 0
    )
    normal = np.sum(force_on_j * unit, axis=1)
    tangential = np.linalg.norm(force_on_j - normal[:, None] * unit, axis=1)
    points = np.empty((2 * m, 3))
    points[0::2] = x[pi]
    points[1::2] = x[pi] + branch
    cell_data = {
        "kind": kind,
        "force": force_on_j,
        "force_magnitude": np.linalg.norm(force_on_j, axis=1),
        "normal_force": normal,
        "tangential_force": tangential,
        "gap": distance - radius[pi] - radius[pj],
        "i": pi.astype(np.int32),
        "j": pj.astype(np.int32),
    }
    lines = np.arange(2 * m, dtype=np.int64).reshape(m, 2)
    return points, lines, {k: [v] for k, v in cell_data.items()}


def _array(value, name: str, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """value as a C-contiguous array of `shape` (-1: any length), or a ValueError."""
    a = np.ascontiguousarray(value, dtype=dtype)
    if a.ndim != len(shape) or any(s not in (-1, t) for s, t in zip(shape, a.shape)):
        raise ValueError(f"{name}: shape {a.shape}, expected {shape}")
    return a


def _write_vtu_atomic(mesh: meshio.Mesh, path: Path, field_data: dict[str, float]) -> None:
    """Write `mesh` as VTU with scalar field data, atomically (io.atomic_file)."""
    with atomic_file(path) as tmp:
        # meshio cannot read back compressed empty arrays; an empty grid is tiny anyway
        compression = "zlib" if len(mesh.points) else None
        meshio.write(tmp, mesh, file_format="vtu", compression=compression)
        text = tmp.read_text()
        # meshio's VTU writer has no field data; VTK expects it first inside the grid
        anchor = "<UnstructuredGrid>\n"
        if text.count(anchor) != 1:
            raise RuntimeError(f"unexpected meshio VTU layout in {tmp}: no single {anchor!r}")
        arrays = "".join(
            f'<DataArray type="Float64" Name="{name}" NumberOfTuples="1" format="ascii">'
            f"{value!r}</DataArray>\n"
            for name, value in field_data.items()
        )
        tmp.write_text(text.replace(anchor, f"{anchor}<FieldData>\n{arrays}</FieldData>\n"))


def _cell_size(field_data: dict[str, np.ndarray]) -> dict[str, float | None]:
    time = field_data.get("TimeValue")
    return {
        "length": float(field_data["length"][0]),
        "width": float(field_data["width"][0]),
        "height": float(field_data["height"][0]),
        "time": None if time is None else float(time[0]),
    }


def read_particles(path: Path) -> Particles:
    """Read a particles_XXXX.vtu file written by write_snapshot."""
    mesh = meshio.read(path, file_format="vtu")
    pd = mesh.point_data
    return Particles(
        x=mesh.points,
        radius=pd["radius"],
        velocity=pd["velocity"],
        angular_velocity=pd["angular_velocity"],
        force=pd["force"],
        torque=pd["torque"],
        group=pd["group"],
        id=pd["id"],
        **_cell_size(mesh.field_data),
    )


def read_network(path: Path) -> Network:
    """Read a network_XXXX.vtu file written by write_snapshot."""
    if _number_of_cells(path) == 0:
        root = ET.parse(path).getroot()
        field_data = {
            da.get("Name"): np.array([float(da.text)])
            for da in root.iterfind("UnstructuredGrid/FieldData/DataArray")
        }
        return Network(
            segments=np.zeros((0, 2, 3)), kind=np.zeros(0, np.int32), force=np.zeros((0, 3)),
            normal_force=np.zeros(0), tangential_force=np.zeros(0), gap=np.zeros(0),
            i=np.zeros(0, np.int32), j=np.zeros(0, np.int32), **_cell_size(field_data),
        )
    mesh = meshio.read(path, file_format="vtu")
    lines = mesh.cells_dict["line"]
    cd = {name: mesh.cell_data_dict[name]["line"] for name in mesh.cell_data}
    return Network(
        segments=mesh.points[lines],
        kind=cd["kind"],
        force=cd["force"],
        normal_force=cd["normal_force"],
        tangential_force=cd["tangential_force"],
        gap=cd["gap"],
        i=cd["i"],
        j=cd["j"],
        **_cell_size(mesh.field_data),
    )


def _number_of_cells(path: Path) -> int:
    """NumberOfCells of the (single) Piece, read from the start of the file only."""
    for _, element in ET.iterparse(path, events=("start",)):
        if element.tag == "Piece":
            return int(element.get("NumberOfCells"))
    raise ValueError(f"{path}: no Piece element")
