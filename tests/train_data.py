"""Tiny synthetic datasets and profiles shared by the training and evaluation tests."""

from __future__ import annotations

from pathlib import Path

from edgeseg.config import load_profile
from edgeseg.config.schema import Profile
from edgeseg.synth.dataset_writer import SynthJob, generate_dataset
from edgeseg.synth.scene_config import load_scene

# The tiny profile's thin net as RGB-H (the thesis's fusion, fig. 4.14) so all three stages chain.
TINY_RGBH = ("model.input=rgb_h", "model.fusion=early", "encoding.channels=h")


def make_dataset(out: Path, *, frames: int = 12, seed: int = 3, width: int = 96,
                 height: int = 64) -> Path:
    """Render a small train/val/test dataset with ``edgeseg synth``'s generator."""
    generate_dataset(SynthJob(out_dir=out, frames=frames, seed=seed, scene=load_scene("warehouse"),
                              width=width, height=height,
                              splits=(("train", 0.6), ("val", 0.2), ("test", 0.2))), progress=False)
    return out


def tiny_rgbh_profile(*overrides: str) -> Profile:
    """``tiny`` with the RGB-H net and the three thesis stages, for seconds-long runs."""
    return load_profile("tiny", [*TINY_RGBH, "train.stages=[rgb, rgbh, crf]", *overrides])
