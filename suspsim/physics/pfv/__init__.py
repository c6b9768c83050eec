"""DEM-PFV pore-pressure coupling (docs/model.md §5): triangulation, pore geometry, flow."""

from .triangulation import Triangulation, triangulate

__all__ = ["Triangulation", "triangulate"]
