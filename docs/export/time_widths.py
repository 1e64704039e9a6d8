"""Seconds per training step (4 crops of 256x144, Adam, BN) for candidate widths, 1 thread."""
import sys, time
import torch
from dataclasses import replace
from edgeseg.config.loader import load_profile
from edgeseg.model import build_model_from_profile
from edgeseg.train.stages import stage_profile

torch.set_num_threads(1)
base = load_profile("edge")
for spec in sys.argv[1:]:
    width, fc6, stage = spec.split(":")
    model = replace(base.model, width_multiplier=float(width), fc6=fc6,
                    fc6_dilation=1 if fc6 == "original" else 3)
    prof = stage_profile(replace(base, model=model), stage)
    net = build_model_from_profile(prof).train()
    params = sum(p.numel() for p in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    rgb = torch.randn(4, 3, 144, 256) * 50
    depth = torch.randn(4, 1, 144, 256) * 50 if net.depth_channels else None
    labels = torch.randint(0, 6, (4, 144, 256))
    times = []
    for i in range(4):
        t = time.perf_counter()
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(net(rgb, depth), labels)
        loss.backward(); opt.step()
        times.append(time.perf_counter() - t)
    print(f"{spec}: {params/1e6:.1f} M params, s/step {[round(x,2) for x in times]}", flush=True)
