"""Where a campaign's files live in its output folder.

    DIR/runs/<run_id>.nc            the run dataset (its presence means the run ended)
    DIR/checkpoints/<run_id>.npz    checkpoint of a shear in progress
    DIR/final/<run_id>.npz          final state of a finished run (compressed; it extends)
    DIR/attempts/<run_id>.nc        dataset of an attempt that failed, or reached less
                                    strain, while a finished dataset of the run was kept
    DIR/status/<run_id>.json        strain of a shearing run, refreshed every few seconds
    DIR/snapshots/<run_id>/         VTK files of the spheres and the interaction network
    DIR/packings/<packing_id>.npz   prepared packings, shared by the runs that can use them
    DIR/packings/<packing_id>.lock  claim on making that packing (lease.Lease; kept)
    DIR/leases/<run_id>.lock        claim on the run by the process computing it (kept)
    DIR/leases/<run_id>.json        who holds that claim: host, PID, heartbeat
    DIR/steady.nc                   the collected steady states

An unreadable result, checkpoint or packing is moved aside to <its name>.corrupt, one of
another run or packing (its recorded identity differs: files.ForeignFile) to
<its name>.foreign, and recomputed.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

# the folders a run writes into (snapshots/ holds one folder per run, made when needed)
WRITTEN = ("runs", "checkpoints", "status", "packings", "leases", "snapshots")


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
    def attempt(self) -> Path:
        """Dataset of the last attempt that did not replace the run's finished dataset (it
        failed, or reached less strain): kept beside it, for its reason."""
        return Path(self.out_dir) / "attempts" / f"{self.run_id}.nc"

    @property
    def vtk(self) -> Path:
        """Folder of the run's VTK files (particles_NNNN.vtu, network_NNNN.vtu)."""
        return Path(self.out_dir) / "snapshots" / self.run_id

    @property
    def lease(self) -> Path:
        """Lock file of the run's claim (lease.Lease; its holder record is beside it)."""
        return Path(self.out_dir) / "leases" / f"{self.run_id}.lock"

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


def check_writable(out_dir: Path) -> None:
    """Make the output folder and those a run writes into, and write and remove a file in
    each; raise OSError naming the first folder that cannot be written (a file in the way,
    a read-only folder or file system, no permission) before any work starts."""
    for folder in (Path(out_dir), *(Path(out_dir) / name for name in WRITTEN)):
        if folder.exists() and not folder.is_dir():
            raise OSError(f"cannot write into {folder}: it is a file, not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
            # os.access says yes to root even on a read-only file system: really write
            fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise OSError(f"cannot write into {folder}: {exc.strerror or exc}") from None
