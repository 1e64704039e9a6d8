"""Old against new runtime CRF, side by side in one process, interleaved frame by frame.

    python docs/runtime_ab/crf_ab.py OLD_CRF_PY ROUNDS

OLD_CRF_PY: a copy of ``edgeseg/runtime/crf.py`` from an earlier commit (``git show
REV:edgeseg/runtime/crf.py > old.py``). The inputs are the bundled stage model's scores on 4
synthetic 960x540 profile frames (the CRF runs at the model's 320x180); prints the medians of
``refine_labels`` at 10 and 5 iterations, their ratio, and how many labels and logits differ.
"""
from __future__ import annotations

import os
import sys
from dataclasses import replace

import numpy as np
from ab_common import crf_inputs, interleaved, load_module

from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime import crf as new


def main() -> int:
    old = load_module(sys.argv[1], "crf_old")
    rounds = int(sys.argv[2])
    seg = Segmenter.from_onnx(default_model_path("runtime"), RuntimeConfig(threads=2, engine="onnxruntime"))
    inputs = crf_inputs(seg)
    params = seg.crf_stage(5).params
    print(f"load average {os.getloadavg()}")
    for iterations in (10, 5):
        config = replace(seg.metadata.crf.config, iterations_infer=iterations)
        a, b = old.SeparableCRF(config, params), new.SeparableCRF(config, params)
        labels = sum(int((a.refine_labels(*x) != b.refine_labels(*x)).sum()) for x in inputs)
        logits = max(float(np.abs(a.refine_logits(*x) - b.refine_logits(*x)).max()) for x in inputs)
        times_a, times_b = interleaved(lambda x, f=a.refine_labels: f(*x),
                                       lambda x, f=b.refine_labels: f(*x), inputs, rounds)
        ma, mb = np.median(times_a), np.median(times_b)
        print(f"{iterations} iterations: old {ma:.3f} ms, new {mb:.3f} ms, old/new {ma / mb:.3f}; "
              f"labels differing {labels}, largest logit difference {logits:.2e}")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
