#!/usr/bin/env bash
# YADE and suspsim alternately on the same set-up, one core each (see README.md).
#
#   bash benchmarks/yade/side_by_side.sh N [OUT]     # from the repository root
#
# N: number of spheres (1000, 8000); OUT: folder of the logs (default
# results/bench/yade/logs). PYTHON: the interpreter with suspsim (default
# .venv/bin/python), run with PYTHONPATH set to this checkout. SETUPS: the suspsim set-ups
# (default "defaults issue", see bench_vs_yade.py). MODELS: which of dry, lub, pfv, pfv1000
# (default all four for N <= 2000, "lub pfv" above). YADE re-meshes every 50 steps at
# dt = 2.14e-4 s, i.e. every 0.0164 of shear strain; suspsim re-meshes every 0.016 at its
# own dt (--remesh-strain 0.016: the interval is set from the dt after the warm-up, which
# drifts by a few %), or earlier on displacement. pfv1000: both codes re-mesh every
# 1000 YADE steps' worth of strain (0.33). Each run times two windows and keeps the lower;
# `uptime` is written before every run. The RESULT lines of all runs are collected in
# OUT/results_N.txt.
set -euo pipefail
N=${1:?usage: side_by_side.sh N [OUT]}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
OUT=${2:-$ROOT/results/bench/yade/logs}
PYTHON=${PYTHON:-$ROOT/.venv/bin/python}
SETUPS=${SETUPS:-defaults issue}
if [ "$N" -le 2000 ]; then MODELS=${MODELS:-dry lub pfv pfv1000}; else MODELS=${MODELS:-lub pfv}; fi
mkdir -p "$OUT"
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
RES=$OUT/results_$N.txt
echo "# $(date -u +%FT%TZ) suspsim $(git -C "$ROOT" describe --always --dirty), $(yade --version 2>/dev/null | tail -1)" >> "$RES"

yade_run() {  # name, env assignments...
    local name=$1; shift
    echo "uptime: $(uptime)" | tee -a "$RES"
    (cd "$ROOT/benchmarks/yade" && env N="$N" "$@" timeout "${YADE_TIMEOUT:-600}" yade -j1 -n -x wet_shear.py) \
        2>&1 | grep -v "Vh==NULL" > "$OUT/yade_${name}_N$N.log" || true
    grep "RESULT\|YADE breakdown" "$OUT/yade_${name}_N$N.log" | tee -a "$RES" || echo "yade $name: no result" | tee -a "$RES"
}
suspsim_run() {  # name, bench_vs_yade arguments...
    local name=$1; shift
    echo "uptime: $(uptime)" | tee -a "$RES"
    (cd "$ROOT" && PYTHONPATH="$ROOT" "$PYTHON" benchmarks/bench_vs_yade.py --sizes "$N" \
        --setups $SETUPS "$@") > "$OUT/suspsim_${name}_N$N.log" 2>&1 || true
    grep "RESULT\|^| $N" "$OUT/suspsim_${name}_N$N.log" | tee -a "$RES" || echo "suspsim $name: no result" | tee -a "$RES"
}

for m in $MODELS; do
    case $m in
        dry) yade_run dry LUB=0
             suspsim_run dry --models dry ;;
        lub) yade_run lub LUB=1 MESH=50
             suspsim_run lub --models lub --remesh-strain 0.016 ;;
        # 2 x 600 steps: the sample dilates (phi 0.61 -> 0.52 by a strain of 0.7) and a
        # run of 2 x 1000 steps hung once in the flow engine's periodic triangulation
        # ("periodicity is broken") in its second window
        pfv) yade_run pfv LUB=1 PFV=1 MESH=50 STEPS=$([ "$N" -le 2000 ] && echo 600 || echo 300)
             suspsim_run pfv --models pfv --remesh-strain 0.016 ;;
        # one re-mesh per 1001-step window in YADE; its run ends at a shear strain of 0.72
        # (it went unstable near 0.75 in a longer test, see README.md). suspsim: the same
        # strain between re-meshes, so the re-mesh on displacement is pushed out too
        pfv1000) yade_run pfv1000 LUB=1 PFV=1 MESH=1000 STEPS=1001 TSTEPS=0
                 suspsim_run pfv1000 --models pfv --remesh-strain 0.33 --displacement 5 ;;
    esac
done
