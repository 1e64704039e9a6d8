"""Everything checked before the first training step, reported together.

A run that would fail after an hour fails now, with one ``InputError`` listing every
problem: the dataset's class list against the profile's, empty or missing splits, label
values outside the class list and other bad files (``validate_dataset``), a crop larger than
the frames, stages that do not chain, a process count that does not divide the
accumulation, resampled sources (``data.resampled_sources``) without a folder or folders
without a source, and their frames' classes, splits and size at the training scale.
(``--init`` weights are checked against the network when it is built, also before the
first step.)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from edgeseg.config.schema import Profile
from edgeseg.data.format import DatasetInfo, FrameRecord, read_dataset_info, resolve_intrinsics
from edgeseg.data.reader import DatasetReader, read_image_header, validate_dataset
from edgeseg.data.splits import ALL_FRAMES
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.preprocess.resample import scaled_size
from edgeseg.train.stages import chain_problems


@dataclass(frozen=True)
class ResampledData:
    """A resampled source's reader, its share, and the (fx, fy) px it is resampled to."""

    name: str
    fraction: float
    reader: DatasetReader
    target_focal_px: tuple[float, float]


@dataclass
class TrainingData:
    """Readers of the training split and (None when absent) the validation split, and the
    resampled sources of ``data.resampled_sources`` in profile order."""

    train: DatasetReader
    val: DatasetReader | None
    resampled: tuple[ResampledData, ...] = field(default=())
    # Decoded training frames per source (the ``data_cache`` lever), filled by the first stage
    # that caches and read by the next ones: index → Frame.
    frame_caches: dict[str, dict[int, Frame]] = field(default_factory=dict)


def _record_intrinsics(info: DatasetInfo, record: FrameRecord) -> Intrinsics | None:
    """The intrinsics of ``record`` at its RGB image's size (None: missing file or intrinsics,
    which the dataset validation reports)."""
    path = info.root / record.rgb
    data = record.intrinsics or info.intrinsics
    if data is None or not path.is_file():
        return None
    header = read_image_header(path)
    try:
        return resolve_intrinsics(data, header.width, header.height, where=str(path))
    except InputError:
        return None


def _check_resampled(profile: Profile, info: DatasetInfo, folders: Mapping[str, Path],
                     problems: list[str]) -> list[tuple[str, float, DatasetInfo, str]]:
    """Check the resampled folders against ``data.resampled_sources``; the usable ones."""
    sources = profile.data.resampled_sources
    wanted = {s.name for s in sources}
    for name in sorted(set(folders) - wanted):
        problems.append(f"--data {name}={folders[name]}: expected a name of data.resampled_sources "
                        f"({sorted(wanted) or 'none in this profile'}), got {name!r}")
    usable = []
    for source in sources:
        if source.name not in folders:
            problems.append(f"data.resampled_sources {source.name!r}: expected its folder as --data "
                            f"MAIN {source.name}=DIR, got none")
            continue
        try:
            extra = read_dataset_info(folders[source.name])
        except InputError as err:
            problems.append(str(err))
            continue
        mismatch = profile.classes.mismatch(extra.class_names, extra.root)
        if mismatch is not None:
            problems.append(mismatch)
        if not extra.frames_in(source.split):
            problems.append(f"{extra.root}: expected frames in the split {source.split!r} of "
                            f"data.resampled_sources {source.name!r}, got none (splits: "
                            f"{extra.split_names() or 'none'})")
            continue
        if profile.data.validate:
            report = validate_dataset(extra, source.split)
            if not report.ok:
                problems.append(report.summary(max_lines=10).replace("\n", "\n  "))
        usable.append((source.name, source.fraction, extra, source.split))
    return usable


def check_training_inputs(profile: Profile, data_dir: str | Path, *, stages: Sequence[str],
                          world_size: int = 1,
                          resampled_dirs: Mapping[str, Path] | None = None) -> TrainingData:
    """Open the splits and check them and the profile; ``InputError`` listing all problems.

    resampled_dirs: {name: folder} of ``data.resampled_sources`` (``edgeseg train --data MAIN
    NAME=DIR``); their frames are resampled to the main training split's first frame's camera.
    """
    cfg = profile.train
    problems = chain_problems(profile, stages)
    if cfg.accumulate_steps % world_size:
        problems.append(f"train.accumulate_steps: expected a multiple of the {world_size} "
                        f"processes, got {cfg.accumulate_steps}")
    if profile.balance.method == "ignore_subsample" and \
            len(profile.balance.keep_fractions) != len(profile.classes.names):
        problems.append(f"balance.keep_fractions: expected {len(profile.classes.names)} fractions "
                        f"(one per class), got {len(profile.balance.keep_fractions)}")
    try:
        info = read_dataset_info(data_dir)
    except InputError as err:
        raise InputError("training cannot start:\n  " + "\n  ".join(problems + [str(err)])) from None
    class_problem = profile.classes.mismatch(info.class_names, info.root)
    if class_problem is not None:
        problems.append(class_problem)
    if info.ignore_index != profile.classes.ignore_index:
        problems.append(f"{info.root}: expected ignore_index {profile.classes.ignore_index}, got "
                        f"{info.ignore_index}")
    splits = info.split_names()
    train_records = [f for f in info.frames if f.split == cfg.train_split]
    if cfg.train_split == ALL_FRAMES and ALL_FRAMES not in splits:
        train_records = list(info.frames)  # ``--split all``: a folder without splits
    if not train_records:
        problems.append(f"{info.root}: expected frames in the training split {cfg.train_split!r}, "
                        f"got none (splits: {splits or 'none'})")
    # Training on every frame leaves none to validate on (the val frames would be trained on).
    has_val = any(f.split == cfg.val_split for f in info.frames) and \
        len(train_records) < len(info.frames)
    if cfg.validate_every > 0 and not has_val:
        problems.append(f"{info.root}: train.validate_every {cfg.validate_every} expects frames in "
                        f"the validation split {cfg.val_split!r}, got none (splits: {splits or 'none'}"
                        "; set train.validate_every=0 to train without validation)")
    if profile.data.validate:
        for split in [cfg.train_split] + ([cfg.val_split] if has_val else []):
            if split == cfg.train_split and not train_records:
                continue
            report = validate_dataset(info, split)
            if not report.ok:
                problems.append(report.summary(max_lines=10).replace("\n", "\n  "))
    crop = cfg.crop_size
    if crop is not None and train_records:
        size_of = profile.augment.crop_size if (cfg.augment and profile.augment.enabled) else None
        small = []
        for record in train_records:
            path = info.root / record.rgb
            if size_of is not None:
                w, h = size_of
            elif path.is_file():
                header = read_image_header(path)
                w, h = header.width, header.height
            else:
                continue  # reported by the validation
            if w < crop[0] or h < crop[1]:
                small.append(f"{record.name} ({w}x{h})")
        if small:
            problems.append(f"train.crop_size {crop[0]}x{crop[1]}: expected frames at least that "
                            f"large, got {len(small)} smaller: {', '.join(small[:5])}"
                            f"{' …' if len(small) > 5 else ''}")
    usable = _check_resampled(profile, info, resampled_dirs or {}, problems)
    target = _record_intrinsics(info, train_records[0]) if train_records else None
    resampled = []
    for name, fraction, extra, split in usable:
        if target is None:
            break  # the main split's problem is reported already
        focal = (target.fx, target.fy)
        small = []
        for record in extra.frames_in(split):
            k = _record_intrinsics(extra, record)
            if k is None:
                continue  # reported by the validation
            try:
                h, w = scaled_size((k.height, k.width), k, *focal)
            except InputError as err:
                problems.append(f"{extra.root}: {record.name}: {err}")
                break
            if crop is not None and size_of is None and (w < crop[0] or h < crop[1]):
                small.append(f"{record.name} ({k.width}x{k.height} → {w}x{h})")
        if small:
            problems.append(f"train.crop_size {crop[0]}x{crop[1]}: expected frames of {name!r} at "
                            f"least that large at the training scale, got {len(small)} smaller: "
                            f"{', '.join(small[:5])}")
        resampled.append((name, fraction, extra.root, split, focal))
    if problems:
        raise InputError("training cannot start:\n  " + "\n  ".join(problems))
    sources = tuple(ResampledData(name, fraction, DatasetReader(root, split=split, validate=False,
                                                                depth_scale_m=None), focal)
                    for name, fraction, root, split, focal in resampled)
    train = DatasetReader(info, split=cfg.train_split, validate=False, depth_scale_m=None)
    val = DatasetReader(info, split=cfg.val_split, validate=False) if has_val else None
    return TrainingData(train, val, sources)
