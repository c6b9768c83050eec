"""One re-mesh schedule for the terms that follow the spheres' configuration (lubrication
pairs, pore geometry): when to re-mesh, and one triangulation per re-mesh shared by them.

The schedule re-meshes every `interval` steps, or as soon as a sphere has moved more than
`displacement` times the smallest radius since the last mesh. The triangulation of a mesh
is computed on first use only (cut-off lubrication pairs need none), once for every term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._kernels import neighbours as kn
from ..state import State, checkpoint_attributes, restore_attributes
from .pfv.triangulation import Triangulation, triangulate


@dataclass(frozen=True)
class RemeshPolicy:
    """interval: steps between meshes; displacement: re-mesh early once a sphere moved this
    fraction of the smallest radius."""

    interval: int = 100
    displacement: float = 0.3


class Mesh:
    """The configuration of one re-mesh: positions x [n, 3] [m], radii [n] [m], the cell
    (length, width, height [m]), and its periodic regular triangulation, made on demand."""

    def __init__(self, x: np.ndarray, state: State, height: float):
        self.x = x
        self.radius = state.radius
        self.length, self.width, self.height = state.length, state.width, height
        self._tri: Triangulation | None = None

    @property
    def triangulation(self) -> Triangulation:
        if self._tri is None:
            self._tri = triangulate(self.x, self.radius, self.length, self.width, self.height)
        return self._tri


class RemeshSchedule:
    """Decides when the re-meshing terms re-mesh, and holds the mesh they use."""

    def __init__(self, policy: RemeshPolicy):
        self.policy = policy
        self.n_remesh = 0
        self._steps_since = 0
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
            self._mesh = Mesh(self.x_ref.copy(), state, self.mesh_height)
        return self._mesh

    def _new_mesh(self, state: State) -> Mesh:
        self.x_ref = state.x.copy()
        self.mesh_height = state.height
        self._mesh = Mesh(self.x_ref.copy(), state, state.height)
        self._steps_since = 0
        self.n_remesh += 1
        return self._mesh

    _CHECKPOINT = ("x_ref", "mesh_height", "n_remesh", "_steps_since")

    def checkpoint(self) -> dict[str, np.ndarray]:
        return checkpoint_attributes(self, self._CHECKPOINT)

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        restore_attributes(self, snap, self._CHECKPOINT)
        self._mesh = None
