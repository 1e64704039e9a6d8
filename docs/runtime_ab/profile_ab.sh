#!/bin/bash
# `edgeseg profile`, an earlier commit against the working tree, alternated, same command and
# model (issue 20): prints each run's p50 stage times, the share outside `infer`, the on-demand
# calls, and the median over the runs.
#
#   docs/runtime_ab/profile_ab.sh REV OUT [CRF_ITERS=10] [PAIRS=2]
#
# REV's edgeseg/ is unpacked under OUT/old_code and put first on PYTHONPATH for the old runs;
# run it with the venv active, from outside the repository (an editable install maps edgeseg
# to the work tree).
set -e
HERE=$(cd "$(dirname "$0")" && pwd)
REV=$1; OUT=$2; IT=${3:-10}; N=${4:-2}
REPO=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$OUT/old_code"
git -C "$REPO" archive "$REV" edgeseg | tar -x -C "$OUT/old_code"
cd "$OUT"
for r in $(seq 1 "$N"); do
  for m in old new; do
    if [ $m = old ]; then P=$OUT/old_code; else P=; fi
    PYTHONPATH=$P edgeseg profile --resolution 960x540 --frames 150 --no-baselines \
      --engine onnxruntime --crf-iters "$IT" --out "${m}_$r" > "${m}_$r.log" 2>&1
    echo "$m $r load $(cut -d' ' -f1 /proc/loadavg)"
  done
done
python "$HERE/profile_summary.py" "$N" old new
