"""Old against new upsample stage, side by side in one process, interleaved frame by frame.

    python docs/runtime_ab/upsample_ab.py OLD_UPSAMPLE_PY ROUNDS

OLD_UPSAMPLE_PY: a copy of ``edgeseg/runtime/upsample.py`` from an earlier commit (``git show
REV:edgeseg/runtime/upsample.py > old.py``). The inputs are the bundled stage model's CRF labels
(10 iterations) on 8 synthetic 960x540 profile frames; prints the medians of the thread CPU
time of ``upsample_labels`` to 960x540 for both, their ratio, and how many labels differ.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
from ab_common import interleaved, load_module

from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime import upsample as new


def main() -> int:
    old = load_module(sys.argv[1], "upsample_old")
    rounds = int(sys.argv[2])
    seg = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=2, engine="onnxruntime"))
    crf = seg.crf_stage(10)
    inputs = []
    for frame in synthetic_frames(8, 960, 540, seed=0):
        work = seg._infer(seg._prepare(frame))
        inputs.append((crf.refine_labels(work.scores, work.small.rgb), frame.rgb, work.small.rgb))
    sigma = seg.profile.crf.theta_beta
    print(f"load average {os.getloadavg()}")

    def run(module, labels, rgb, rgb_small):
        return module.upsample_labels(labels, rgb.shape[:2], rgb=rgb, rgb_small=rgb_small,
                                      sigma_color=sigma)

    differing = sum(int((run(old, *x) != run(new, *x)).sum()) for x in inputs)
    times_old, times_new = interleaved(lambda x: run(old, *x), lambda x: run(new, *x), inputs,
                                       rounds, time.thread_time)
    mo, mn = np.median(times_old), np.median(times_new)
    print(f"upsample to 960x540: old {mo:.3f} ms, new {mn:.3f} ms CPU, old/new {mo / mn:.3f}; "
          f"labels differing {differing} of {sum(x[1].shape[0] * x[1].shape[1] for x in inputs)}")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
