#!/bin/bash
# `edgeseg profile` with the OpenBLAS kernels this shell forces (OPENBLAS_CORETYPE and
# OPENBLAS_L2_SIZE as set) against the ones OpenBLAS picks itself (both unset in that command
# alone), alternated, same command and model (issue 20). Prints each run's BLAS kernels, p50
# stage times, the share outside `infer`, the on-demand calls, and the median over the runs.
#
#   docs/runtime_ab/blas_ab.sh OUT [CRF_ITERS=10] [PAIRS=2]
#
# Run it with the venv active. Some machines here set OPENBLAS_CORETYPE because older OpenBLAS
# builds compute wrong results on their CPUs; numpy's bundled OpenBLAS is current.
set -e
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=$1; IT=${2:-10}; N=${3:-2}
mkdir -p "$OUT"
cd "$OUT"
for r in $(seq 1 "$N"); do
  for m in forced own; do
    if [ $m = forced ]; then E=(env); else E=(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE); fi
    "${E[@]}" edgeseg profile --resolution 960x540 --frames 150 --no-baselines \
      --engine onnxruntime --crf-iters "$IT" --out "${m}_$r" > "${m}_$r.log" 2>&1
    echo "$m $r load $(cut -d' ' -f1 /proc/loadavg)"
  done
done
python "$HERE/profile_summary.py" "$N" forced own
