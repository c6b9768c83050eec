"""One re-mesh schedule for the terms that follow the spheres' configuration (lubrication
pairs, pore geometry): when to re-mesh, and one triangulation per re-mesh shared by them.

The schedule re-meshes every `interval` steps, or as soon as a sphere has moved more than
`displacement` times the smallest radius since the last mesh. The triangulation of a mesh
is computed on first use only (cut-off lubrication pairs need none), once for every term.

Each triangulation starts from the band of periodic images its predecessor needed (times
BAND_MARGIN), not from the default band: in dilated steady shear the default is too narrow
for a tetrahedron or two near a periodic face at about half of the re-meshes, and each of
those cost a second Qhull run on a wider band. The tetrahedra are the same either way (they
are certified); their order, and the round-off of the centre hints, can differ, which
moves the pore geometry's numbering only: the hint is checkpointed, so that a resumed run
rebuilds its mesh exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._kernels import neighbours as kn
from ..state import State, checkpoint_attributes, restore_attributes
from .pfv import flips
from .pfv.triangulation import Triangulation, triangulate

# the next mesh's first band of periodic images: this times the band its predecessor needed
# (the tetrahedra near the faces change little from one re-mesh to the next)
BAND_MARGIN = 1.1


@dataclass(frozen=True)
class RemeshPolicy:
    """interval: steps between meshes; displacement: re-mesh early once a sphere moved this
    fraction of the smallest radius; method: "rebuild" (Qhull at every mesh) or "flips" (the
    last mesh's triangulation updated where it can be, physics/pfv/flips.py)."""

    interval: int = 100
    displacement: float = 0.3
    method: str = "rebuild"


class Mesh:
    """The configuration of one re-mesh: positions x [n, 3] [m], radii [n] [m], the cell
    (length, width, height [m]), and its periodic regular triangulation, made on demand
    from a first band of periodic images band_hint [m] (0: the default); with method
    "flips", by flips of the previous mesh's triangulation (previous, if it was made) where
    they succeed, and in canonical form either way."""

    def __init__(self, x: np.ndarray, state: State, height: float, band_hint: float = 0.0,
                 method: str = "rebuild", previous: Triangulation | None = None):
        self.x = x
        self.radius = state.radius
        self.length, self.width, self.height = state.length, state.width, height
        self.band_hint = band_hint
        self.method = method
        self._previous = previous
        self._tri: Triangulation | None = None

    @property
    def triangulation(self) -> Triangulation:
        if self._tri is None:
            tri = None
            if self._previous is not None:
                tri = flips.update(self._previous, self.x, self.radius, self.length,
                                   self.width, self.height)
                self._previous = None  # not kept beyond this mesh
            if tri is None:
                tri = triangulate(self.x, self.radius, self.length, self.width, self.height,
                                  band_hint=self.band_hint)
                if self.method == "flips":
                    tri = flips.canonical(tri)
            self._tri = tri
        return self._tri

    def next_band_hint(self) -> float:
        """The first band [m] for the next mesh: BAND_MARGIN × the band this one needed, if
        it was triangulated (0, the default band, if not)."""
        return 0.0 if self._tri is None else BAND_MARGIN * self._tri.band_needed


class RemeshSchedule:
    """Decides when the re-meshing terms re-mesh, and holds the mesh they use."""

    def __init__(self, policy: RemeshPolicy):
        self.policy = policy
        self.n_remesh = 0
        self._steps_since = 0
        self.band_hint = 0.0  # the current mesh's first band [m]
        self.next_band_hint = 0.0  # the next mesh's, from a checkpoint (no mesh yet) [m]
        self._mesh: Mesh | None = None

    def start(self, state: State) -> Mesh:
        """The first mesh, of the current configuration."""
        return self._new_mesh(state)

    def due(self, state: State) -> bool:
        """Count one step; True when the terms must re-mesh before this step's forces."""
        self._steps_since += 1
        if self._steps_since >= self.policy.interval:
            return True
        limit = self.policy.displacement * state.radius.min()
        return kn.max_displacement_sq(state.x, self.x_ref, state.length, state.width) > limit**2

    def remesh(self, state: State) -> Mesh:
        """A new mesh of the current configuration."""
        return self._new_mesh(state)

    def current(self, state: State) -> Mesh:
        """The mesh of the last re-mesh (rebuilt from its positions after a restore)."""
        if self._mesh is None:
            self._mesh = Mesh(self.x_ref.copy(), state, self.mesh_height, self.band_hint,
                              self.policy.method)
        return self._mesh

    def _new_mesh(self, state: State) -> Mesh:
        self.band_hint = self._next_band_hint()
        self.x_ref = state.x.copy()
        self.mesh_height = state.height
        # the last mesh's triangulation, if it was made (cut-off pairs without pore pressure
        # make none)
        previous = (self._mesh._tri if self.policy.method == "flips" and self._mesh is not None
                    else None)
        self._mesh = Mesh(self.x_ref.copy(), state, state.height, self.band_hint,
                          self.policy.method, previous)
        self._steps_since = 0
        self.n_remesh += 1
        return self._mesh

    def _next_band_hint(self) -> float:
        # after a restore the mesh is rebuilt only if a term asks for it (the pore flow);
        # the lubrication pairs come back from the checkpoint: then the stored value
        return self.next_band_hint if self._mesh is None else self._mesh.next_band_hint()

    _CHECKPOINT = ("x_ref", "mesh_height", "n_remesh", "_steps_since", "band_hint")

    def checkpoint(self) -> dict[str, np.ndarray]:
        return {**checkpoint_attributes(self, self._CHECKPOINT),
                "next_band_hint": np.array(self._next_band_hint())}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        # checkpoints written before the band hints: the default band, as then
        snap = {"band_hint": np.array(0.0), "next_band_hint": np.array(0.0), **snap}
        restore_attributes(self, snap, (*self._CHECKPOINT, "next_band_hint"))
        self._mesh = None
