"""A/B in one process, interleaved by round: the bundled stage model before (ConvTranspose) and
after (sub-pixel) the export rewrite, ONNX Runtime thread spinning on/off, OpenCV threads
default/1. 960x540 synthetic profile frames, engine onnxruntime, 2 threads, CRF 10 it.
Prints per-configuration p50 of every stage."""
import json, os, sys, time
import cv2, numpy as np
import onnxruntime as ort
from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.runtime import Segmenter, RuntimeConfig
from edgeseg.reports.report import cpu_flags
iters = int(sys.argv[1]) if len(sys.argv) > 1 else 10
rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 12
_orig = ort.SessionOptions
spin = {"on": True}
class Opts(_orig):
    def __init__(self):
        super().__init__()
        if not spin["on"]:
            self.add_session_config_entry("session.intra_op.allow_spinning", "0")
ort.SessionOptions = Opts
def make(path, spinning):
    spin["on"] = spinning
    return Segmenter.from_onnx(path, RuntimeConfig(engine="onnxruntime", threads=2, crf_iterations=iters))
new = "edgeseg/pretrained/edge_rgbh_crf_stage.onnx"; old = sys.argv[4] if len(sys.argv) > 4 else "old_stage.onnx"  # git show d7e617a~1:edgeseg/pretrained/edge_rgbh_crf_stage.onnx
segs = {"old spin": make(old, True), "new spin": make(new, True), "new nospin": make(new, False)}
frames = list(synthetic_frames(4, 960, 540))
default_threads = cv2.getNumThreads()
configs = [(k, t) for k in segs for t in (default_threads, 1)]
T = {c: {} for c in configs}
labels = {}
load0 = os.getloadavg()
for r in range(rounds + 1):
    for (k, t) in configs:
        cv2.setNumThreads(t)
        seg = segs[k]
        for i, f in enumerate(frames):
            res = seg(f)
            if r == 0:
                labels[(k, t, i)] = res.labels
                continue
            for s, v in res.timings_ms.items():
                T[(k, t)].setdefault(s, []).append(v)
cv2.setNumThreads(default_threads)
out = {"load_before": load0, "load_after": os.getloadavg(), "cv2_default_threads": default_threads,
       "flags": sorted(cpu_flags() & {"avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16"}),
       "crf_iterations": iters, "rounds": rounds, "frames": 4,
       "p50_ms": {f"{k}, cv2 threads {t}": {s: round(float(np.median(v)), 3) for s, v in T[(k, t)].items()} for (k, t) in configs},
       "labels_differ_from_old_spin_default": {f"{k}, cv2 threads {t}": int(sum((labels[(k, t, i)] != labels[("old spin", default_threads, i)]).sum() for i in range(4))) for (k, t) in configs}}
print(json.dumps(out, indent=1))
json.dump(out, open(sys.argv[3] if len(sys.argv) > 3 else "spin_ab.json", "w"), indent=1)
