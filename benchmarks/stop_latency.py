"""Latency of SIGTERM / SIGINT during the preparation: time from the signal to the exit of
`suspsim run` (code 75), with the signal sent `--delay` s after the packing claim appears
(by then the random placement is done and the compaction runs).

    python benchmarks/stop_latency.py --n 8000 --delay 20
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from suspsim.campaign_file import load_campaign

CAMPAIGN = """
name = "latency"
[base]
seed = 1
[base.geometry]
n_particles = {n}
[base.loading]
strain = 0.3
[base.output]
steady_min_strain = 0.05
snapshots = false
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8000, help="spheres")
    parser.add_argument("--delay", type=float, default=20.0,
                        help="s between the packing claim and the signal")
    parser.add_argument("--signal", choices=("TERM", "INT"), default="TERM")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "latency.toml"
        toml.write_text(CAMPAIGN.format(n=args.n))
        packing_id = load_campaign(toml).runs()[0].packing_id
        record = Path(tmp) / "out" / "packings" / f"{packing_id}.json"
        t_start = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "suspsim.cli", "run", str(toml), "--out",
             str(Path(tmp) / "out")], stderr=subprocess.PIPE, text=True)
        while not record.exists():
            if proc.poll() is not None:
                sys.exit(f"ended before the preparation: {proc.communicate()[1]}")
            time.sleep(0.01)
        t_claim = time.monotonic()
        time.sleep(args.delay)
        t_signal = time.monotonic()
        proc.send_signal(getattr(signal, f"SIG{args.signal}"))
        _, err = proc.communicate()
        t_exit = time.monotonic()
    stopped = [line for line in err.splitlines() if "stopped" in line]
    print(f"N = {args.n}: claim after {t_claim - t_start:.1f} s, SIG{args.signal} "
          f"{args.delay:g} s later; exit code {proc.returncode} "
          f"{t_exit - t_signal:.2f} s after the signal")
    print("\n".join(stopped[-1:]))


if __name__ == "__main__":
    main()
