"""Files that are never half-written and always say whose they are: atomic writes (a
temporary beside the target, flushed, renamed, the folder flushed), the identity entries of
.npz files (checkpoints, final states, packings) and their checks, and moving an unreadable
or foreign file aside.

Every failure to write raises WriteError and every unreadable file CorruptFile, both naming
the file, so that a full disk or a truncated file is reported as such and never as a
traceback from the netCDF or zip layers; quarantine() moves an unreadable file aside.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np


class WriteError(OSError):
    """A file could not be written (full disk, read-only folder, ...): the message names
    the file and the reason; errno is the system's when there is one."""

    def __init__(self, path: Path, cause: BaseException):
        reason = getattr(cause, "strerror", None) or str(cause) or type(cause).__name__
        code = getattr(cause, "errno", None)
        if not isinstance(cause, OSError) and _nearly_full(Path(path).parent):
            # the netCDF / HDF5 layers say "HDF error" for a full disk
            reason, code = f"{reason}: {os.strerror(errno.ENOSPC)}", errno.ENOSPC
        super().__init__(code, f"cannot write {path}: {reason}")
        self.path = Path(path)

    def __str__(self) -> str:
        return self.strerror


class CorruptFile(Exception):
    """A result, checkpoint or packing file that cannot be read back (truncated, empty, not
    the right format): the message names it."""

    def __init__(self, path: Path, cause: BaseException | str):
        reason = cause if isinstance(cause, str) else (
            getattr(cause, "strerror", None) or str(cause) or type(cause).__name__)
        super().__init__(f"{path} is unreadable ({reason})")
        self.path = Path(path)


class ForeignFile(CorruptFile):
    """A readable file that is not the one its name promises: the dataset, checkpoint,
    final state or packing of another run or packing, or of a format this version does not
    know. Moved aside (by `run`) to <name>.foreign, not .corrupt: it may be worth keeping."""

    suffix = ".foreign"

    def __init__(self, path: Path, reason: str):
        Exception.__init__(self, f"{path} {reason}")
        self.path = Path(path)


# format versions of the .npz files a run writes (raise one when its content changes
# meaning), stored in the entry FORMAT_KEY; 1: before they carried their identity
CHECKPOINT_FORMAT = 2  # 2: identity and the accumulated shear wall time


PACKING_FORMAT = 2  # 2: identity


OWNER_KEY = "id/owner"  # .npz entry: the run id (checkpoint, final state) or packing id


FORMAT_KEY = "id/format"  # .npz entry: the format version


def identity_entries(owner: str, fmt: int) -> dict[str, np.ndarray]:
    """The entries that say whose an .npz file is (OWNER_KEY, FORMAT_KEY)."""
    return {OWNER_KEY: np.asarray(owner), FORMAT_KEY: np.asarray(fmt)}


def check_identity(arrays, path: Path, owner: str, fmt: int, what: str) -> bool:
    """Check the identity entries of an .npz file read as `arrays` (a dict or an open
    NpzFile): ForeignFile naming the file if it belongs to another `what` (run, packing)
    than `owner` or has a newer format than `fmt`. Returns False for a file written before
    files carried their identity (the caller checks what it can), True otherwise."""
    keys = arrays.files if hasattr(arrays, "files") else arrays
    if OWNER_KEY not in keys:
        return False
    try:
        stored, version = str(arrays[OWNER_KEY][()]), int(arrays[FORMAT_KEY][()])
    except (KeyError, ValueError, TypeError) as exc:
        raise CorruptFile(path, f"damaged identity entries: {exc}") from None
    if version > fmt:
        raise ForeignFile(path, f"has format {version}, newer than this suspsim reads "
                          f"({fmt}): written by a newer version")
    if stored != owner:
        raise ForeignFile(path, f"belongs to {what} {stored}, not to {what} {owner}")
    return True


def npz_identity(path: Path, owner: str, fmt: int, what: str) -> bool:
    """check_identity on an .npz file, reading its identity entries only (cheap: for
    listings); CorruptFile if it cannot be read."""
    with reading(path), np.load(path) as f:
        return check_identity(f, path, owner, fmt, what)


def _nearly_full(folder: Path, margin: int = 1 << 20) -> bool:
    """Whether the file system of `folder` has less than `margin` bytes left for us."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return False
    return st.f_bavail * st.f_frsize < margin


def quarantine(path: Path, cause: BaseException | None = None) -> Path:
    """Move an unreadable file aside to <name>.corrupt, or a file of another run or format
    (cause a ForeignFile) to <name>.foreign (replacing an older one), so that it is
    recomputed and can still be inspected; returns the new path."""
    path = Path(path)
    target = corrupt_path(path, getattr(cause, "suffix", ".corrupt"))
    os.replace(path, target)
    return target


def corrupt_path(path: Path, suffix: str = ".corrupt") -> Path:
    """Where quarantine() puts `path`."""
    return Path(path).with_name(Path(path).name + suffix)


def aside_paths(path: Path) -> list[Path]:
    """The files quarantine() made of `path` that exist (.corrupt, .foreign)."""
    return [p for p in (corrupt_path(path), corrupt_path(path, ForeignFile.suffix))
            if p.exists()]


@contextmanager
def atomic_file(path: Path):
    """Yield a temporary path beside `path`; on success flush it to disk, make it readable
    like a normal new file (mkstemp creates mode 0600, which would hide results from the
    other users of a shared machine), rename it to `path` and flush the folder (so that
    the rename survives a power cut); on any error remove it. Readers never see a partial
    file and a crash never corrupts an existing one (a kill leaves the temporary,
    .<name>.*.tmp, which remove_temporaries clears). Any failure of the write (of the
    block's body too: the netCDF and zip layers report a full disk in their own words) is
    raised as WriteError naming `path`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise WriteError(path, exc) from exc
    try:
        yield Path(tmp)
        _fsync(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        _fsync(path.parent)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, Exception) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from exc
        raise


def _fsync(path: Path) -> None:
    """Flush a file's data, or a folder's entries, to disk (whoever wrote them)."""
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if Path(path).is_dir() else 0)
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporaries(path: Path) -> list[Path]:
    """The temporary files atomic_file left beside `path` (a write killed midway)."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    return sorted(path.parent.glob(f".{glob_escape(path.name)}.*.tmp"))


def glob_escape(text: str) -> str:
    """`text` with the glob wildcards quoted."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


def remove_temporaries(paths) -> int:
    """Remove the temporaries left beside each of `paths` by killed writes; the caller
    holds the claim on them (no live write of its own is under way). Returns how many."""
    removed = 0
    for path in paths:
        for tmp in temporaries(path):
            try:
                tmp.unlink()
                removed += 1
            except OSError:
                pass  # not ours to remove, or gone: harmless either way
    return removed


def _umask() -> int:
    mask = os.umask(0o022)  # reading the umask means setting it: put it straight back
    os.umask(mask)
    return mask


@contextmanager
def reading(path: Path):
    """Any failure to read `path` but its absence or a lack of permission (PermissionError:
    the file may be fine, another user's) becomes CorruptFile naming it (netCDF4, HDF5,
    zipfile, zlib and numpy raise OSError, RuntimeError, ValueError, ...)."""
    try:
        yield
    except (FileNotFoundError, PermissionError, CorruptFile):
        raise
    except Exception as exc:  # noqa: BLE001 - see the docstring
        raise CorruptFile(path, exc) from None


def not_permitted(path: Path) -> str:
    """What to say of a file this user may not read: not corrupt, left alone."""
    return (f"{path} cannot be read by this user (permission denied): another user's file? "
            "Not corrupt: left as it is")


def write_checkpoint(arrays: dict[str, np.ndarray], path: Path, compressed: bool = False,
                     ) -> None:
    """Write a run's checkpoint as .npz atomically (see atomic_file), flushed to disk: a
    kill during the write leaves the previous checkpoint intact. compressed: zlib (for
    the final states kept on disk)."""
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:  # atomic_file flushes it
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def read_checkpoint(path: Path) -> dict[str, np.ndarray]:
    """All arrays of a checkpoint (or any .npz); CorruptFile if it cannot be read whole."""
    with reading(path), np.load(path) as f:
        return {k: f[k] for k in f.files}


def check_npz(path: Path) -> None:
    """Cheap check that an .npz is a complete zip archive (its directory, at the end of the
    file, is there: a truncated file fails); CorruptFile if not (PermissionError if it
    cannot be opened for lack of permission). read_checkpoint checks everything."""
    try:
        with zipfile.ZipFile(path) as z:
            if not z.namelist():
                raise CorruptFile(path, "no arrays")
    except (FileNotFoundError, PermissionError):
        raise
    except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise CorruptFile(path, exc) from None


def write_json_atomic(data: dict, path: Path) -> None:
    """Write a small JSON file atomically (see atomic_file)."""
    with atomic_file(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh)
