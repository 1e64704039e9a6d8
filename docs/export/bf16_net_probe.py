"""Whole-net bf16 autocast training step (norm none, CRF off, stage rgb) in a subprocess."""
import subprocess, sys
CODE = r"""
import sys, time, torch
from dataclasses import replace
from edgeseg.config.loader import load_profile
from edgeseg.model import build_model_from_profile
from edgeseg.train.stages import stage_profile
torch.set_num_threads(1)
width, fc6, norm, dtype, stage = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5]
base = load_profile("edge")
model = replace(base.model, width_multiplier=float(width), fc6=fc6, norm=norm,
                fc6_dilation=1 if fc6 == "original" else 3)
net = build_model_from_profile(stage_profile(replace(base, model=model), stage)).train()
rgb = torch.randn(4, 3, 144, 256) * 50
depth = torch.randn(4, 1, 144, 256) * 50 if net.depth_channels else None
labels = torch.randint(0, 6, (4, 144, 256))
for i in range(2):
    t = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bf16"):
        scores = net(rgb, depth)
    loss = torch.nn.functional.cross_entropy(scores.float(), labels)
    loss.backward()
    print(f"step {i}: {time.perf_counter() - t:.2f} s", flush=True)
"""
for spec in sys.argv[1:]:
    r = subprocess.run([sys.executable, "-c", CODE, *spec.split(":")], capture_output=True, text=True, timeout=600)
    print(f"{spec}: rc={r.returncode} {' | '.join(r.stdout.split(chr(10)))} {r.stderr.strip()[-300:]}", flush=True)
