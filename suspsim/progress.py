"""Progress of a run on a terminal (a self-overwriting status line) and, for other
processes, in a small JSON status file."""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from . import io


class Progress:
    """Progress of a run: one self-overwriting status line on a terminal (strain, steps/s,
    time left), silent when the stream is not a terminal (cron, job arrays); and, if
    `live` is given, a JSON status file refreshed every few seconds for other processes."""

    def __init__(self, target: float, label: str = "", stream=None, every: float = 1.0,
                 live: Path | None = None, show: bool = True):
        self.stream = sys.stderr if stream is None else stream
        self.active = show and self.stream.isatty()
        self.target, self.label, self.every = target, label, every
        self.live = live
        self.t0 = self.t_last = time.monotonic()
        self.t_live = -math.inf
        self.start = None  # (strain, steps) at the first update: a resumed run starts late

    def update(self, strain: float, steps: int) -> None:
        now = time.monotonic()
        if self.start is None:
            self.start = (strain, steps)
        elapsed = now - self.t0
        done = strain - self.start[0]
        rate = (steps - self.start[1]) / elapsed if elapsed > 0 else 0.0
        left = elapsed * (self.target - strain) / done if done > 0 else math.inf
        if self.live is not None and now - self.t_live > 2.0:
            self.t_live = now
            io.write_json_atomic({"strain": float(strain), "target": self.target,
                                  "steps": int(steps), "steps_per_s": float(rate),
                                  "pid": os.getpid()}, self.live)
        if not self.active or now - self.t_last < self.every:
            return
        self.t_last = now
        self.stream.write(
            f"\r{self.label} strain {strain:7.3f}/{self.target:g}  {rate:8.0f} steps/s  "
            f"{_duration(left)} left   "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.live is not None:
            self.live.unlink(missing_ok=True)
        if self.active:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h:d}:{m:02d}:{s:02d}"
