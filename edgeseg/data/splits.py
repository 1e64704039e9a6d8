"""Train / val / test splits: parsing ``--split train=0.8,val=0.1,test=0.1`` and assigning
frames to splits, deterministically, without near-duplicate frames leaking between splits.

The generator shuffles independent frames (``assign_splits``). Recorded frames are not
independent: neighbours in a bag are near-duplicates, so ``assign_sequence_splits`` keeps
whole sequences together when there are enough of them, and otherwise cuts each sequence into
contiguous blocks in time order (only the block boundaries touch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from edgeseg.errors import InputError

ALL_FRAMES = "all"  # ``--split all``: every frame of a folder, whatever its splits


def parse_splits(text: str) -> tuple[tuple[str, float], ...]:
    """``"train=0.7,val=0.1,test=0.2"`` → (("train", 0.7), …); fractions must sum to 1."""
    pairs = []
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            fraction = float(value)
        except ValueError:
            fraction = -1.0
        if not sep or not name.strip() or not 0.0 <= fraction <= 1.0:
            raise InputError(f"--split: expected name=fraction pairs like train=0.7,val=0.3, got "
                             f"{text!r}")
        pairs.append((name.strip(), fraction))
    if abs(sum(f for _, f in pairs) - 1.0) > 1e-6 or len({n for n, _ in pairs}) != len(pairs):
        raise InputError(f"--split: expected distinct names whose fractions sum to 1, got {text!r}")
    if any(name == ALL_FRAMES for name, _ in pairs):
        raise InputError(f"--split: expected split names other than {ALL_FRAMES!r} (it means every "
                         f"frame), got {text!r}")
    return tuple(pairs)


def split_sizes(count: int, splits: Sequence[tuple[str, float]]) -> list[int]:
    """Frames per split for ``count`` frames: largest-remainder rounding of the fractions."""
    raw = [f * count for _, f in splits]
    sizes = [int(math.floor(r)) for r in raw]
    for i in sorted(range(len(raw)), key=lambda k: sizes[k] - raw[k])[: count - sum(sizes)]:
        sizes[i] += 1
    return sizes


def assign_splits(count: int, splits: tuple[tuple[str, float], ...], seed: int, *,
                  contiguous: bool) -> list[str]:
    """The split of each frame: shuffled by ``seed`` (contiguous blocks for sequences, so
    neighbouring frames do not leak between train and test). Largest-remainder rounding."""
    sizes = split_sizes(count, splits)
    names = [name for (name, _), size in zip(splits, sizes) for _ in range(size)]
    if contiguous:
        return names
    order = np.random.default_rng(np.random.SeedSequence([seed, 0x5911])).permutation(count)
    result = [""] * count
    for position, index in enumerate(order):
        result[int(index)] = names[position]
    return result


def assign_sequence_splits(sequences: Sequence[str], splits: tuple[tuple[str, float], ...],
                           seed: int) -> list[str]:
    """The split of each frame of recorded data, given each frame's sequence id (frames in
    time order within a sequence).

    With at least as many sequences as splits, whole sequences go to one split each:
    sequences are shuffled by ``seed`` and each goes to the split furthest below its target
    frame count (a split of fraction 0 gets none). With fewer, every sequence is cut into
    contiguous blocks in its own time order, in the order the splits are given. Same input,
    same answer.
    """
    groups: dict[str, list[int]] = {}
    for index, sequence in enumerate(sequences):
        groups.setdefault(str(sequence), []).append(index)
    result = [""] * len(sequences)
    wanted = [(name, f) for name, f in splits if f > 0]
    if len(groups) >= len(wanted):
        targets = {name: f * len(sequences) for name, f in wanted}
        have = dict.fromkeys(targets, 0)
        order = np.random.default_rng(np.random.SeedSequence([seed, 0x5E9])).permutation(
            sorted(groups))
        # The biggest sequences first, so the small ones can even out the fractions; the
        # shuffle breaks ties between sequences of one length.
        ranked = sorted((str(s) for s in order), key=lambda s: -len(groups[s]))
        for position, sequence in enumerate(ranked):
            empty = [name for name in targets if have[name] == 0]
            left = len(ranked) - position
            if empty and left <= len(empty):  # every split gets at least one sequence
                split = empty[0]
            else:
                split = max(targets, key=lambda name: targets[name] - have[name])
            have[split] += len(groups[sequence])
            for index in groups[sequence]:
                result[index] = split
        return result
    for members in groups.values():
        for index, split in zip(members, assign_splits(len(members), splits, seed, contiguous=True)):
            result[index] = split
    return result
