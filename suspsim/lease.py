"""Claims on shared work in a campaign folder: computing a run, making a packing.

A process that computes a run (or makes a packing) holds a Lease on it, so that the other
processes working on the same folder (a pool, job-array tasks, a second `suspsim run`, Dask
workers; on one host or several) skip that run, or wait for that packing, instead of
computing it twice. A Lease is two things:

- an OS lock on <name>.lock, taken without waiting (filelock.FileLock: flock(2) on Unix,
  released by the kernel when its holder dies, even by SIGKILL, so that a crashed holder
  never blocks anyone; the file itself stays, empty and harmless, so that every contender
  locks the same inode);
- a holder record <name>.json (host, PID, start, heartbeat), written once the lock is taken,
  refreshed every HEARTBEAT s by a thread and removed on release. It tells `suspsim list`
  who holds the claim, and it guards file systems whose locks do not reach other hosts: a
  record of another host whose heartbeat is younger than STALE_AFTER counts as held even
  when the lock was free. A record of a dead process on this host, or of another host with
  an older heartbeat, is stale: the claim is taken over.

The heartbeat is wall-clock time compared across hosts: their clocks must agree to a small
fraction of STALE_AFTER (NTP does). A heartbeat more than STALE_AFTER in the future is stale
too, and shown as such. Displays (`suspsim list`) probe the OS lock where they can: a held
lock is a live claim whatever its record says (a suspended holder stops beating), a free
one is none on this host (the PID of a record may have been recycled).
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Self

from filelock import FileLock, Timeout

from . import files

HEARTBEAT = 10.0  # s between refreshes of a holder record
STALE_AFTER = 120.0  # s: a record whose heartbeat is older belongs to no live holder
CLOCK_SLACK = 1.0  # s: a heartbeat that far in the future is said to be so
PROBE_WAIT = 0.2  # s a claim waits for a lock that is busy before it counts as held
HOST = socket.gethostname()


@dataclass(frozen=True)
class Holder:
    """Who holds a claim: host, PID, start and last heartbeat (Unix time [s]), a token
    telling two holds of one process apart."""

    host: str
    pid: int
    started: float
    heartbeat: float
    token: str = ""

    def describe(self, now: float | None = None) -> str:
        if not self.host:
            return "another process (no holder record yet)"
        age = (time.time() if now is None else now) - self.heartbeat
        if age < -CLOCK_SLACK:
            return (f"{self.host} pid {self.pid} (heartbeat {-age:.0f} s in the future: "
                    "that host's clock is wrong)")
        return f"{self.host} pid {self.pid} (heartbeat {max(age, 0.0):.0f} s ago)"

    def alive(self, now: float | None = None) -> bool:
        """Whether the holder still computes: on this host, its process exists and beats;
        on another, its heartbeat is younger than STALE_AFTER. A heartbeat further in the
        future than STALE_AFTER is stale too (a wrong clock must not block a run for as
        long as it is wrong)."""
        age = (time.time() if now is None else now) - self.heartbeat
        fresh = -STALE_AFTER < age < STALE_AFTER
        if self.host != HOST:
            return fresh
        return fresh and pid_alive(self.pid)


UNKNOWN = Holder("", 0, 0.0, 0.0)  # the lock is held but its record is not written yet


def pid_alive(pid: int) -> bool:
    """Whether process `pid` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def record_path(lock_path: Path) -> Path:
    return Path(lock_path).with_suffix(".json")


def read_holder(lock_path: Path) -> Holder | None:
    """The holder record beside `lock_path`, or None (none, or unreadable: a record is
    replaced atomically, so an unreadable one was damaged and names nobody)."""
    try:
        data = json.loads(record_path(lock_path).read_text())
        return Holder(str(data["host"]), int(data["pid"]), float(data["started"]),
                      float(data["heartbeat"]), str(data.get("token", "")))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def live_holder(lock_path: Path) -> Holder | None:
    """The live holder of a claim (for displays), or None. The OS lock decides where it
    can be probed: held, the claim is live whatever its record says (a suspended holder
    stops beating but keeps it); free, no process of this host holds it (a PID in a record
    may have been recycled), and only a fresh record of another host counts. Without a
    probe (no lock file: nobody ever claimed it; or no permission to open it) the record
    alone decides."""
    holder = read_holder(lock_path)
    held = lock_held(lock_path)
    if held is True:
        return holder if holder is not None else UNKNOWN
    if held is False:
        return holder if holder is not None and holder.host != HOST and holder.alive() else None
    return holder if holder is not None and holder.alive() else None


def lock_held(lock_path: Path) -> bool | None:
    """Whether the OS lock of a claim is held by some process (True / False), or None
    when it cannot be probed without writing (no lock file yet, no permission)."""
    path = Path(lock_path)
    if not path.is_file() or not os.access(path, os.R_OK | os.W_OK):
        return None
    lock = FileLock(str(path), thread_local=False)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return True
    except OSError:
        return None
    lock.release()
    return False


class Lease:
    """A claim on <lock_path> (see the module docstring). try_acquire() never waits;
    release() is idempotent. Use one Lease object per claim."""

    def __init__(self, lock_path: Path):
        self.path = Path(lock_path)
        self.record = record_path(self.path)
        # thread_local=False: the claim belongs to the process (any thread may release it)
        self._lock = FileLock(str(self.path), thread_local=False)
        self._held = False
        self._mine: Holder | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.took_over: Holder | None = None  # the stale holder replaced, if any

    @property
    def held(self) -> bool:
        return self._held

    def try_acquire(self) -> Holder | None:
        """Take the claim now (waiting PROBE_WAIT at most): None when taken, else the
        holder that has it (UNKNOWN when its record is not there yet). Raises OSError if the
        lock file cannot be made."""
        if self._held:
            return None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            # a short wait, not none: a display probing the lock (lock_held) holds it for
            # an instant, which must not look like a holder
            self._lock.acquire(timeout=PROBE_WAIT)
        except Timeout:
            holder = read_holder(self.path)
            return holder if holder is not None else UNKNOWN
        previous = read_holder(self.path)
        if previous is not None and previous.host != HOST and previous.alive():
            # free lock, fresh record of another host: that host's lock does not reach us
            self._lock.release()
            return previous
        # a record left here is stale: this host's locks are reliable, so its holder let
        # go (it died) whatever its PID is now; another host's stopped beating
        self.took_over = previous
        now = time.time()
        self._mine = Holder(HOST, os.getpid(), now, now, secrets.token_hex(8))
        try:
            self._write(now)
        except OSError:
            self._lock.release()
            raise
        self._held = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._beat, name=f"lease {self.path.name}",
                                        daemon=True)
        self._thread.start()
        return None

    def release(self) -> None:
        """Give the claim up: stop the heartbeat, remove the record (if it is still ours),
        release the lock."""
        if not self._held:
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        try:
            current = read_holder(self.path)
            if current is not None and current.token == self._mine.token:
                self.record.unlink(missing_ok=True)
        finally:
            self._held = False
            self._lock.release()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _write(self, now: float) -> None:
        self._mine = Holder(**{**asdict(self._mine), "heartbeat": now})
        files.write_json_atomic(asdict(self._mine), self.record)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT):
            try:
                self._write(time.time())
            except OSError:
                pass  # a full disk: the OS lock still holds on this host; retried next beat
