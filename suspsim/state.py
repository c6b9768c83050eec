"""State of a shear cell: plain numpy arrays for the spheres, the plates' kinematics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FREE, BOTTOM, TOP = 0, 1, 2  # group codes: free sphere, glued to bottom / top plate


@dataclass
class State:
    """Spheres between a fixed bottom plate (y = 0) and a mobile top plate (y = height).

    x, v, omega: ndarray [n, 3] positions [m], velocities [m/s], angular velocities [rad/s];
    radius, mass, inertia: [n] [m], [kg], [kg m²]; group: [n] int8 (FREE, BOTTOM, TOP).
    length, width: periodic lengths in x and z [m]; height: top plate position [m];
    plate_vy: top plate y velocity [m/s]; plate_speed: V, the relative x speed of the plates
    [m/s] (top at +V/2, bottom at −V/2); plate_accel: [3] last acceleration of the top plate
    [m/s²] (x: half the rate of change of V); time [s], strain.
    """

    x: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    group: np.ndarray
    length: float
    width: float
    height: float
    plate_vy: float = 0.0
    plate_speed: float = 0.0
    plate_accel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    time: float = 0.0
    strain: float = 0.0

    @classmethod
    def from_spheres(
        cls, x: np.ndarray, radius: np.ndarray, density: float, length: float, width: float,
        height: float, group: np.ndarray | None = None,
    ) -> State:
        """Spheres at rest; mass ρ (4/3)π a³ and moment of inertia (2/5) m a²."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        radius = np.ascontiguousarray(radius, dtype=np.float64)
        mass = density * 4.0 / 3.0 * np.pi * radius**3
        n = len(radius)
        return cls(
            x=x.copy(),
            v=np.zeros((n, 3)),
            omega=np.zeros((n, 3)),
            radius=radius,
            mass=mass,
            inertia=0.4 * mass * radius**2,
            group=np.zeros(n, np.int8) if group is None else np.asarray(group, np.int8).copy(),
            length=float(length),
            width=float(width),
            height=float(height),
        )

    @property
    def n(self) -> int:
        return len(self.radius)

    @property
    def area(self) -> float:
        """Plate area S = L W [m²]."""
        return self.length * self.width

    @property
    def volume(self) -> float:
        """Cell volume L W H [m³]."""
        return self.length * self.width * self.height


def checkpoint_attributes(obj, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Copies of the named attributes of obj, as arrays (for checkpoints)."""
    return {k: np.array(getattr(obj, k)) for k in names}


def restore_attributes(obj, snap: dict[str, np.ndarray], names: tuple[str, ...]) -> None:
    """Inverse of checkpoint_attributes (0-d arrays come back as scalars)."""
    for k in names:
        value = snap[k]
        setattr(obj, k, value[()] if value.ndim == 0 else value.copy())


def branch_vectors(
    x: np.ndarray, pi: np.ndarray, pj: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Minimum-image branch vectors x_j − x_i [m], ndarray [p, 3], for x [n, 3] and pairs
    pi, pj [p]; the array version of _kernels.neighbours.pair_branch (same shift rule)."""
    b = x[pj] - x[pi]
    for axis, period in ((0, length), (2, width)):
        d = b[:, axis]
        b[:, axis] = np.where(
            d >= 0.5 * period, d - period, np.where(d < -0.5 * period, d + period, d)
        )
    return b
