"""The torch Dataset: same arrays as the runtime path, augmentation, balancing, class checks."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from edgeseg.config import load_profile
from edgeseg.data.reader import DatasetReader
from edgeseg.data.torch_dataset import SAMPLE_KEYS, SegmentationDataset
from edgeseg.errors import InputError, NoValidDepthError
from edgeseg.runtime import FramePreprocessor, prepare_network_input
from edgeseg.synth.dataset_writer import SynthJob, generate_dataset
from edgeseg.synth.scene_config import load_scene


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("torchds") / "ds"
    generate_dataset(SynthJob(out_dir=out, frames=6, seed=2, scene=load_scene("warehouse"),
                              width=160, height=90, splits=(("train", 1.0),)), progress=False)
    return out


@pytest.mark.parametrize("profile_name", ["thesis", "tiny"])  # H and HHA
def test_training_and_runtime_paths_give_identical_arrays(data_dir: Path,
                                                          profile_name: str) -> None:
    profile = load_profile(profile_name)
    reader = DatasetReader(data_dir, split="train")
    dataset = SegmentationDataset(reader, profile, augment=False)
    runtime = FramePreprocessor(profile.ground, profile.encoding)
    for index in range(3):
        sample = dataset[index]
        frame = reader[index]
        encoded = runtime.process(frame).encoded
        rgb, depth = prepare_network_input(frame.rgb, encoded.image_u8, profile.encoding)
        assert sample["rgb"].dtype == torch.float32 and sample["labels"].dtype == torch.int64
        assert np.array_equal(sample["rgb"].numpy(), rgb)
        assert np.array_equal(sample["depth"].numpy(), depth)
        assert depth.shape == (profile.encoding.num_depth_channels, 90, 160)
        assert np.array_equal(sample["labels"].numpy(), frame.labels.astype(np.int64))


def test_augmented_and_balanced_samples(data_dir: Path) -> None:
    profile = load_profile("tiny", ["augment.crop_size=[128, 72]"])
    dataset = SegmentationDataset(DatasetReader(data_dir), profile, augment=True,
                                  balance_labels=True, seed=1)
    sample = dataset[0]
    assert set(sample) == set(SAMPLE_KEYS)
    assert sample["rgb"].shape == (3, 72, 128) and sample["depth"].shape == (3, 72, 128)
    labels = sample["labels"].numpy()
    assert (labels == 255).mean() > 0.3  # ground and void mostly subsampled away
    again = dataset[0]
    assert torch.equal(again["rgb"], sample["rgb"])
    dataset.set_epoch(1)
    assert not torch.equal(dataset[0]["rgb"], sample["rgb"])
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=2)))
    assert batch["rgb"].shape == (2, 3, 72, 128)


def test_the_rgb_stage_samples_skip_only_the_depth(data_dir: Path) -> None:
    # The rgb stage's net reads no depth: its samples are the full path's rgb and labels bit
    # for bit (the same augmentation draws), with an empty depth instead of the encoded one.
    from edgeseg.train.stages import stage_profile

    profile = load_profile("tiny", ["augment.crop_size=[128, 72]"])
    rgb_profile = stage_profile(profile, "rgb")
    reader = DatasetReader(data_dir, split="train")
    full = SegmentationDataset(reader, profile, augment=True, balance_labels=True, seed=3)
    rgb_only = SegmentationDataset(reader, rgb_profile, augment=True, balance_labels=True, seed=3)
    assert full.needs_depth and not rgb_only.needs_depth
    for index in range(len(full)):
        a, b = full.sample(index, out_size=(128, 72)), rgb_only.sample(index, out_size=(128, 72))
        assert torch.equal(a["rgb"], b["rgb"]) and torch.equal(a["labels"], b["labels"])
        assert a["depth"].shape == (3, 72, 128)
        assert b["depth"].shape == (0, 72, 128) and b["depth"].dtype == torch.float32
    batch = next(iter(torch.utils.data.DataLoader(rgb_only, batch_size=2)))
    assert batch["depth"].shape == (2, 0, 72, 128)
    with pytest.raises(InputError, match="expected uint8"):
        FramePreprocessor(profile.ground, profile.encoding).rgb_input(
            replace(reader[0], rgb=reader[0].rgb.astype(np.float32)))
    # A frame (or crop window) without one valid depth point has no height to encode: the full
    # path refuses it (training then takes the whole-frame path), the rgb stage does not need it.
    frame = full.preprocessor.with_ground_plane(reader[0])
    holes = replace(frame, points=np.full_like(frame.points, np.nan))
    plain_full = SegmentationDataset(reader, profile)
    plain_rgb = SegmentationDataset(reader, rgb_profile)
    for dataset in (plain_full, plain_rgb):
        dataset.share_cache({0: holes})
    with pytest.raises(NoValidDepthError):
        plain_full[0]
    sample = plain_rgb[0]
    assert np.array_equal(sample["rgb"].numpy(), prepare_network_input(
        frame.rgb, np.zeros((*frame.rgb.shape[:2], 3), np.uint8), profile.encoding)[0])


def test_class_list_must_match_the_profile(data_dir: Path) -> None:
    profile = load_profile("thesis", ["classes.names=[floor, box]"])
    with pytest.raises(InputError, match="expected the classes"):
        SegmentationDataset(DatasetReader(data_dir), profile)


def test_runtime_and_data_imports_stay_free_of_torch_and_open3d() -> None:
    code = ("import sys, edgeseg.runtime, edgeseg.data.reader, edgeseg.data.augment, "
            "edgeseg.data.balance, edgeseg.synth.scene_config, edgeseg.cli.main; "
            "print(sorted(m for m in ('torch', 'open3d') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
