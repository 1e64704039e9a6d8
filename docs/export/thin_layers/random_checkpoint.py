"""The thesis-width network with random weights, as a checkpoint for the channel benchmark
(speed depends on the shapes, not the weights; no 10-minute training needed):

    python docs/export/thin_layers/random_checkpoint.py OUT.pt
    python -m edgeseg.export.channel_bench OUT.pt DATA OUT_DIR --ratio 0.3 --multiples 16 --min-filters 32

DATA: any ``edgeseg synth`` folder with train and val splits (here ``edgeseg synth --out DATA
--frames 40 --seed 0 --resolution 320x180``), for the parity frames and INT8 calibration.
"""
from __future__ import annotations

import sys

from edgeseg.config import load_profile
from edgeseg.model import build_model_from_profile
from edgeseg.train.checkpoint import save_checkpoint


def main() -> int:
    profile = load_profile("thesis_cpu")
    net = build_model_from_profile(profile, seed=0)
    save_checkpoint(sys.argv[1], profile=profile, model=net.state_dict(), step=0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
