"""Resampled high-resolution sources (``data.resampled_sources``): training resamples with the
runtime's own scale stage (identical arrays), every step holds its share, resume stays exact."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from edgeseg.cli.train import parse_data_arguments
from edgeseg.config.loader import load_profile
from edgeseg.data.reader import DatasetReader
from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.errors import ConfigError, InputError
from edgeseg.runtime.model_file import TrainCamera
from edgeseg.runtime.scale import model_scale_size
from edgeseg.runtime.scale import resize_frame as runtime_resize_frame
from edgeseg.train.checkpoint import load_checkpoint
from edgeseg.train.loop import RunSpec, TrainingInterrupted, read_run_spec, train_run
from edgeseg.train.preflight import check_training_inputs
from edgeseg.train.samples import SampleStream, StreamSource, source_of_slot
from tests.train_data import make_dataset, tiny_rgbh_profile

SOURCES = "data.resampled_sources=[{name: hi, fraction: 0.5}]"


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("resampled")
    # The same generator and camera model at twice the resolution: fx doubles with the width.
    return (make_dataset(root / "low", frames=8, width=96, height=64),
            make_dataset(root / "high", frames=6, seed=5, width=192, height=128))


def test_training_resamples_exactly_as_the_runtime_scale_stage(folders) -> None:
    low, high = folders
    profile = tiny_rgbh_profile()
    target = DatasetReader(low, split="train")[0].intrinsics
    reader = DatasetReader(high, split="train")
    dataset = SegmentationDataset(reader, profile, target_focal_px=(target.fx, target.fy))
    frame = reader[0]
    k = frame.intrinsics
    camera = TrainCamera(target.fx, target.fy, target.width, target.height)
    runtime = runtime_resize_frame(frame, model_scale_size(frame.size, k, camera), k)
    trained = dataset.load_frame(0)
    assert trained.size == runtime.size == (64, 96)
    for name in ("points", "rgb", "labels"):
        assert np.array_equal(getattr(trained, name), getattr(runtime, name), equal_nan=True), name
    # An independent oracle for a factor of 2: colour = the rounded 2x2 block mean, points and
    # labels = the pixel nearest each new pixel centre (source pixel 2i + 1).
    blocks = frame.rgb.astype(np.float64).reshape(64, 2, 96, 2, 3).mean(axis=(1, 3))
    assert np.abs(trained.rgb.astype(np.float64) - blocks).max() <= 0.5 + 1e-9
    assert np.array_equal(trained.points, frame.points[1::2, 1::2], equal_nan=True)
    assert np.array_equal(trained.labels, frame.labels[1::2, 1::2])
    assert trained.intrinsics.fx == pytest.approx(target.fx)


def test_every_step_holds_each_source_share() -> None:
    for step in range(200):
        got = [source_of_slot(step, slot, 4, (0.25, 0.25)) for slot in range(4)]
        assert sorted(got) == [0, 0, 1, 2]
    shares = [source_of_slot(step, slot, 3, (0.3,)) for step in range(3000) for slot in range(3)]
    assert abs(np.mean(np.array(shares) == 1) - 0.3) < 0.002
    counts = {sum(source_of_slot(step, slot, 3, (0.3,)) == 1 for slot in range(3))
              for step in range(3000)}
    assert counts == {0, 1}  # floor or ceil of 0.9 per step


def test_stream_reads_the_resampled_source_at_its_slots(folders) -> None:
    low, high = folders
    profile = tiny_rgbh_profile()
    data = check_training_inputs(load_profile("tiny", [*_tiny(), SOURCES]), low,
                                 stages=("rgbh",), resampled_dirs={"hi": high})
    main = SegmentationDataset(data.train, profile)
    extra = SegmentationDataset(data.resampled[0].reader, profile,
                                target_focal_px=data.resampled[0].target_focal_px)
    stream = SampleStream(main, seed=0, stage_index=1, crop_size=None, positions_per_step=2,
                          sources=[StreamSource("hi", 0.5, extra)])
    plain = SampleStream(main, seed=0, stage_index=1, crop_size=None, positions_per_step=2)
    sources = [stream[p]["source"] for p in range(8)]
    assert sorted(sources[0:2]) == sorted(sources[2:4]) == [0, 1]
    for p, source in enumerate(sources):
        sample = stream[p]
        assert sample["rgb"].shape == (3, 64, 96)  # the high-resolution frames at training scale
        if source == 0:  # the main folder's frames are those of a stream without sources
            assert torch.equal(sample["rgb"], plain[p]["rgb"])


def _tiny() -> tuple[str, ...]:
    from tests.train_data import TINY_RGBH
    return (*TINY_RGBH, "train.stages=[rgbh]")


def test_preflight_names_missing_and_unknown_folders(folders) -> None:
    low, high = folders
    profile = load_profile("tiny", [*_tiny(), SOURCES])
    with pytest.raises(InputError, match="expected its folder as --data MAIN hi=DIR"):
        check_training_inputs(profile, low, stages=("rgbh",))
    with pytest.raises(InputError, match="expected a name of data.resampled_sources"):
        check_training_inputs(profile, low, stages=("rgbh",),
                              resampled_dirs={"hi": high, "typo": high})
    big = load_profile("tiny", [*_tiny(), SOURCES, "train.crop_size=[128, 80]",
                                "train.augment=false"])
    with pytest.raises(InputError, match="frames of 'hi' at least that large at the training"):
        check_training_inputs(big, low, stages=("rgbh",), resampled_dirs={"hi": high})


@pytest.mark.parametrize("value, message", [
    ("[{name: hi, fraction: 1.5}]", "fraction: expected a share in \\(0, 1\\)"),
    ("[{name: a, fraction: 0.6}, {name: b, fraction: 0.5}]", "summing to less than 1"),
    ("[{name: a, fraction: 0.1}, {name: a, fraction: 0.1}]", "distinct names"),
    ("[{name: 'a/b', fraction: 0.1}]", "letters, digits"),
    ("[{name: a, fraction: 0.1, folder: x}]", "unknown key"),
])
def test_bad_resampled_sources_are_config_errors(value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_profile("tiny", [f"data.resampled_sources={value}"])


def test_data_arguments_parse_and_reject_bad_pairs() -> None:
    assert parse_data_arguments(["d", "hi=e", "mid=f"]) == (Path("d"), (("hi", Path("e")),
                                                                        ("mid", Path("f"))))
    for bad, message in ((["hi=e"], "main dataset folder first"), (["d", "e"], "NAME=DIR"),
                         (["d", "a=e", "a=f"], "once")):
        with pytest.raises(InputError, match=message):
            parse_data_arguments(bad)


def test_resume_with_resampled_sources_matches_uninterrupted(folders, tmp_path: Path) -> None:
    low, high = folders
    profile = tiny_rgbh_profile("train.stages=[rgbh]", "train.rgbh.iterations=2",
                                "train.checkpoint_every=1", "balance.method=inverse_frequency",
                                SOURCES)

    def spec(out: Path) -> RunSpec:
        return RunSpec(profile=profile, data_dir=low, out_dir=out, stages=("rgbh",),
                       progress=False, resampled_dirs=(("hi", high),))

    reference = load_checkpoint(train_run(spec(tmp_path / "a")))
    with pytest.raises(TrainingInterrupted):
        train_run(spec(tmp_path / "b"), should_stop=lambda stage, step: step == 1)
    assert json.loads((tmp_path / "b/run.json").read_text())["resampled_data"] == {
        "hi": str(high.resolve())}
    resumed = load_checkpoint(train_run(read_run_spec(tmp_path / "b", progress=False)))
    for key, value in reference["model"].items():
        assert torch.equal(value, resumed["model"][key]), key
    plain = tiny_rgbh_profile("train.stages=[rgbh]", "train.rgbh.iterations=2",
                              "train.checkpoint_every=1", "balance.method=inverse_frequency")
    without = load_checkpoint(train_run(RunSpec(profile=plain, data_dir=low, out_dir=tmp_path / "c",
                                                stages=("rgbh",), progress=False)))
    assert any(not torch.equal(v, without["model"][k]) for k, v in reference["model"].items())
