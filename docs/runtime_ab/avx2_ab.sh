#!/bin/bash
# `edgeseg profile` on this CPU against the same CPU with AVX-512 hidden from every library
# (avx2_only.c, preloaded), alternated, same command and model: issue 20's "p50 on an AVX2
# machine" where no AVX2-only machine is at hand. Prints what each side's libraries see of
# the CPU (cpu_view.py), then each run's BLAS kernels, p50 stage times, the share outside
# `infer`, the on-demand calls, and the median over the runs (profile_summary.py).
#
#   docs/runtime_ab/avx2_ab.sh OUT [CRF_ITERS=10] [PAIRS=2] [ENGINE=onnxruntime] [MODEL ...]
#
# Run it with the venv active, on a Linux x86-64 machine whose /proc/cpuinfo has cpuid_fault
# and a C compiler. OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE are unset on both sides, so each
# takes the kernels OpenBLAS picks for the CPU it sees; GLIBC_TUNABLES hides AVX-512 from
# glibc's string functions too (glibc reads CPUID before any preload runs). ENGINE=auto
# measures the engines on each side; its cache goes to OUT/cache_SIDE, one per side. MODEL:
# ONNX files (default: the bundled runtime model), each a side of its own on both CPUs
# (native_K / avx2_K for the K-th file), all alternated in every round.
set -e
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=$1; IT=${2:-10}; N=${3:-2}; ENGINE=${4:-onnxruntime}
MODELS=()
for f in "${@:5}"; do MODELS+=("$(realpath "$f")"); done
[ ${#MODELS[@]} -gt 0 ] || MODELS=(bundled)
grep -qw cpuid_fault /proc/cpuinfo || { echo "no cpuid_fault in /proc/cpuinfo: cannot emulate"; exit 2; }
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# LD_PRELOAD splits its value at spaces and colons: the shim goes where no path has them.
SHIM_DIR=$(mktemp -d /tmp/avx2_only.XXXXXX)
trap 'rm -rf "$SHIM_DIR"' EXIT
cc -O2 -shared -fPIC -o "$SHIM_DIR/avx2_only.so" "$HERE/avx2_only.c" -ldl
# The names glibc 2.36's hwcaps tunable knows (it ignores others, e.g. AVX512_BF16).
HIDE="glibc.cpu.hwcaps=-AVX512F,-AVX512CD,-AVX512BW,-AVX512DQ,-AVX512VL"
run_on() {  # run_on native|avx2 COMMAND...: the command with that CPU's view
  local cpu=$1; shift
  local e=(-u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "EDGESEG_CACHE_DIR=$OUT/cache_$cpu")
  if [ "$cpu" = avx2 ]; then
    e+=("LD_PRELOAD=$SHIM_DIR/avx2_only.so" "GLIBC_TUNABLES=${GLIBC_TUNABLES:+$GLIBC_TUNABLES:}$HIDE")
  fi
  env "${e[@]}" "$@"
}
cd "$OUT"
for m in native avx2; do
  echo "== $m: what the libraries see"
  run_on $m python "$HERE/cpu_view.py" | tee "cpu_view_$m.txt"
done
grep -q "AVX512F=no" cpu_view_avx2.txt || { echo "the shim did not hide AVX-512: stopping"; exit 3; }
SIDES=()
for r in $(seq 1 "$N"); do
  for k in "${!MODELS[@]}"; do
    M=(); [ "${MODELS[$k]}" = bundled ] || M=(--model "${MODELS[$k]}")
    for m in native avx2; do
      side=$m; [ ${#MODELS[@]} -gt 1 ] && side=${m}_$((k + 1))
      [ "$r" = 1 ] && SIDES+=("$side")
      run_on $m edgeseg profile "${M[@]}" --resolution 960x540 --frames 150 --no-baselines \
        --engine "$ENGINE" --crf-iters "$IT" --out "${side}_$r" --overwrite > "${side}_$r.log" 2>&1
      echo "$side $r load $(cut -d' ' -f1 /proc/loadavg) engine $(python -c "import json;r=json.load(open('${side}_$r/profile.json'));print(r['engine'],r['precision'],r['model'])")"
    done
  done
done
python "$HERE/profile_summary.py" "$N" "${SIDES[@]}"
