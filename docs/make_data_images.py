"""Regenerate the pictures in docs/data.md: ``python docs/make_data_images.py``.

Reads frames from dataset folders written by ``edgeseg synth`` (default: the commands in
docs/data.md) and writes RGB | depth | labels | H previews, an augmentation example and a
sequence strip to docs/images/, each tile downscaled to 480x270.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from edgeseg.atomic import atomic_write_png
from edgeseg.config import load_profile
from edgeseg.data.augment import DonorPool, FrameAugmenter
from edgeseg.data.format import default_colours
from edgeseg.data.preview import frame_preview
from edgeseg.data.reader import DatasetReader

TILE = (480, 270)


def _small(frame):
    """The frame with every image downscaled to TILE (points and labels nearest)."""
    w, h = TILE
    k = frame.intrinsics.scaled(w, h)
    return replace(frame, points=cv2.resize(frame.points, TILE, interpolation=cv2.INTER_NEAREST),
                   rgb=cv2.resize(frame.rgb, TILE, interpolation=cv2.INTER_AREA),
                   labels=cv2.resize(frame.labels, TILE, interpolation=cv2.INTER_NEAREST),
                   intrinsics=k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--default", type=Path, default=Path("/tmp/edgeseg_synth500"))
    parser.add_argument("--heldout", type=Path, default=Path("/tmp/edgeseg_heldout"))
    parser.add_argument("--sequence", type=Path, default=Path("/tmp/edgeseg_sequence"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "images")
    args = parser.parse_args()
    reader = DatasetReader(args.default, validate=False)
    colours = default_colours(reader.info.class_names)
    for i, index in enumerate((0, 1, 2, 3)):
        atomic_write_png(args.out / f"synth_default_{i}.png",
                         frame_preview(_small(reader[index]), colours))
    heldout = DatasetReader(args.heldout, validate=False)
    for i in range(2):
        atomic_write_png(args.out / f"synth_heldout_{i}.png",
                         frame_preview(_small(heldout[i]), colours))
    profile = load_profile("thesis")
    donors = DonorPool(load=lambda j: reader[j], class_pixels=reader.class_pixels()[:40])
    augment = FrameAugmenter(replace(profile.augment, cut_paste_probability=1.0,
                                     void_replace_probability=1.0, marker_probability=1.0),
                             class_names=reader.info.class_names, donors=donors)
    augmented = augment(reader[1], np.random.default_rng(5))
    atomic_write_png(args.out / "augment_example.png",
                     frame_preview(_small(augmented), colours))
    sequence = DatasetReader(args.sequence, validate=False)
    picks = np.linspace(0, len(sequence) - 1, 4).round().astype(int)
    strip = np.concatenate([cv2.resize(sequence[int(j)].rgb, (320, 180)) for j in picks], axis=1)
    atomic_write_png(args.out / "sequence_strip.png", strip)


if __name__ == "__main__":
    main()
