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
cc -O2 -shared -fPIC -o "$OUT/avx2_only.so" "$HERE/avx2_only.c" -ldl
HIDE="-AVX512F,-AVX512CD,-AVX512BW,-AVX512DQ,-AVX512VL,-AVX512_BF16,-AVX512_VNNI,-AVX_VNNI"
side_env() {  # the environment of CPU $1 (native or avx2)
  local e=(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "EDGESEG_CACHE_DIR=$OUT/cache_$1")
  if [ "$1" = avx2 ]; then e+=("LD_PRELOAD=$OUT/avx2_only.so" "GLIBC_TUNABLES=glibc.cpu.hwcaps=$HIDE"); fi
  echo "${e[@]}"
}
cd "$OUT"
for m in native avx2; do
  echo "== $m: what the libraries see"
  $(side_env $m) python "$HERE/cpu_view.py"
done
SIDES=()
for r in $(seq 1 "$N"); do
  for k in "${!MODELS[@]}"; do
    M=(); [ "${MODELS[$k]}" = bundled ] || M=(--model "${MODELS[$k]}")
    for m in native avx2; do
      side=$m; [ ${#MODELS[@]} -gt 1 ] && side=${m}_$((k + 1))
      [ "$r" = 1 ] && SIDES+=("$side")
      $(side_env $m) edgeseg profile "${M[@]}" --resolution 960x540 --frames 150 --no-baselines \
        --engine "$ENGINE" --crf-iters "$IT" --out "${side}_$r" --overwrite > "${side}_$r.log" 2>&1
      echo "$side $r load $(cut -d' ' -f1 /proc/loadavg) engine $(python -c "import json;r=json.load(open('${side}_$r/profile.json'));print(r['engine'],r['precision'],r['model'])")"
    done
  done
done
python "$HERE/profile_summary.py" "$N" "${SIDES[@]}"
