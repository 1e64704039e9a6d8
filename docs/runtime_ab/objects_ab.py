"""Old against new ``find_objects`` (what ``SegmentationResult.objects()`` runs), side by side
in one process, interleaved frame by frame.

    python docs/runtime_ab/objects_ab.py OLD_OBJECTS_PY ROUNDS

OLD_OBJECTS_PY: a copy of ``edgeseg/runtime/objects.py`` from an earlier commit (``git show
REV:edgeseg/runtime/objects.py > old.py``). The inputs are the bundled stage model's results
(10 CRF iterations) on 8 synthetic 960x540 profile frames, with their ground planes; prints
the per-frame medians of the wall time for both, their ratio, the objects found, and the
largest difference between any two statistics of the same object.
"""
from __future__ import annotations

import os
import sys

import numpy as np
from ab_common import interleaved, load_module

from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime import objects as new


def main() -> int:
    old = load_module(sys.argv[1], "objects_old")
    rounds = int(sys.argv[2])
    seg = Segmenter.from_onnx(default_model_path("runtime"),
                              RuntimeConfig(threads=2, engine="onnxruntime", crf_iterations=10))
    results = [seg(frame) for frame in synthetic_frames(8, 960, 540, seed=0)]
    print(f"load average {os.getloadavg()}")

    def run(module, result):
        return module.find_objects(result.labels, result.frame.points, result.class_names,
                                   plane=result.plane)

    found, largest = 0, 0.0
    for result in results:
        a, b = run(old, result), run(new, result)
        assert [(o.class_name, o.pixels, o.bbox_px, o.valid_points) for o in a] == \
            [(o.class_name, o.pixels, o.bbox_px, o.valid_points) for o in b], "different objects"
        found += len(a)
        for x, y in zip(a, b):
            for key, value in x.to_dict().items():
                if isinstance(value, (list, float)):
                    largest = max(largest, float(np.max(np.abs(np.subtract(value, y.to_dict()[key])))))
    mo, mn = interleaved(lambda r: run(old, r), lambda r: run(new, r), results, rounds)
    print("per frame, old ms:", " ".join(f"{v:.2f}" for v in mo))
    print("per frame, new ms:", " ".join(f"{v:.2f}" for v in mn))
    print(f"mean over the frames: old {mo.mean():.2f} ms, new {mn.mean():.2f} ms, old/new "
          f"{mo.mean() / mn.mean():.3f}; slowest frame old {mo.max():.2f}, new {mn.max():.2f}; "
          f"{found} objects, the same in both; largest statistic difference {largest:.2e} m")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
