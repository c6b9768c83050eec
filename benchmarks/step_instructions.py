"""Machine instructions per time step of the benchmark set-up (bench_vs_yade.py's rows), counted
by valgrind's callgrind: the same count for the same code and inputs whatever else the
machine is doing, so that two commits can be compared on a loaded machine, where wall and
CPU times scatter by tens of per cent.

    python benchmarks/step_instructions.py [--models dry lub pfv] [--n 1000] [--steps 100]
    PYTHONPATH=/path/to/other/checkout python benchmarks/step_instructions.py ...

For each model the set-up runs twice under callgrind, with `--steps` more steps the second
time (after the same 100-step warm-up: numba's cached kernels loaded, the first re-meshes
done); the difference of the two counts over `--steps` is the cost of one step, start-up
and warm-up cancelled. The packings come from bench_vs_yade.py's cache (prepare them there
first: `--prepare-only`). Prints one table row per model: instructions per step.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child(model: str, n: int, steps: int, cache: str) -> None:
    """The measured process: the bench_vs_yade row's simulation, 100 steps, then `steps`."""
    sys.path.insert(0, str(HERE))
    from bench_vs_yade import config

    from suspsim import setup
    from suspsim.model import build_simulation, resolve

    spec = resolve(config(n, model, "defaults", 100))
    sim = build_simulation(spec, setup.prepare(spec, cache).state(spec.density))
    for _ in range(100 + steps):
        sim.step()


def count(model: str, n: int, steps: int, cache: str) -> int:
    """Instructions of one child process under callgrind."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        env = {**os.environ, "PYTHONHASHSEED": "0", "NUMBA_NUM_THREADS": "1"}
        done = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
             sys.executable, __file__, "--child", model, "--n", str(n), "--steps", str(steps),
             "--cache", cache],
            capture_output=True, text=True, env=env, check=False)
        found = re.search(r"Collected : (\d+)", done.stderr)
        if done.returncode != 0 or not found:
            raise RuntimeError(f"callgrind run failed:\n{done.stderr[-2000:]}")
        return int(found.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["dry", "lub", "pfv"])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--cache", default="results/bench/packings")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.n, args.steps, args.cache)
        return
    import suspsim

    print(f"# suspsim from {Path(suspsim.__file__).parent}, N = {args.n}, "
          f"{args.steps} steps after a 100-step warm-up")
    print("| model | instructions per step |")
    print("|---|---|")
    for model in args.models:
        per_step = (count(model, args.n, args.steps, args.cache)
                    - count(model, args.n, 0, args.cache)) / args.steps
        print(f"| {model} | {per_step:.4g} |", flush=True)


if __name__ == "__main__":
    main()
