"""What a very large campaign costs to validate and to start one job-array task of.

Writes a campaign of --runs runs (a sweep of loading.inertial_number over N values, tiny
runs of 200 spheres to strain 0.3) into a temporary folder and measures, each in its own
process with /usr/bin/time -v (wall time, maximum resident set size):

- `suspsim validate` (every run built, resolved and its cell checked, ids unique);
- `suspsim run --task I` for the last task: the whole tiny run (compaction, shear, write);
- the same again: the task is done, so this is the cost of starting a task alone.

    python benchmarks/bench_campaign_scale.py [--runs 100000]

Prints a table. Nothing is kept (the folder is removed), no simulation longer than a few
seconds is started.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CAMPAIGN = """name = "scale"
[base]
seed = 1
[base.geometry]
n_particles = 200
[base.loading]
inertial_number = 0.05
strain = 0.3
[base.output]
steady_min_strain = 0.05
snapshots = false
[sweep]
field = "loading.inertial_number"
values = [{values}]
"""


def measure(args: list[str], cwd: Path) -> tuple[float, float, int]:
    """(wall time [s], max RSS [MB], exit code) of `python -m suspsim.cli ARGS`."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "suspsim.cli", *args]
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", done.stderr)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr)
    if wall is None or rss is None:
        raise RuntimeError(f"no /usr/bin/time figures: {done.stderr[-2000:]}")
    parts = [float(p) for p in wall.group(1).split(":")]
    seconds = sum(p * 60 ** k for k, p in enumerate(reversed(parts)))
    return seconds, int(rss.group(1)) / 1024, done.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000, help="runs in the campaign")
    opts = parser.parse_args()
    if shutil.which("/usr/bin/time") is None:
        sys.exit("needs GNU time at /usr/bin/time (apt-get install time)")
    root = Path(tempfile.mkdtemp(prefix="suspsim-scale-"))
    try:
        values = ", ".join(f"{0.01 + 1e-7 * k:.9g}" for k in range(opts.runs))
        (root / "scale.toml").write_text(CAMPAIGN.format(values=values))
        last = str(opts.runs - 1)
        cases = [
            ("validate", ["validate", "scale.toml"]),
            (f"run --task {last} (the run)", ["run", "scale.toml", "--out", "out", "--task",
                                             last, "-q"]),
            (f"run --task {last} (done: start only)", ["run", "scale.toml", "--out", "out",
                                                       "--task", last, "-q"]),
        ]
        rows = [("command", "wall [s]", "max RSS [MB]", "exit")]
        for name, args in cases:
            wall, rss, code = measure(args, root)
            rows.append((name, f"{wall:.2f}", f"{rss:.0f}", str(code)))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    print(f"campaign of {opts.runs} runs")
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())


if __name__ == "__main__":
    main()
