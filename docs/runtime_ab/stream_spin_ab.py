"""ONNX Runtime's thread spinning and thread count, in a stream and in single calls, side by
side in one process: four segmenters of the bundled stage model (ONNX Runtime, 10 CRF
iterations; threads 2 or 1, spinning or not), each timed in turn per round.

    python docs/runtime_ab/stream_spin_ab.py ROUNDS

Per round and segmenter: ``Segmenter.stream`` over 240 frames after 10 warm-up (8 synthetic
960x540 frames, cycled; frames/s from the 11th result to the last), then 80 sequential
calls. Prints the median and every round of both.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter

POOL = synthetic_frames(8, 960, 540)


def stream_fps(seg: Segmenter, frames: int = 240, warmup: int = 10) -> float:
    start = time.perf_counter()
    for i, _ in enumerate(seg.stream(POOL[j % len(POOL)] for j in range(frames + warmup))):
        if i == warmup - 1:
            start = time.perf_counter()
    return frames / (time.perf_counter() - start)


def sequential_fps(seg: Segmenter, frames: int = 80) -> float:
    start = time.perf_counter()
    for j in range(frames):
        seg(POOL[j % len(POOL)])
    return frames / (time.perf_counter() - start)


def main() -> int:
    rounds = int(sys.argv[1])
    segmenters = {f"threads {t}, {'spinning' if spin else 'sleeping'}": Segmenter.from_onnx(
        default_model_path("runtime"),
        RuntimeConfig(engine="onnxruntime", threads=t, spin_wait=spin, crf_iterations=10))
        for t in (2, 1) for spin in (True, False)}
    for seg in segmenters.values():  # warm-up
        stream_fps(seg, 40)
        sequential_fps(seg, 10)
    results = {name: {"stream": [], "sequential": []} for name in segmenters}
    print(f"load average {os.getloadavg()}")
    for _ in range(rounds):
        for name, seg in segmenters.items():
            results[name]["stream"].append(stream_fps(seg))
            results[name]["sequential"].append(sequential_fps(seg))
    print(f"load average {os.getloadavg()}")
    for name, r in results.items():
        print(f"{name:22s} stream {np.median(r['stream']):5.1f} frames/s "
              f"{np.round(r['stream'], 1).tolist()}; sequential {np.median(r['sequential']):5.1f} "
              f"frames/s {np.round(r['sequential'], 1).tolist()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
