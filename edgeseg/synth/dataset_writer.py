"""Generate a dataset folder: render frames (in a process pool), write PNGs and dataset.yaml.

Determinism: frame i is rendered from its own seed ``SeedSequence([seed, i])`` (sequences:
one scene from ``SeedSequence([seed, SCENE_STREAM])`` and per-frame jitter from frame i's),
so the files do not depend on the number of workers or the order they finish in, and the
same seed + scene YAML give byte-identical PNGs and ``dataset.yaml``. Only ``synth.json``
(timings) differs between runs.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from edgeseg import __version__
from edgeseg.atomic import atomic_write, atomic_write_text
from edgeseg.data.format import (
    DEPTH_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_DIR,
    RGB_DIR,
    default_colours,
    write_dataset_yaml,
)
from edgeseg.data.statistics import class_frequencies, class_pixel_counts, frequency_table
from edgeseg.errors import InputError
from edgeseg.geometry.camera import Intrinsics
from edgeseg.io.depth_png import write_depth_png
from edgeseg.synth.objects import CLASS_NAMES
from edgeseg.synth.scene_config import SceneConfig, scene_to_dict

if TYPE_CHECKING:
    from edgeseg.synth.layout import SceneLayout
    from edgeseg.synth.render import RenderedFrame

GENERATOR_VERSION = 1
SCENE_STREAM = 2**31 - 1
DEPTH_SCALE_M = 0.001
# RGB with sensor noise barely compresses with LZ77: Huffman coding of the SUB-filtered rows
# is 3-4x faster than the default and within 5 % of its size.
RGB_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY,
                  cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY, cv2.IMWRITE_PNG_FILTER,
                  cv2.IMWRITE_PNG_FILTER_SUB]
LABEL_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY,
                    cv2.IMWRITE_PNG_STRATEGY_RLE]


@dataclass(frozen=True)
class SynthJob:
    """What to generate. ``splits``: (name, fraction) pairs summing to 1."""

    out_dir: Path
    frames: int
    seed: int
    scene: SceneConfig
    width: int = 960
    height: int = 540
    splits: tuple[tuple[str, float], ...] = (("train", 0.7), ("val", 0.1), ("test", 0.2))
    sequence: bool = False
    workers: int = 1


@dataclass(frozen=True)
class SynthResult:
    """What was generated and how fast."""

    frames: int
    seconds: float
    frames_per_s: float
    counts_by_split: dict[str, np.ndarray]
    table: str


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
    return tuple(pairs)


def assign_splits(count: int, splits: tuple[tuple[str, float], ...], seed: int, *,
                  contiguous: bool) -> list[str]:
    """The split of each frame: shuffled by ``seed`` (contiguous blocks for sequences, so
    neighbouring frames do not leak between train and test). Largest-remainder rounding."""
    raw = [f * count for _, f in splits]
    sizes = [int(math.floor(r)) for r in raw]
    for i in sorted(range(len(raw)), key=lambda k: sizes[k] - raw[k])[: count - sum(sizes)]:
        sizes[i] += 1
    names = [name for (name, _), size in zip(splits, sizes) for _ in range(size)]
    if contiguous:
        return names
    order = np.random.default_rng(np.random.SeedSequence([seed, 0x5911])).permutation(count)
    result = [""] * count
    for position, index in enumerate(order):
        result[int(index)] = names[position]
    return result


def frame_intrinsics(scene: SceneConfig, width: int, height: int) -> Intrinsics:
    """The scene camera's intrinsics (Kinect v2 colour, 1920x1080) scaled to the output."""
    c = scene.camera
    return Intrinsics(c.fx, c.fy, c.cx, c.cy, c.width, c.height).scaled(width, height)


_CACHE: dict[Any, Any] = {}


def _texture_bank(seed: int):
    from edgeseg.synth.textures import TextureBank

    key = ("bank", seed)
    if key not in _CACHE:
        _CACHE[key] = TextureBank.create(seed)
    return _CACHE[key]


def _sequence_layout(scene: SceneConfig, seed: int, frames: int):
    from edgeseg.synth.layout import sample_layout

    key = ("sequence", scene, seed, frames)
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        rng = np.random.default_rng(np.random.SeedSequence([seed, SCENE_STREAM]))
        _CACHE[key] = sample_layout(scene, rng, duration_s=frames / scene.sequence.fps)
    return _CACHE[key]


def render_indexed_frame(scene: SceneConfig, *, seed: int, index: int, width: int, height: int,
                         sequence: bool = False, sequence_frames: int = 1, nthreads: int = 0
                         ) -> tuple[RenderedFrame, float | None, SceneLayout]:
    """Render frame ``index`` of a dataset exactly as the generator does.

    Returns (RenderedFrame, timestamp_s or None, SceneLayout).
    """
    from edgeseg.synth.layout import sample_layout
    from edgeseg.synth.render import render_frame

    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    if sequence:
        layout = _sequence_layout(scene, seed, sequence_frames)
        t = index / scene.sequence.fps
    else:
        layout = sample_layout(scene, rng)
        t = 0.0
    pose = layout.camera_at(t, rng)
    frame = render_frame(layout, geometry=layout.geometry_at(t), pose=pose,
                         intrinsics=frame_intrinsics(scene, width, height),
                         bank=_texture_bank(seed), rng=rng, nthreads=nthreads)
    return frame, (t if sequence else None), layout


def _write_png(path: Path, image: np.ndarray, params: list[int]) -> None:
    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), image, params):
            raise OSError(f"could not write PNG {path}")

    atomic_write(path, write)


def _render_and_write(task: tuple) -> dict[str, Any]:
    """Worker: render one frame, write its three PNGs, return its dataset.yaml entry."""
    scene, seed, index, name, out_dir, width, height, sequence, total, nthreads = task
    frame, timestamp, _ = render_indexed_frame(scene, seed=seed, index=index, width=width,
                                               height=height, sequence=sequence,
                                               sequence_frames=total, nthreads=nthreads)
    out = Path(out_dir)
    _write_png(out / RGB_DIR / f"{name}.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
               RGB_PNG_PARAMS)
    write_depth_png(out / DEPTH_DIR / f"{name}.png", frame.depth_m, DEPTH_SCALE_M)
    _write_png(out / LABEL_DIR / f"{name}.png", frame.labels, LABEL_PNG_PARAMS)
    counts = class_pixel_counts(frame.labels, len(CLASS_NAMES))
    return {"index": index, "name": name, "ground_plane": [round(v, 9) for v in
                                                           frame.plane.coefficients],
            "timestamp_s": timestamp, "class_pixels": [int(c) for c in counts]}


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Spawned workers inherit one thread per math library (read when they import numpy):
    one process per core is the parallelism, extra BLAS/OpenMP threads only oversubscribe."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    os.environ.update({k: "1" for k in _THREAD_VARIABLES})
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _init_worker() -> None:
    # One thread per process: the pool already keeps every core busy.
    cv2.setNumThreads(1)


def generate_dataset(job: SynthJob, *, progress: bool = True) -> SynthResult:
    """Render ``job.frames`` frames into ``job.out_dir`` and write ``dataset.yaml``.

    The output folder must exist (the CLI checks it is empty or ``--overwrite``).
    """
    from tqdm import tqdm

    if job.frames < 1:
        raise InputError(f"--frames: expected at least 1 frame, got {job.frames}")
    if not (16 <= job.width <= 8192 and 16 <= job.height <= 8192):
        raise InputError(f"--resolution: expected 16..8192 pixels per side, got "
                         f"{job.width}x{job.height}")
    out = Path(job.out_dir)
    for sub in (RGB_DIR, DEPTH_DIR, LABEL_DIR):
        (out / sub).mkdir(parents=True, exist_ok=True)
    digits = max(6, len(str(job.frames - 1)))
    names = [f"{i:0{digits}d}" for i in range(job.frames)]
    workers = max(1, min(job.workers, job.frames))
    nthreads = 1 if workers > 1 else 0
    tasks = [(job.scene, job.seed, i, names[i], str(out), job.width, job.height, job.sequence,
              job.frames, nthreads) for i in range(job.frames)]
    records: list[dict[str, Any] | None] = [None] * job.frames
    start = time.perf_counter()
    bar = tqdm(total=job.frames, desc="synth", unit="frame", disable=not progress)
    try:
        if workers == 1:
            for task in tasks:
                record = _render_and_write(task)
                records[record["index"]] = record
                bar.update(1)
        else:
            # spawn, not fork: the parent may hold Open3D/OpenMP threads that fork would copy
            # in a locked state.
            context = multiprocessing.get_context("spawn")
            with _single_threaded_children(), ProcessPoolExecutor(
                    workers, mp_context=context, initializer=_init_worker) as pool:
                for future in as_completed([pool.submit(_render_and_write, t) for t in tasks]):
                    record = future.result()
                    records[record["index"]] = record
                    bar.update(1)
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    splits = assign_splits(job.frames, job.splits, job.seed, contiguous=job.sequence)
    counts_by_split: dict[str, np.ndarray] = {}
    frames_yaml = []
    for record, split in zip(records, splits):
        assert record is not None
        counts_by_split.setdefault(split, np.zeros(len(CLASS_NAMES), np.int64))
        counts_by_split[split] += np.asarray(record["class_pixels"], np.int64)
        name = record["name"]
        frames_yaml.append({"name": name, "rgb": f"{RGB_DIR}/{name}.png",
                            "depth": f"{DEPTH_DIR}/{name}.png", "label": f"{LABEL_DIR}/{name}.png",
                            "split": split, "ground_plane": record["ground_plane"],
                            "timestamp_s": record["timestamp_s"],
                            "class_pixels": record["class_pixels"]})
    ordered = {name: counts_by_split[name] for name, _ in job.splits if name in counts_by_split}
    ordered["all"] = sum(ordered.values())
    intrinsics = frame_intrinsics(job.scene, job.width, job.height)
    data = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "generator": {"name": "edgeseg synth", "edgeseg_version": __version__,
                      "generator_version": GENERATOR_VERSION, "seed": job.seed,
                      "frames": job.frames, "resolution": [job.width, job.height],
                      "sequence": job.sequence,
                      "fps": job.scene.sequence.fps if job.sequence else None},
        "classes": {"names": list(CLASS_NAMES), "ignore_index": 255,
                    "colours": [list(c) for c in default_colours(CLASS_NAMES)]},
        "depth_scale_m": DEPTH_SCALE_M,
        "intrinsics": intrinsics.to_dict(),
        "splits": {name: [f["name"] for f in frames_yaml if f["split"] == name]
                   for name, _ in job.splits},
        "class_pixels": {k: [int(c) for c in v] for k, v in ordered.items()},
        "class_frequencies": {k: {n: round(float(f), 6) for n, f in
                                  zip(CLASS_NAMES, class_frequencies(v))}
                              for k, v in ordered.items()},
        "scene": scene_to_dict(job.scene),
        "frames": frames_yaml,
    }
    write_dataset_yaml(out, data)
    table = frequency_table(CLASS_NAMES, ordered)
    atomic_write_text(out / "class_frequencies.md",
                      f"# Class pixel frequencies [%] (cf. thesis table 4.2)\n\n{table}")
    return SynthResult(frames=job.frames, seconds=seconds, frames_per_s=job.frames / seconds,
                       counts_by_split=ordered, table=table)


def default_workers() -> int:
    """One worker per core (the render is single-threaded numpy per frame)."""
    return max(1, os.cpu_count() or 1)
