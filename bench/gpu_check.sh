#!/usr/bin/env bash
# GPU readiness check (issue 15): training throughput and MFU, the model server under concurrent plan
# requests against one-at-a-time planning, and one evaluate + one diagnose job end to end, written as JSON.
# The logic and every option are in bench/gpu_check.py (--help).
#
#   bash bench/gpu_check.sh                      # on one GPU, full sizes (paper preset, bf16), a few minutes
#   bash bench/gpu_check.sh --device cpu --tiny --out /tmp/gpu_check.json --work /tmp/gpu_check
set -euo pipefail

export MUJOCO_GL=egl
export RAY_USAGE_STATS_ENABLED=0
export PYTHONUNBUFFERED=1
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -n "${PYTHON:-}" ]]; then
    python="$PYTHON"
elif [[ -x "$root/.venv/bin/python" ]]; then
    python="$root/.venv/bin/python"
else
    python=python
fi

out="runs/gpu_check/gpu_check.json"  # gpu_check.py's default
prev=""
for arg in "$@"; do
    case "$arg" in
        --out=*) out="${arg#--out=}" ;;
        *) [[ "$prev" == "--out" ]] && out="$arg" ;;
    esac
    prev="$arg"
done

start=$(date +%s)
status=0
"$python" "$root/bench/gpu_check.py" "$@" || status=$?
if [[ -f "$out" && $(stat -c %Y "$out") -ge $start ]]; then
    echo "gpu_check: JSON written to $(cd "$(dirname "$out")" && pwd)/$(basename "$out") (exit $status)"
fi
exit "$status"
