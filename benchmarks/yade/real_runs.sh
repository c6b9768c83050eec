#!/usr/bin/env bash
# Real runs of both codes in steady shear: YADE's peer script and `suspsim run` each from
# strain 1 to 2 (see README.md), one core each.
#
#   bash benchmarks/yade/real_runs.sh [OUT]      # from the repository root
#
# For each model of MODELS (default "lub pfv"): YADE's wet_shear.py sheared to strain 1
# untimed (WARM), then timed over one more unit of strain (one window, no per-engine
# breakdown), re-meshing every 50 steps; then benchmarks/bench_real_run.py, which times the
# extension from strain 1 to 2 of a real `suspsim run` beside the kernel benchmark, for each
# set-up of SETUPS (default "defaults maxwell_flips") and each checkout of CHECKOUTS (default
# this one; e.g. the code before and after a change). YADE_FIRST=0 runs suspsim first
# (two copies of this script in opposite orders keep the two cores equally loaded).
# STEPS_PER_STRAIN: YADE's steps per unit strain, 1/(gamma_dot dt) at its dt (3060 at
# N = 1000: gamma_dot 1.534 1/s, dt 2.13e-4 s); its RESULT line reports the exact dt and
# the cost per unit strain from it. Results are appended to OUT/real_runs_N.txt.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
OUT=${1:-$ROOT/results/bench/yade/real}
PYTHON=${PYTHON:-$ROOT/.venv/bin/python}
N=${N:-1000}
MODELS=${MODELS:-lub pfv}
SETUPS=${SETUPS:-defaults maxwell_flips}
CHECKOUTS=${CHECKOUTS:-$ROOT}
STEPS_PER_STRAIN=${STEPS_PER_STRAIN:-3060}
YADE_FIRST=${YADE_FIRST:-1}
mkdir -p "$OUT"
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
RES=$OUT/real_runs_$N.txt
echo "# $(date -u +%FT%TZ) suspsim $(git -C "$ROOT" describe --always --dirty), $(yade --version 2>/dev/null | tail -1)" >> "$RES"

yade_real() {  # model: lub or pfv
    local pfv=$([ "$1" = pfv ] && echo 1 || echo 0)
    echo "uptime: $(uptime)" | tee -a "$RES"
    (cd "$ROOT/benchmarks/yade" && env N="$N" LUB=1 PFV="$pfv" MESH=50 WARM="$STEPS_PER_STRAIN" \
        STEPS="$STEPS_PER_STRAIN" REPEAT=1 TSTEPS=0 timeout "${YADE_TIMEOUT:-1800}" \
        yade -j1 -n -x wet_shear.py) 2>&1 | grep -v "Vh==NULL" > "$OUT/yade_real_$1_N$N.log" || true
    grep "RESULT" "$OUT/yade_real_$1_N$N.log" | tee -a "$RES" || echo "yade $1: no result" | tee -a "$RES"
}
suspsim_real() {  # model
    echo "uptime: $(uptime)" | tee -a "$RES"
    (cd "$ROOT" && PYTHONPATH="$ROOT" "$PYTHON" benchmarks/bench_real_run.py --checkouts $CHECKOUTS \
        --n "$N" --models "$1" --setups $SETUPS --folder "$OUT/suspsim_$1_$$") 2>/dev/null \
        | grep "^| [0-9]" | tee -a "$RES" || echo "suspsim $1: no result" | tee -a "$RES"
}

for m in $MODELS; do
    if [ "$YADE_FIRST" = 1 ]; then yade_real "$m"; suspsim_real "$m"
    else suspsim_real "$m"; yade_real "$m"; fi
done
