"""The CRF in the graph (edge_rgbh_crf.onnx, ORT) against the FCN graph + the numpy CRF stage
(edge_rgbh_crf_stage.onnx + SeparableCRF), 320x180 model input, 2 threads, 10 iterations,
interleaved, medians. Inputs: 4 synthetic 960x540 profile frames through the runtime's
scale + preprocess."""
import os, time, json
import numpy as np
from edgeseg.benchmarks.runtime_profile import synthetic_frames
from edgeseg.runtime import Segmenter, RuntimeConfig
stage = Segmenter.from_onnx("edgeseg/pretrained/edge_rgbh_crf_stage.onnx", RuntimeConfig(engine="onnxruntime", threads=2, crf_iterations=10))
graph = Segmenter.from_onnx("edgeseg/pretrained/edge_rgbh_crf.onnx", RuntimeConfig(engine="onnxruntime", threads=2))
frames = list(synthetic_frames(4, 960, 540))
T = {"stage infer": [], "stage crf": [], "graph infer": [], "graph crf": []}
for r in range(16):
    for f in frames:
        for name, seg in (("stage", stage), ("graph", graph)):
            res = seg(f)
            if r:
                T[f"{name} infer"].append(res.timings_ms["infer"]); T[f"{name} crf"].append(res.timings_ms["crf"])
print({k: round(float(np.median(v)), 2) for k, v in T.items()}, os.getloadavg())
