"""Particle snapshots, the interaction network and the cell as VTK XML files (.vtu, .pvd).

`write_snapshot(folder, index, ...)` writes three files per snapshot, then rewrites three
collection files, each atomically (temporary file in the same folder, then os.replace: a
reader, e.g. ParaView refreshing, never sees a partial file):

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
- ``box_{index:04d}.vtu``: the cell at this snapshot, 8 corner points of [0, length] ×
  [0, height] × [0, width]: 12 line cells (its edges) and 2 quad cells (the bottom plate
  y = 0 and the top plate y = height, whose height changes as the sample dilates); cell
  data part (0 edge, 1 bottom plate, 2 top plate, the codes of `group`). A few kB.

All three carry the cell size as field data: length (x period), width (z period), height
(top plate position) [m]; TimeValue when `time` is given (a run gives its shear strain, so
that ParaView's time axis is the strain) and simulated_time [s] when given.

- ``particles.pvd``, ``network.pvd``, ``box.pvd``: ParaView collection files, one DataSet
  per numbered file up to `index` with its TimeValue as timestep (the index when no time
  was written), in increasing order. They are rebuilt from the numbered files on disk
  after every snapshot, so they always list exactly what is there; numbered files beyond
  `index` (left by a run that crashed after its last checkpoint and resumed from it) are
  not listed, and are overwritten as the resumed run reaches them.

ParaView
--------
File > Open ``particles.pvd``, ``network.pvd`` and ``box.pvd`` (or the folder's grouped
``particles_..vtu`` series): each is one time series, the time axis the simulated time in
s. The box: Representation Surface With Edges, Opacity about 0.3; colour by part.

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

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

from . import outputs
from .files import atomic_file
from .state import branch_vectors

KIND_CODES = outputs.pair_kinds()  # each term's pair kind, by term name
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


SERIES = ("particles", "network", "box")  # numbered files <series>_NNNN.vtu per snapshot
PLATE_PARTS = {"edge": 0, "bottom_plate": 1, "top_plate": 2}  # cell data `part` of a box


def snapshot_paths(folder: Path, index: int) -> tuple[Path, Path]:
    """(particles, network) file paths of snapshot `index`."""
    folder = Path(folder)
    return folder / f"particles_{index:04d}.vtu", folder / f"network_{index:04d}.vtu"


def box_path(folder: Path, index: int) -> Path:
    """The cell geometry file of snapshot `index`."""
    return Path(folder) / f"box_{index:04d}.vtu"


def collection_path(folder: Path, series: str) -> Path:
    """The ParaView collection file <series>.pvd of a SERIES."""
    if series not in SERIES:
        raise ValueError(f"unknown series {series!r}; expected one of {list(SERIES)}")
    return Path(folder) / f"{series}.pvd"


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
    simulated_time: float | None = None,
) -> tuple[Path, Path]:
    """Write particles_{index:04d}.vtu, network_{index:04d}.vtu and box_{index:04d}.vtu
    into `folder`, then rewrite particles.pvd, network.pvd and box.pvd to list snapshots
    0 to `index` (see the module docstring).

    x, v, omega: ndarray [n, 3] positions [m], velocities [m/s], angular velocities [rad/s];
    radius: [n] [m]; group: [n] int (0 free, 1 glued to the bottom plate, 2 to the top);
    force, torque: [n, 3] total force [N] and torque [N m] on each sphere;
    length, width: periodic lengths in x and z [m]; height: top plate position [m];
    pairs: kind name ("contact", "lubrication") -> (pi [p] int, pj [p] int, force_on_i
    [p, 3] N, the force of that kind on i from j); pairs whose force is exactly zero are
    skipped; time: the snapshot's place on ParaView's time axis, written as TimeValue
    (a run writes its shear strain); simulated_time [s], written as field data
    simulated_time. Returns the particles and network paths. The folder is created if
    needed.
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
    if simulated_time is not None:
        cell_size["simulated_time"] = float(simulated_time)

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
    _write_vtu_atomic(box_mesh(float(length), float(width), float(height)),
                      box_path(folder, index), cell_size)
    for series in SERIES:  # after the numbered files, so that a listed file exists
        write_collection(folder, series, last=index)
    return particles_path, network_path


def box_mesh(length: float, width: float, height: float) -> meshio.Mesh:
    """The cell [0, length] × [0, height] × [0, width] [m] (x, y, z): 8 corners, 12 edges
    as lines, the bottom (y = 0) and top (y = height) plates as quads (corners
    counter-clockwise seen from outside the cell: the normals point out of it); cell data
    part (PLATE_PARTS)."""
    corners = np.array([[x, y, z] for y in (0.0, height)
                        for x, z in ((0.0, 0.0), (length, 0.0), (length, width), (0.0, width))])
    ring = [(0, 1), (1, 2), (2, 3), (3, 0)]
    edges = np.array([*ring, *((a + 4, b + 4) for a, b in ring),
                      *((k, k + 4) for k in range(4))], dtype=np.int64)
    quads = np.array([[0, 1, 2, 3], [4, 7, 6, 5]], dtype=np.int64)  # normals -y and +y
    part = [np.full(len(edges), PLATE_PARTS["edge"], np.int32),
            np.array([PLATE_PARTS["bottom_plate"], PLATE_PARTS["top_plate"]], np.int32)]
    return meshio.Mesh(corners, [("line", edges), ("quad", quads)], cell_data={"part": part})


def _numbered(folder: Path, series: str) -> list[tuple[int, Path]]:
    """(index, path) of the files <series>_NNNN.vtu in folder, by index."""
    pattern = re.compile(rf"{series}_(\d+)\.vtu")
    found = [(int(m.group(1)), p) for p in Path(folder).iterdir()
             if (m := pattern.fullmatch(p.name))]
    return sorted(found)


def time_value(path: Path) -> float | None:
    """The TimeValue field data [s] of a .vtu file written here (None without one), read
    from the file's start only (the field data comes before the grid)."""
    with open(path, "rb") as fh:  # closed even though the parse stops early
        for event, element in ET.iterparse(fh, events=("start", "end")):
            if event == "start" and element.tag == "Piece":
                return None
            if (event == "end" and element.tag == "DataArray"
                    and element.get("Name") == "TimeValue"):
                return float(element.text)
    return None


def write_collection(folder: Path, series: str, last: int | None = None) -> Path:
    """Rewrite <series>.pvd atomically: one DataSet per file <series>_NNNN.vtu in folder
    with NNNN ≤ last (None: all), timestep its TimeValue (else NNNN), file its name
    (relative to the folder, so the folder can move). Returns the path."""
    entries = []
    for index, path in _numbered(folder, series):
        if last is not None and index > last:
            continue
        time = time_value(path)
        entries.append((float(index if time is None else time), path.name))
    rows = "".join(f'    <DataSet timestep="{t!r}" group="" part="0" file="{name}"/>\n'
                   for t, name in entries)
    text = ('<?xml version="1.0"?>\n'
            '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}  </Collection>\n</VTKFile>\n")
    path = collection_path(folder, series)
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def read_collection(path: Path) -> list[tuple[float, Path]]:
    """(timestep, file path) of each DataSet of a .pvd file, in file order."""
    root = ET.parse(path).getroot()
    if root.get("type") != "Collection":
        raise ValueError(f"{path}: not a VTK collection file")
    return [(float(d.get("timestep")), Path(path).parent / d.get("file"))
            for d in root.iterfind("Collection/DataSet")]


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
    """Write `mesh` as VTU with scalar field data, atomically (files.atomic_file)."""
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
