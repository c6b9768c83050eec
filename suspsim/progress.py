"""Progress of runs and campaigns.

Two levels:

- Progress: one run, in the process that computes it. It writes the run's live status file
  (DIR/status/<run_id>.json: strain, target, steps, steps/s, time left, pid) every few
  seconds for the other processes, and hands the same figures to an optional callback at
  every sample. A self-overwriting status line on a terminal is there for direct use of
  runner.execute only; campaigns never turn it on (their parent process shows the runs).
- CampaignProgress: the campaign, in the parent process, the only one that writes to the
  terminal. It knows the runs to do and their outcomes, and reads the running runs' live
  status files (serial runs hand their figures over directly). On a terminal it draws a
  rich display: a campaign bar (done / running / failed, time left) and one line per
  running run, with the log messages printed above it. Elsewhere (a batch log) it writes
  one plain line per running run every `log_every` seconds, e.g.
  `[12:03:01] task 3 (ab12cd34ef56) strain 2.41/6 412 steps/s ETA 0:04:10 (run 4 of 12)`.

A display never breaks a run: an exception in it is reported once as a warning and turns
the display off; log messages are then written plainly.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from . import files
from .lease import live_holder


class Progress:
    """Progress of one run. Every `update` (at each sample of the shear): the live status
    file `live` (if given) is rewritten when it is older than LIVE_EVERY s, `on_update`
    (if given) receives the same figures as a dict, and, when `show` and the stream is a
    terminal, a self-overwriting line tells strain, steps/s and time left. A failure of
    one of the three (a full disk, a broken callback) turns that one off with a warning;
    the run goes on."""

    LIVE_EVERY = 2.0  # s between rewrites of the live status file

    def __init__(self, target: float, label: str = "", stream=None, every: float = 1.0,
                 live: Path | None = None, show: bool = True,
                 on_update: Callable[[dict], None] | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.active = show and _isatty(self.stream)
        self.target, self.label, self.every = target, label, every
        self.live = self._live_path = live  # (live: None once its writing failed)
        self.on_update = on_update
        self.t0 = self.t_last = time.monotonic()
        self.t_live = -math.inf
        self.start = None  # (strain, steps) at the first update: a resumed run starts late
        self.broken = False  # the terminal line failed

    def update(self, strain: float, steps: int) -> None:
        try:
            info = self._figures(strain, steps)
        except Exception as exc:  # noqa: BLE001 - progress must never stop a run
            self.live = self.on_update = None
            self.active = False
            _warn_once(self.stream, exc)
            return
        now = time.monotonic()
        if self.live is not None and now - self.t_live > self.LIVE_EVERY:
            self.t_live = now
            try:
                files.write_json_atomic(info, self.live)
            except Exception as exc:  # noqa: BLE001
                self.live = None  # (the status file is a display, not a result)
                _warn_once(self.stream, exc)
        if self.on_update is not None:
            try:
                self.on_update(info)
            except Exception as exc:  # noqa: BLE001
                self.on_update = None
                _warn_once(self.stream, exc)
        if self.active and not self.broken and now - self.t_last >= self.every:
            self.t_last = now
            try:
                self.stream.write(
                    f"\r{self.label} strain {strain:7.3f}/{self.target:g}  "
                    f"{info['steps_per_s']:8.0f} steps/s  "
                    f"{_duration(math.inf if info['eta_s'] is None else info['eta_s'])} left   ")
                self.stream.flush()
            except Exception as exc:  # noqa: BLE001
                self.broken = True
                _warn_once(self.stream, exc)

    def _figures(self, strain: float, steps: int) -> dict:
        """The live figures: strain, target, steps, steps/s and time left [s] (None while
        unknown) since the first update, the strain at the first update, the process."""
        now = time.monotonic()
        if self.start is None:
            self.start = (strain, steps)
        elapsed = now - self.t0
        done = strain - self.start[0]
        rate = (steps - self.start[1]) / elapsed if elapsed > 0 else 0.0
        left = elapsed * (self.target - strain) / done if done > 0 else math.inf
        return {"strain": float(strain), "target": self.target, "steps": int(steps),
                "steps_per_s": float(rate), "eta_s": left if math.isfinite(left) else None,
                "start_strain": float(self.start[0]), "pid": os.getpid()}

    def close(self) -> None:
        if self._live_path is not None:
            with contextlib.suppress(OSError):  # (a failed write was reported already)
                self._live_path.unlink(missing_ok=True)
        try:
            if self.active and not self.broken:
                self.stream.write("\n")
                self.stream.flush()
        except Exception as exc:  # noqa: BLE001
            _warn_once(self.stream, exc)


@dataclass
class RunRow:
    """What the campaign display knows of one run to do: its task, run id, position among
    the runs to do (1-based), live status file and claim file, and its state: 'waiting',
    'running', or the outcome ('done', 'unsteady', 'failed', 'skipped', 'interrupted')."""

    task: int
    run_id: str
    index: int
    status_file: Path | None = None
    lease_file: Path | None = None
    state: str = "waiting"
    info: dict | None = None  # the run's latest live figures (Progress.update's dict)
    writing: bool = False  # its live file is gone: the shear is over, the results follow
    row: object = None  # its line in the rich display

    @property
    def name(self) -> str:
        return f"task {self.task} ({self.run_id})"

    def fraction(self) -> float:
        """The share of this run's work of this invocation that is done, 0 to 1."""
        if self.state not in ("waiting", "running") or self.writing:
            return 1.0
        info = self.info
        if not info:
            return 0.0
        start = float(info.get("start_strain", 0.0))
        span = float(info["target"]) - start
        return min(max((float(info["strain"]) - start) / span, 0.0), 1.0) if span > 0 else 1.0

    def detail(self) -> str:
        info = self.info
        if self.writing:
            return "writing its results"
        if not info:
            return "preparing"
        eta = info.get("eta_s")
        return (f"strain {info['strain']:.3g}/{info['target']:g} "
                f"{info.get('steps_per_s', 0.0):.0f} steps/s "
                f"ETA {_duration(math.inf if eta is None else float(eta))}")


FINISHED_STATES = ("done", "unsteady", "failed", "skipped", "interrupted")


class CampaignProgress:
    """The campaign's progress and log messages, in the parent process (see the module
    docstring). `log_every` [s]: the interval of the plain progress lines when the stream
    is not a terminal (0: none). `quiet`: no progress, and only the log messages that are
    errors or warnings. `tty`: force (True) or refuse (False) the terminal display
    (default: whether the stream is a terminal). `clock` [s, monotonic] and `wall` [s,
    Unix time] are replaceable for tests.

    Use: begin(rows) once the runs are known; started(task) when a run of this process
    starts, update(task, info) with its live figures (the serial path), poll(candidates)
    in the loop of an executor (reads the candidates' live status files), finished(task,
    status) for each outcome, log(msg) for every message, close() at the end."""

    def __init__(self, stream=None, log_every: float = 60.0, quiet: bool = False,
                 tty: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time):
        self.stream = sys.stderr if stream is None else stream
        self.log_every = float(log_every)
        self.quiet = quiet
        self.tty = _isatty(self.stream) if tty is None else tty
        self.clock, self.wall = clock, wall
        self.rows: dict[int, RunRow] = {}
        self.broken = False
        self._rich = None  # rich.progress.Progress while the terminal display is on
        self._bar = None
        self._t0 = 0.0
        self._wall0 = 0.0
        self._next_log = math.inf
        self._next_read = self._next_draw = -math.inf
        self._candidates: set[int] = set()

    # -- the campaign's hooks -----------------------------------------------------------
    def begin(self, rows: Iterable[RunRow]) -> None:
        self._guard(self._begin, list(rows))

    def started(self, task: int) -> None:
        self._guard(self._set, task, state="running")
        self._guard(self._tick)

    def update(self, task: int, info: dict) -> None:
        self._guard(self._set, task, state="running", info=info)
        self._guard(self._tick)

    def finished(self, task: int, status: str) -> None:
        self._guard(self._finish, task, status)

    def poll(self, candidates: Iterable[int] | None = None) -> None:
        """Refresh from the live status files of `candidates` (tasks that may be running;
        default: every run not finished) and write the progress lines that are due."""
        self._guard(self._poll, candidates)

    def close(self) -> None:
        if self._rich is not None:
            try:
                for row in self.rows.values():
                    if row.row is not None:
                        self._rich.remove_task(row.row)
                        row.row = None
                self._refresh_bar()
                self._rich.stop()
            except Exception as exc:  # noqa: BLE001
                self._break(exc)
            self._rich = None

    def log(self, msg: str) -> None:
        """Print a message (on stderr, above the terminal display if it is on); when quiet,
        only errors and warnings."""
        if self.quiet and not important(msg):
            return
        msg = terminal_safe(msg)
        if self._rich is not None and not self.broken:
            try:
                from rich.text import Text

                self._rich.console.print(Text(msg), soft_wrap=True)
                return
            except Exception as exc:  # noqa: BLE001
                self._break(exc)
        with contextlib.suppress(Exception):  # nowhere left to say it
            print(msg, file=self.stream, flush=True)

    # -- internals ------------------------------------------------------------------------
    def _guard(self, method, *args, **kwargs) -> None:
        if self.broken:
            return
        try:
            method(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - the display must never stop a campaign
            self._break(exc)

    def _break(self, exc: Exception) -> None:
        if self.broken:
            return
        self.broken = True
        rich, self._rich = self._rich, None
        if rich is not None:
            with contextlib.suppress(Exception):
                rich.stop()
        _warn_once(self.stream, exc)

    def _begin(self, rows: list[RunRow]) -> None:
        self.rows = {r.task: r for r in rows}
        self._t0, self._wall0 = self.clock(), self.wall()
        plain = self.log_every > 0 and not self.tty and not self.quiet
        self._next_log = self._t0 + self.log_every if plain else math.inf
        if self.quiet or not self.tty:
            return
        from rich.console import Console
        from rich.progress import BarColumn, TextColumn
        from rich.progress import Progress as RichProgress

        console = Console(file=self.stream, force_terminal=True, highlight=False)
        self._rich = RichProgress(
            TextColumn("{task.description}"), BarColumn(bar_width=20),
            # the time left first: a narrow terminal crops the end of the line
            TextColumn("{task.fields[detail]}"), console=console, refresh_per_second=4,
            # the runs' in-process messages (numba, warnings) go above the display too
            redirect_stdout=False, redirect_stderr=True,
        )
        self._bar = self._rich.add_task("runs", total=max(len(self.rows), 1), detail="")
        self._rich.start()
        self._refresh_bar()

    def _set(self, task: int, state: str, info: dict | None = None) -> None:
        row = self.rows.get(task)
        if row is None or row.state in FINISHED_STATES:
            return
        row.state = state
        if info is not None:
            row.info = info

    def _finish(self, task: int, status: str) -> None:
        row = self.rows.get(task)
        if row is None:
            return
        row.state = status if status in FINISHED_STATES else "failed"
        if self._rich is not None:
            if row.row is not None:
                self._rich.remove_task(row.row)
                row.row = None
            self._refresh_bar()

    def _poll(self, candidates: Iterable[int] | None) -> None:
        self._candidates = set(self.rows) if candidates is None else set(candidates)
        self._tick()

    def _tick(self) -> None:
        now = self.clock()
        due = now >= self._next_log
        if self._rich is not None and now >= self._next_draw:
            self._next_draw = now + 0.25
            if now >= self._next_read:  # the files are rewritten every few seconds only
                self._next_read = now + 1.0
                self._read()
            self._refresh_rows()
        if due:
            self._read()
            self._next_log = now + self.log_every
            self._write_lines()

    def _read(self) -> None:
        """The live figures of the candidates, from their status files when written in
        this invocation (an older one is a stopped process's); a candidate whose claim is
        held without a status file is preparing."""
        for task in self._candidates:
            row = self.rows.get(task)
            if row is None or row.state in FINISHED_STATES:
                continue
            info = _read_live(row.status_file, self._wall0)
            if info is not None:
                row.state, row.info, row.writing = "running", info, False
            elif row.info is not None and row.status_file is not None:
                row.writing = not row.status_file.exists()  # (closed after the shear)
            elif (row.state == "waiting" and row.lease_file is not None
                  and live_holder(row.lease_file) is not None):
                row.state = "running"

    def counts(self) -> dict[str, int]:
        c = {s: 0 for s in ("done", "unsteady", "running", "failed", "skipped", "interrupted",
                            "waiting")}
        for row in self.rows.values():
            c[row.state] += 1
        return c

    def eta(self) -> float:
        """Seconds left for the campaign: the elapsed time scaled by the share of the work
        still to do (finished runs count whole, running ones by their strain); inf before
        anything progressed."""
        if not self.rows:
            return math.inf
        share = sum(r.fraction() for r in self.rows.values()) / len(self.rows)
        elapsed = self.clock() - self._t0
        return elapsed * (1.0 - share) / share if share > 0 else math.inf

    def summary(self) -> str:
        c = self.counts()
        # an unsteady run finished without a steady state: not "done"
        unsteady = f"{c['unsteady']} unsteady, " if c["unsteady"] else ""
        text = (f"{c['done']} done, {unsteady}{c['running']} running, {c['failed']} failed, "
                f"{c['waiting']} waiting")
        if c["skipped"]:
            text += f", {c['skipped']} skipped"
        if c["interrupted"]:
            text += f", {c['interrupted']} interrupted"
        return f"{text}; ETA {_duration(self.eta())}"

    def bar_text(self) -> str:
        """The campaign bar's text: the time left, then the counts (summary's order
        reversed, so that an 80-column terminal crops counts, not the time)."""
        counts, eta = self.summary().rsplit("; ", 1)
        return f"{eta}; {counts}"

    def _write_lines(self) -> None:
        stamp = time.strftime("%H:%M:%S", time.localtime(self.wall()))
        n = len(self.rows)
        running = [r for r in self.rows.values() if r.state == "running"]
        for row in running:
            self.log(f"[{stamp}] {row.name} {row.detail()} (run {row.index} of {n})")
        if n > 1 and any(r.state not in FINISHED_STATES for r in self.rows.values()):
            self.log(f"[{stamp}] runs: {self.summary()}")

    def _refresh_bar(self) -> None:
        if self._rich is None:
            return
        done = sum(r.state in FINISHED_STATES for r in self.rows.values())
        share = sum(r.fraction() for r in self.rows.values())
        self._rich.update(self._bar, completed=share, description=f"runs {done}/{len(self.rows)}",
                          detail=self.bar_text())

    def _refresh_rows(self) -> None:
        for row in self.rows.values():
            if row.state != "running":
                continue
            label = f"  [{row.index}/{len(self.rows)}] {row.name}"
            if row.row is None:
                row.row = self._rich.add_task(label, total=1.0, detail=row.detail())
            self._rich.update(row.row, completed=row.fraction(), detail=row.detail())
        self._refresh_bar()


class NullProgress(CampaignProgress):
    """No display: log messages go to `log` (or nowhere)."""

    def __init__(self, log: Callable[[str], None] | None = None):
        super().__init__(stream=sys.stderr, log_every=0.0, tty=False)
        self._log = log

    def log(self, msg: str) -> None:
        if self._log is not None:
            self._log(msg)


# what a terminal acts on instead of showing: C0 controls but tab and newline (ESC starts
# the sequences that retitle the window, move the cursor or write to the clipboard), DEL,
# C1 controls (0x9b is a one-byte CSI), bidirectional overrides and line separators
_UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e"
                     "\u2066-\u2069\u2028\u2029]")
_UNSAFE_LINE = re.compile(_UNSAFE.pattern[:-1] + "\n\t]")  # in one table cell


def terminal_safe(text: str, newlines: bool = True) -> str:
    """`text` with every character a terminal would act on shown as its escape ('\\x1b',
    '\\u202e'), so that a user string printed (a name, a label, an error from a file) is
    read, not executed; newlines (and tabs) are kept when `newlines`, else escaped too."""
    if text.isascii() and text.isprintable():  # the common case, at C speed
        return text
    pattern = _UNSAFE if newlines else _UNSAFE_LINE
    return pattern.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


_IMPORTANT = re.compile(r"(?i:\b(?:error|warning):)|: (?:FAILED|INTERRUPTED):")


def important(msg: str) -> bool:
    """Whether a log message is kept by --quiet: errors and warnings, failed runs."""
    return bool(_IMPORTANT.search(msg))


def _read_live(path: Path | None, since: float) -> dict | None:
    """A live status file's figures if it was written at or after `since` (Unix time)."""
    if path is None:
        return None
    try:
        if path.stat().st_mtime < since - 1.0:
            return None
        info = json.loads(path.read_text())
        float(info["strain"]), float(info["target"])
    except (OSError, ValueError, KeyError, TypeError):
        return None  # not there (preparing, finished), half-visible or foreign
    return info


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _warn_once(stream, exc: Exception) -> None:
    with contextlib.suppress(Exception):
        print(f"warning: progress display turned off after an error in it "
              f"({type(exc).__name__}: {exc}); the runs go on", file=stream, flush=True)


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h:d}:{m:02d}:{s:02d}"


