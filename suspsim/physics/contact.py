"""Contact law parameters (MODEL.md §3); the kernels are in _kernels/contact.py."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ContactLaw:
    """Parameters of the contact kernel (MODEL.md §3)."""

    stiffness: float  # κ = k_n / a [Pa]
    stiffness_ratio: float  # k_s / k_n
    friction: float  # tan of the friction angle
    roughness: float  # ε_r
    offset_mode: bool  # False: 'threshold', True: 'offset'
    restitution: float = 1.0  # 1: no normal damping

    @classmethod
    def from_material(cls, material, friction_angle: float | None = None) -> ContactLaw:
        """From config.Material; friction_angle [deg] overrides the material's (compaction)."""
        angle = material.friction_angle if friction_angle is None else friction_angle
        return cls(
            stiffness=material.stiffness,
            stiffness_ratio=material.stiffness_ratio,
            friction=math.tan(math.radians(angle)),
            roughness=material.roughness,
            offset_mode=material.roughness_mode == "offset",
            restitution=1.0 if material.restitution is None else material.restitution,
        )

    @property
    def reach(self) -> float:
        """Largest contact reach beyond touching, relative to the larger radius."""
        return 0.0 if self.offset_mode else self.roughness
