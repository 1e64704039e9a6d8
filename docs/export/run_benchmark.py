"""The export benchmark of both networks (docs/export.md): python docs/export/run_benchmark.py OUT STEPS edge,thesis_cpu"""
import sys
from pathlib import Path
import torch
from edgeseg.benchmarks.export_variants import benchmark_networks
from edgeseg.export.variants import ExportOptions

torch.set_num_threads(1)
data = Path(sys.argv[4] if len(sys.argv) > 4 else "data")  # edgeseg synth --out data --frames 400 --seed 0 --resolution 320x180
steps = int(sys.argv[2])
common = dict(calib_dir=data, calib_frames=32, data_dir=data, finetune_steps=steps,
              eval_frames=40, parity_frames=4, repeats=3, threads=1, progress=False,
              prune=0.8, structured=0.25, hash_ratio=8.0)
networks = {}
for name in sys.argv[3].split(","):
    if name == "edge":
        networks["edge"] = (Path("edgeseg/pretrained/edge_rgbh_crf.pt"), ExportOptions(
            variants=("fp32", "pruned", "structured", "hashed", "int8"), command="bench edge", **common))
    if name == "thesis_cpu":
        # K = 8.5: the per-channel BatchNorm scale and the hash constants cost ~1 % on top of
        # the buckets, so 8.5 keeps fc6/fc7 >= 8x smaller (the goal).
        networks["thesis_cpu"] = (Path("runs/thesis_cpu/model.pt (edgeseg train --profile thesis_cpu --data data --out runs/thesis_cpu)"), ExportOptions(
            variants=("fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8"),
            command="bench thesis_cpu", **dict(common, hash_ratio=8.5)))
benchmark_networks(networks, Path(sys.argv[1]), overwrite=True)
print((Path(sys.argv[1]) / "export_benchmark.md").read_text())
