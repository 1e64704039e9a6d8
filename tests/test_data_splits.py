"""Splits of recorded frames (``edgeseg.data.splits``): deterministic, sequences kept whole, and
``--split all`` for folders without splits."""

from __future__ import annotations

import pytest

from edgeseg.data.format import read_dataset_info, write_dataset_yaml
from edgeseg.data.splits import assign_sequence_splits, parse_splits
from edgeseg.errors import InputError

SPLITS = (("train", 0.8), ("val", 0.1), ("test", 0.1))


def test_one_sequence_is_cut_into_blocks_in_time_order():
    # 10 frames: 8 / 1 / 1, in the order given (largest-remainder rounding, by hand).
    assert assign_sequence_splits(["bag"] * 10, SPLITS, seed=0) == ["train"] * 8 + ["val", "test"]


def test_whole_sequences_stay_in_one_split():
    sequences = [f"s{i}" for i in range(6) for _ in range(5)]   # 6 sequences of 5 frames
    splits = assign_sequence_splits(sequences, (("train", 0.6), ("val", 0.2), ("test", 0.2)), 3)
    by_sequence = {}
    for sequence, split in zip(sequences, splits):
        by_sequence.setdefault(sequence, set()).add(split)
    assert all(len(s) == 1 for s in by_sequence.values())       # no sequence crosses splits
    counts = {name: splits.count(name) for name in ("train", "val", "test")}
    assert counts == {"train": 20, "val": 5, "test": 5}          # 4 / 1 / 1 whole sequences
    assert splits == assign_sequence_splits(sequences, (("train", 0.6), ("val", 0.2),
                                                        ("test", 0.2)), 3)
    # Another seed moves sequences around, not frames within a sequence.
    other = assign_sequence_splits(sequences, (("train", 0.6), ("val", 0.2), ("test", 0.2)), 4)
    assert {name: other.count(name) for name in counts} == counts


def test_every_split_gets_a_sequence_when_there_are_enough():
    sequences = ["big"] * 50 + ["a"] * 2 + ["b"] * 2
    splits = assign_sequence_splits(sequences, SPLITS, 0)
    assert set(splits) == {"train", "val", "test"} and set(splits[:50]) == {"train"}


@pytest.mark.parametrize("text", ["train=0.8,val=0.1", "train=0.5,all=0.5", "train", "a=1,a=0"])
def test_bad_split_text_is_an_input_error(text):
    with pytest.raises(InputError, match="--split"):
        parse_splits(text)


def test_split_all_selects_every_frame_of_a_folder_without_splits(tmp_path):
    write_dataset_yaml(tmp_path, {"classes": ["a", "b"], "frames": [
        {"name": "x", "split": None}, {"name": "y", "split": None}]})
    info = read_dataset_info(tmp_path)
    assert [f.name for f in info.frames_in("all")] == ["x", "y"]
    with pytest.raises(InputError, match="expected frames in split 'test', got none"):
        info.frames_in("test")
