"""VTU snapshots written and read back: particles, the network across periodic boundaries,
force signs, skipped zero-force pairs, the cell box and plates, the ParaView collection
files (.pvd), atomic writes; the force-network picture."""

import os
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from suspsim import vtk
from suspsim._kernels.neighbours import pair_branch
from suspsim.report.network import force_network
from suspsim.state import branch_vectors
from suspsim.vtk import read_network, read_particles, write_snapshot

LENGTH, WIDTH, HEIGHT = 1.0, 0.8, 0.6  # [m]

# sphere centres [m]: 0-1 touch across the periodic x boundary, 5-6 across z, 2 is glued to
# the bottom plate and 3 to the top plate
X = np.array(
    [
        [0.05, 0.30, 0.40],
        [0.96, 0.32, 0.40],
        [0.50, 0.05, 0.40],
        [0.50, 0.55, 0.40],
        [0.50, 0.149, 0.40],
        [0.30, 0.30, 0.76],
        [0.30, 0.30, 0.07],
    ]
)
RADIUS = np.array([0.06, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05])
GROUP = np.array([0, 0, 1, 2, 0, 0, 0])
CONTACT = (  # (pi, pj, force on i [N]); the last pair has no force and is skipped
    np.array([0, 2, 5]),
    np.array([1, 4, 6]),
    np.array([[1.5, -0.3, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, 0.0]]),
)
LUBRICATION = (  # 5-6 pulled together across z (suction), 3-4 zero and skipped
    np.array([5, 1, 3]),
    np.array([6, 4, 4]),
    np.array([[0.0, 0.0, 0.5], [0.01, -0.02, 0.0], [0.0, 0.0, 0.0]]),
)
# expected network rows: contact (0,1), (2,4), then lubrication (5,6), (1,4)
I, J = np.array([0, 2, 5, 1]), np.array([1, 4, 6, 4])
BRANCH = np.array([[-0.09, 0.02, 0.0], [0.0, 0.099, 0.0], [0.0, 0.0, 0.11], [-0.46, -0.171, 0.0]])
FORCE_ON_J = -np.array([[1.5, -0.3, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, 0.5], [0.01, -0.02, 0.0]])


def write(folder, index=0, pairs=None, time=2.5, height=HEIGHT):
    """Write the hand-made snapshot with random velocities, forces, ...; returns
    ((particles path, network path), those fields)."""
    if pairs is None:
        pairs = {"contact": CONTACT, "lubrication": LUBRICATION}
    rng = np.random.default_rng(index)
    n = len(RADIUS)
    fields = {k: rng.normal(size=(n, 3)) for k in ("v", "omega", "force", "torque")}
    paths = write_snapshot(
        folder, index, x=X, radius=RADIUS, group=GROUP, length=LENGTH, width=WIDTH,
        height=height, pairs=pairs, time=time, **fields,
    )
    return paths, fields


def test_particles_read_back(tmp_path):
    (path, _), fields = write(tmp_path, index=3)
    assert path.name == "particles_0003.vtu"
    p = read_particles(path)
    np.testing.assert_array_equal(p.x, X)
    np.testing.assert_array_equal(p.radius, RADIUS)
    np.testing.assert_array_equal(p.group, GROUP)
    np.testing.assert_array_equal(p.id, np.arange(len(RADIUS)))
    np.testing.assert_array_equal(p.velocity, fields["v"])
    np.testing.assert_array_equal(p.angular_velocity, fields["omega"])
    np.testing.assert_array_equal(p.force, fields["force"])
    np.testing.assert_array_equal(p.torque, fields["torque"])
    assert (p.length, p.width, p.height, p.time) == (LENGTH, WIDTH, HEIGHT, 2.5)
    mesh = meshio.read(path)
    np.testing.assert_array_equal(mesh.point_data["glued"], GROUP != 0)
    assert [(c.type, len(c)) for c in mesh.cells] == [("vertex", len(RADIUS))]


def test_network_read_back(tmp_path):
    (_, path), _ = write(tmp_path)
    assert path.name == "network_0000.vtu"
    net = read_network(path)
    # zero-force pairs skipped, contacts first
    np.testing.assert_array_equal(net.kind, [0, 0, 1, 1])
    np.testing.assert_array_equal(net.i, I)
    np.testing.assert_array_equal(net.j, J)
    np.testing.assert_array_equal(net.force, FORCE_ON_J)
    np.testing.assert_allclose(net.segments[:, 0], X[I])
    np.testing.assert_allclose(net.segments[:, 1] - net.segments[:, 0], BRANCH, atol=1e-15)
    # the line across the x boundary has its true length, not about the box length
    assert np.linalg.norm(net.segments[0, 1] - net.segments[0, 0]) == pytest.approx(
        np.hypot(0.09, 0.02)
    )
    distance = np.linalg.norm(BRANCH, axis=1)
    np.testing.assert_allclose(net.gap, distance - RADIUS[I] - RADIUS[J], atol=1e-15)
    unit = BRANCH / distance[:, None]
    normal = np.sum(FORCE_ON_J * unit, axis=1)
    np.testing.assert_allclose(net.normal_force, normal)
    np.testing.assert_allclose(
        net.tangential_force, np.linalg.norm(FORCE_ON_J - normal[:, None] * unit, axis=1),
        atol=1e-15,
    )
    # sign convention: repulsive contacts positive, lubrication suction negative
    assert net.normal_force[0] > 0
    assert net.normal_force[1] == pytest.approx(3.0)
    assert net.normal_force[2] == pytest.approx(-0.5)
    assert (net.length, net.width, net.height, net.time) == (LENGTH, WIDTH, HEIGHT, 2.5)


def test_files_are_valid_vtu_with_field_data_first(tmp_path):
    (particles, network), _ = write(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "box.pvd", "box_0000.vtu", "network.pvd", network.name, "particles.pvd",
        particles.name]
    for path in (particles, network, tmp_path / "box_0000.vtu"):
        mesh = meshio.read(path)
        assert {k: float(v[0]) for k, v in mesh.field_data.items()} == {
            "length": LENGTH, "width": WIDTH, "height": HEIGHT, "TimeValue": 2.5,
        }
        grid = ET.parse(path).getroot().find("UnstructuredGrid")
        assert [child.tag for child in grid] == ["FieldData", "Piece"]
    mesh = meshio.read(network)
    assert [(c.type, len(c)) for c in mesh.cells] == [("line", 4)]
    assert len(mesh.points) == 8  # each line has its own two points


def test_empty_network_and_no_time(tmp_path):
    zero = (np.array([0]), np.array([1]), np.zeros((1, 3)))
    (_, path), _ = write(tmp_path, pairs={"contact": zero}, time=None)
    net = read_network(path)
    assert net.segments.shape == (0, 2, 3) and net.force.shape == (0, 3)
    assert (net.length, net.width, net.height, net.time) == (LENGTH, WIDTH, HEIGHT, None)
    (_, path), _ = write(tmp_path, index=1, pairs={})
    assert len(read_network(path).kind) == 0


def collection(path):
    """(timestep, file name) of the DataSets of a .pvd, checking the XML that ParaView's
    collection reader expects."""
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    assert root.get("version") and root.get("byte_order") == "LittleEndian"
    (coll,) = list(root)
    assert coll.tag == "Collection"
    rows = []
    for d in coll:
        assert d.tag == "DataSet" and set(d.attrib) == {"timestep", "group", "part", "file"}
        rows.append((float(d.get("timestep")), d.get("file")))
    assert [(t, path.parent / f) for t, f in rows] == vtk.read_collection(path)
    return rows


def test_collections_list_every_snapshot_with_its_time(tmp_path):
    times = [0.0, 0.5, 1.25, 3.0]
    for k, t in enumerate(times):
        write(tmp_path, index=k, time=t, height=HEIGHT * (1 + 0.1 * k))
        # rewritten after each snapshot: ParaView refreshing sees the series so far
        for series in vtk.SERIES:
            rows = collection(tmp_path / f"{series}.pvd")
            assert rows == [(times[i], f"{series}_{i:04d}.vtu") for i in range(k + 1)]
    for series in vtk.SERIES:
        rows = collection(tmp_path / f"{series}.pvd")
        steps = [t for t, _ in rows]
        assert steps == sorted(steps) and len(set(steps)) == len(steps)
        for t, name in rows:  # each listed file exists and carries the same TimeValue
            assert meshio.read(tmp_path / name).field_data["TimeValue"][0] == t
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_collection_after_a_resume_lists_only_the_snapshots_up_to_the_new_one(tmp_path):
    for k in range(4):
        write(tmp_path, index=k, time=float(k))
    # resumed from a checkpoint taken after snapshot 1: snapshot 2 is written again
    write(tmp_path, index=2, time=2.1)
    rows = collection(tmp_path / "network.pvd")
    assert rows == [(0.0, "network_0000.vtu"), (1.0, "network_0001.vtu"),
                    (2.1, "network_0002.vtu")]  # 3 is from the abandoned trajectory
    # without times the index is the timestep
    other = tmp_path / "untimed"
    for k in range(2):
        write(other, index=k, time=None)
    assert collection(other / "particles.pvd") == [(0.0, "particles_0000.vtu"),
                                                   (1.0, "particles_0001.vtu")]
    with pytest.raises(ValueError, match="series"):
        vtk.collection_path(tmp_path, "spheres")


def test_box_file_holds_the_cell_edges_and_the_plates(tmp_path):
    write(tmp_path, index=0, time=0.0)
    write(tmp_path, index=1, time=1.0, height=0.75)  # the sample dilated
    for index, height in ((0, HEIGHT), (1, 0.75)):
        mesh = meshio.read(tmp_path / f"box_{index:04d}.vtu")
        assert mesh.field_data["height"][0] == height
        corners = {tuple(p) for p in mesh.points}
        assert corners == {(x, y, z) for x in (0.0, LENGTH) for y in (0.0, height)
                           for z in (0.0, WIDTH)}
        kinds = {c.type: c.data for c in mesh.cells}
        assert set(kinds) == {"line", "quad"}
        edges = mesh.points[kinds["line"]]  # [12, 2, 3]
        assert len(edges) == 12
        lengths = sorted(np.round(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1), 12))
        assert lengths == sorted([LENGTH] * 4 + [WIDTH] * 4 + [height] * 4)
        bottom, top = mesh.points[kinds["quad"]]  # [4, 3] corners each
        assert np.all(bottom[:, 1] == 0.0) and np.all(top[:, 1] == height)
        for quad in (bottom, top):  # a quad, corners in order around it: the area is L W
            sides = np.roll(quad, -1, axis=0) - quad
            assert np.allclose(sorted(np.linalg.norm(sides, axis=1)),
                               sorted([LENGTH, LENGTH, WIDTH, WIDTH]))
            assert np.linalg.norm(np.cross(sides[0], sides[1])) == pytest.approx(LENGTH * WIDTH)
        # the bottom quad faces -y, the top one +y (counter-clockwise seen from outside)
        assert np.cross(bottom[1] - bottom[0], bottom[2] - bottom[1])[1] < 0
        assert np.cross(top[1] - top[0], top[2] - top[1])[1] > 0
        part = dict(zip([c.type for c in mesh.cells], mesh.cell_data["part"]))
        assert np.all(part["line"] == vtk.PLATE_PARTS["edge"])
        assert part["quad"].tolist() == [vtk.PLATE_PARTS["bottom_plate"],
                                         vtk.PLATE_PARTS["top_plate"]]
    assert [t for t, _ in collection(tmp_path / "box.pvd")] == [0.0, 1.0]


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="unknown interaction kind"):
        write(tmp_path, pairs={"friction": CONTACT})
    with pytest.raises(ValueError, match="force"):
        write(tmp_path, pairs={"contact": (CONTACT[0], CONTACT[1], CONTACT[2][:2])})


def test_files_are_readable_by_others_under_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        (particles, network), _ = write(tmp_path)
    finally:
        os.umask(old)
    assert particles.stat().st_mode & 0o777 == 0o644
    assert network.stat().st_mode & 0o777 == 0o644


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    (_, path), _ = write(tmp_path)
    before = path.read_bytes()

    def broken(filename, *args, **kwargs):
        with open(filename, "w") as fh:
            fh.write("partial")
        raise OSError("disk full")

    monkeypatch.setattr(vtk.meshio, "write", broken)
    with pytest.raises(OSError, match="disk full"):
        write(tmp_path)
    assert path.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_branch_vectors_match_the_kernel():
    rng = np.random.default_rng(0)
    x = rng.uniform(0.0, 1.0, (50, 3)) * [LENGTH, HEIGHT, WIDTH]
    pi, pj = rng.integers(0, 50, 200), rng.integers(0, 50, 200)
    expected = [pair_branch(x, i, j, LENGTH, WIDTH) for i, j in zip(pi, pj)]
    np.testing.assert_array_equal(branch_vectors(x, pi, pj, LENGTH, WIDTH), expected)


def test_force_network_picture(tmp_path):
    (_, path), _ = write(tmp_path)
    net = read_network(path)
    ax = Figure().add_subplot()
    assert force_network(ax, net, max_width=4.0) is ax
    lines = {c.get_label(): c for c in ax.collections if isinstance(c, LineCollection)}
    assert set(lines) == {"contact", "lubrication"}
    width = 4.0 * np.linalg.norm(FORCE_ON_J, axis=1) / 3.0  # 3 N is the largest force
    # contact 0-1 leaves the cell at x < 0: drawn again shifted by +length
    contact = lines["contact"]
    assert len(contact.get_segments()) == 3
    np.testing.assert_allclose(contact.get_linewidths(), [width[0], width[1], width[0]])
    np.testing.assert_allclose(contact.get_segments()[2], net.segments[0, :, :2] + [LENGTH, 0])
    lubrication = lines["lubrication"]
    assert len(lubrication.get_segments()) == 2
    np.testing.assert_allclose(lubrication.get_linewidths(), width[2:])
    assert max(np.max(c.get_linewidths()) for c in lines.values()) == pytest.approx(4.0)
    assert ax.get_xlabel() == "$x$ [m]" and ax.get_ylabel() == "$y$ [m]"
    assert ax.get_xlim() == (0.0, LENGTH) and ax.get_ylim() == (0.0, HEIGHT)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["contact", "lubrication"]
    # the legend is below the picture, not over the network
    FigureCanvasAgg(ax.figure).draw()
    renderer = ax.figure.canvas.get_renderer()
    assert not ax.get_legend().get_window_extent(renderer).overlaps(
        ax.get_window_extent(renderer))


def test_force_network_of_an_empty_network(tmp_path):
    (_, path), _ = write(tmp_path, pairs={})
    ax = force_network(Figure().add_subplot(), read_network(path))
    assert not ax.collections and ax.get_legend() is None


def test_force_network_slab_keeps_the_central_interactions(tmp_path):
    (_, path), _ = write(tmp_path)
    net = read_network(path)
    z_mid = net.segments[:, :, 2].mean(axis=1) % WIDTH
    inside = np.abs(z_mid - 0.5 * WIDTH) <= 0.1 * WIDTH
    assert 0 < inside.sum() < len(inside)  # the hand-made pairs straddle the slab
    ax = force_network(Figure().add_subplot(), net, slab=0.2)
    drawn = sum(len(c.get_segments()) for c in ax.collections)
    # each kept pair once, plus the periodic copy of the contact across x
    assert drawn == inside.sum() + int(inside[0])


def test_a_run_lists_its_snapshots_in_the_collections(tmp_path):
    """execute() with the default snapshot_interval on a short run: snapshots at strain 0
    and of the final state, listed by the three .pvd files on a time axis of shear strain
    (the simulated time beside it as field data)."""
    from suspsim import runner
    from suspsim.config import Output
    from suspsim.io import read_run
    from suspsim.layout import RunPaths
    from suspsim.spec import resolve
    from suspsim.testing import small_run_config

    assert Output().snapshot_interval == 0.5
    cfg = small_run_config(n_particles=200, strain=0.06, viscous_number=0.2,
                           hydrodynamics={"rolling": False, "twist": False})
    cfg = cfg.model_copy(update={"output": cfg.output.model_copy(
        update={"snapshot_interval": 0.05, "steady_min_strain": 0.0})})
    ds = read_run(runner.execute(resolve(cfg), tmp_path, progress_label=None).path)
    folder = RunPaths(tmp_path, cfg.run_id).vtk
    assert ds.attrs["n_snapshots"] == 3  # strains 0 and 0.05, then the final state
    for series in vtk.SERIES:
        rows = collection(folder / f"{series}.pvd")
        assert [name for _, name in rows] == [f"{series}_{k:04d}.vtu" for k in range(3)]
        times = [t for t, _ in rows]
        assert times[0] == 0.0 and times == sorted(times) and len(set(times)) == 3
        assert times[-1] == pytest.approx(float(ds.strain_measured[-1]))
        assert times[1] == pytest.approx(0.05, abs=1e-3)  # the snapshot at strain 0.05
    box = meshio.read(folder / "box_0002.vtu")
    assert box.field_data["simulated_time"][0] == pytest.approx(float(ds.time[-1]))
    assert box.field_data["height"][0] == pytest.approx(float(ds.height[-1]))
