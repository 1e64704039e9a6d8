"""Fine-tuning with the compute levers off and on auto, alternated, one process.

python docs/export/ft_levers/ft_levers.py DATA STEPS ROUNDS OUT.json
"""
import copy
import json
import os
import sys
import time
from dataclasses import replace

import torch

from edgeseg.compress.finetune import finetune
from edgeseg.pretrained import default_model_path
from edgeseg.reports.report import cpu_flags
from edgeseg.train.checkpoint import load_trained_net

data, steps, rounds, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
net, profile, _ = load_trained_net(default_model_path("checkpoint"))
profiles = {"off": replace(profile, compress=replace(profile.compress, channels_last=False, bf16=False)),
            "auto": replace(profile, compress=replace(profile.compress, channels_last="auto", bf16="auto"))}
rows = []
for r in range(rounds):
    for name in ("off", "auto") if r % 2 == 0 else ("auto", "off"):
        student = copy.deepcopy(net)
        load = os.getloadavg()[0]
        start = time.perf_counter()
        result = finetune(student, profiles[name], data, steps=steps, seed=0)
        seconds = time.perf_counter() - start
        rows.append({"round": r, "levers": name, "seconds": seconds, "s_per_step": seconds / steps,
                     "first_loss": result.losses[0], "last_loss": result.losses[-1],
                     "reasons": {k: result.levers[k] for k in ("channels_last", "bf16")}, "load": load})
        print(json.dumps(rows[-1]), flush=True)
json.dump({"rows": rows, "steps": steps, "data": data, "torch_threads": torch.get_num_threads(),
           "cpu_flags": sorted(f for f in cpu_flags() if f.startswith(("avx", "amx")))}, open(out, "w"), indent=1)
