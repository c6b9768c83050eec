"""Where a campaign's files live in its output folder.

    DIR/runs/<run_id>.nc            the run dataset (its presence means the run ended)
    DIR/checkpoints/<run_id>.npz    checkpoint of a shear in progress
    DIR/final/<run_id>.npz          final state of a finished run (compressed; it extends)
    DIR/status/<run_id>.json        strain of a shearing run, refreshed every few seconds
    DIR/snapshots/<run_id>/         VTK files of the spheres and the interaction network
    DIR/packings/<packing_id>.npz   prepared packings, shared by the runs that can use them
    DIR/steady.nc                   the collected steady states
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class RunPaths:
    """The files of one run in a campaign output folder."""

    out_dir: Path
    run_id: str

    @property
    def dataset(self) -> Path:
        return Path(self.out_dir) / "runs" / f"{self.run_id}.nc"

    @property
    def checkpoint(self) -> Path:
        return Path(self.out_dir) / "checkpoints" / f"{self.run_id}.npz"

    @property
    def status(self) -> Path:
        """Small JSON file a shearing run refreshes with its strain (read by `suspsim list`
        and the campaign display); removed when the run ends."""
        return Path(self.out_dir) / "status" / f"{self.run_id}.json"

    @property
    def final_state(self) -> Path:
        """Compressed checkpoint of a finished run before its last sample, from which a run
        of the same id to a longer strain continues."""
        return Path(self.out_dir) / "final" / f"{self.run_id}.npz"

    @property
    def vtk(self) -> Path:
        """Folder of the run's VTK files (particles_NNNN.vtu, network_NNNN.vtu)."""
        return Path(self.out_dir) / "snapshots" / self.run_id

    @property
    def packings(self) -> Path:
        """Folder of the prepared packings (shared by the campaign's runs)."""
        return packings_dir(self.out_dir)


def packings_dir(out_dir: Path) -> Path:
    return Path(out_dir) / "packings"


def runs_dir(out_dir: Path) -> Path:
    return Path(out_dir) / "runs"


def steady_path(out_dir: Path) -> Path:
    return Path(out_dir) / "steady.nc"
