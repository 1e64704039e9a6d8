"""The runtime CRF with the OpenBLAS kernels this shell forces against the ones OpenBLAS picks
itself, in alternating child processes (a process's kernels are fixed when numpy loads).

    python docs/runtime_ab/blas_crf_ab.py PAIRS ROUNDS [ITERATIONS=10]

Each child times ``refine_labels`` on the bundled stage model's scores of 4 synthetic 960x540
profile frames (the CRF runs at the model's 320x180), ROUNDS rounds after one untimed, and
one iteration's batched products alone (45 (5x80)@(80x80) and 80 (5x45)@(45x45)), and prints
its median ms, the products' µs, its kernels and a checksum of its labels; the parent runs PAIRS pairs,
forced then own, and prints the medians, each pair's ratio and their median, and whether the
labels agree.
Some machines here set OPENBLAS_CORETYPE (and OPENBLAS_L2_SIZE) because older OpenBLAS builds
compute wrong results on their CPUs; "own" unsets both in its child alone.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys


def child(rounds: int, iterations: int) -> dict:
    """One side, in this process: refine_labels' median ms over ``rounds`` rounds of the 4
    frames, one iteration's batched products alone, the kernels and a checksum of the labels."""
    import hashlib
    import time

    import numpy as np
    from ab_common import crf_inputs

    from edgeseg.blas import blas_info
    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime import RuntimeConfig, Segmenter

    seg = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=2, engine="onnxruntime"))
    crf = seg.crf_stage(iterations)
    inputs = crf_inputs(seg)
    digest = hashlib.sha1(b"".join(crf.refine_labels(*x).tobytes() for x in inputs)).hexdigest()
    times = []
    for _ in range(rounds):
        for x in inputs:
            t = time.perf_counter()
            crf.refine_labels(*x)
            times.append(time.perf_counter() - t)
    # the mean field's batched products alone, at the bundled model's grid (45 x 80, 5 classes)
    rng = np.random.default_rng(0)
    q_rows = rng.random((5, 45, 80), np.float32).transpose(1, 0, 2)
    rows, cols = rng.random((45, 80, 80), np.float32), rng.random((80, 45, 45), np.float32)
    across, across_t = np.empty((45, 5, 80), np.float32), rng.random((80, 5, 45), np.float32)
    down = np.empty((80, 5, 45), np.float32)
    products = {}
    for name, call in (("rows_us", lambda: np.matmul(q_rows, rows, out=across)),
                       ("cols_us", lambda: np.matmul(across_t, cols, out=down))):
        call()
        t = time.perf_counter()
        for _ in range(500):
            call()
        products[name] = (time.perf_counter() - t) / 500 * 1e6
    return {"ms": 1e3 * float(np.median(times)), "kernels": blas_info()["kernels"],
            "labels": digest, **products}


def run_side(own: bool, rounds: int, iterations: int) -> dict:
    """``child`` in a fresh process: this shell's variables ("forced"), or both unset ("own")."""
    env = dict(os.environ)
    if own:
        env.pop("OPENBLAS_CORETYPE", None)
        env.pop("OPENBLAS_L2_SIZE", None)
    out = subprocess.run([sys.executable, __file__, "--child", str(rounds), str(iterations)],
                         env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    pairs, rounds = int(sys.argv[1]), int(sys.argv[2])
    iterations = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    print(f"load average {os.getloadavg()}; OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE')}")
    runs = {"forced": [], "own": []}
    for _ in range(pairs):
        for name in runs:
            runs[name].append(run_side(name == "own", rounds, iterations))
    for name, rs in runs.items():
        print(f"{name}: kernels {rs[0]['kernels']}, CRF ms per run "
              + " ".join(f"{r['ms']:.3f}" for r in rs) + "; µs of the 45 row / 80 column "
              "products per run " + " ".join(f"{r['rows_us']:.0f}/{r['cols_us']:.0f}" for r in rs))
    forced = statistics.median(r["ms"] for r in runs["forced"])
    own = statistics.median(r["ms"] for r in runs["own"])
    same = len({r["labels"] for rs in runs.values() for r in rs}) == 1
    # the host's speed drifts within a minute: each pair's own ratio, then their median
    ratios = [f["ms"] / o["ms"] for f, o in zip(runs["forced"], runs["own"])]
    print(f"{iterations} iterations: forced {forced:.3f} ms, own {own:.3f} ms (medians), "
          f"forced/own per pair {' '.join(f'{r:.2f}' for r in ratios)}, median "
          f"{statistics.median(ratios):.2f}x; labels identical across all runs: {same}")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(child(int(sys.argv[2]), int(sys.argv[3]))))
        sys.exit(0)
    sys.exit(main())
