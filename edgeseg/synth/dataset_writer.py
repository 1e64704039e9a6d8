"""Generate a dataset folder: render frames (in a process pool), write PNGs and dataset.yaml.

Determinism: frame i is rendered from its own seed ``SeedSequence([seed, i])`` (sequences:
one scene from ``SeedSequence([seed, SCENE_STREAM])`` and per-frame jitter from frame i's),
so the files do not depend on the number of workers or the order they finish in, and the
same seed + scene YAML give byte-identical PNGs and ``dataset.yaml``. Only ``synth.json``
(timings) differs between runs.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import yaml

from edgeseg import __version__
from edgeseg.atomic import atomic_write, atomic_write_text
from edgeseg.config.loader import read_utf8
from edgeseg.data.format import (
    DATASET_FILE,
    DEPTH_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_DIR,
    RGB_DIR,
    default_colours,
    load_dataset_yaml,
    write_dataset_yaml,
)
from edgeseg.data.splits import assign_splits, parse_splits  # noqa: F401 (synth's API)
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
    # Ctrl-C is the parent's to handle: it terminates the pool at once (a worker that caught
    # it would only finish its frame and die with a traceback).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SynthInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``generate_dataset``: ``dataset.yaml`` lists the ``done`` frames
    finished before it (``edgeseg synth --resume`` renders the rest)."""

    def __init__(self, done: int, total: int) -> None:
        super().__init__(f"{done} of {total} frames done")
        self.done = done
        self.total = total


def job_signature(job: SynthJob) -> dict[str, Any]:
    """What must match for ``--resume`` to continue a folder: the inputs of every frame."""
    return {"seed": job.seed, "frames": job.frames, "resolution": [job.width, job.height],
            "sequence": job.sequence, "splits": [[n, f] for n, f in job.splits],
            "scene": scene_to_dict(job.scene)}


def completed_records(job: SynthJob) -> dict[int, dict[str, Any]]:
    """The frames an interrupted run of ``job`` finished (``--resume``), by index.

    Raises ``InputError`` when ``job.out_dir`` holds no interrupted run of this very job.
    """
    out = Path(job.out_dir)
    path = out / DATASET_FILE
    if not path.is_file():
        raise InputError(f"--resume {out}: expected a folder an interrupted edgeseg synth left, "
                         f"got no {DATASET_FILE}")
    try:
        data = load_dataset_yaml(read_utf8(path, InputError))
        generator = data["generator"]
        entries = data["frames"]
        done = {int(e["index"]): e for e in entries}
    except (yaml.YAMLError, TypeError, KeyError, ValueError) as err:
        raise InputError(f"{path}: expected the dataset.yaml edgeseg synth writes, got "
                         f"{type(err).__name__}: {err}") from None
    if generator.get("complete", True):
        raise InputError(f"--resume {out}: expected an interrupted run, got a complete dataset")
    if generator.get("job") != job_signature(job):
        used = {k: v for k, v in (generator.get("job") or {}).items() if k != "scene"}
        raise InputError(f"--resume {out}: expected the interrupted run's options (seed, frames, "
                         f"resolution, split, scene, sequence), got others; that run used {used}")
    for entry in done.values():
        if not all((out / entry[key]).is_file() for key in ("rgb", "depth", "label")):
            raise InputError(f"{path}: expected the files of frame {entry['name']}, got some "
                             "missing")
    return done


def generate_dataset(job: SynthJob, *, progress: bool = True, resume: bool = False
                     ) -> SynthResult:
    """Render ``job.frames`` frames into ``job.out_dir`` and write ``dataset.yaml``.

    The output folder must exist (the CLI checks it is empty or ``--overwrite``). resume:
    keep the frames an interrupted run of the same job finished and render the rest (the
    files are the same as an uninterrupted run's: every frame has its own seed).

    Ctrl-C stops within a second or two, workers included (frames being rendered are
    dropped; every file is written atomically), and leaves a ``dataset.yaml`` of the frames
    finished so far (``generator.complete: false``), which ``DatasetReader`` reads; then
    ``SynthInterrupted`` is raised. ``dataset.yaml`` is also rewritten every
    ``PARTIAL_EVERY_S`` seconds while rendering, so even a killed run leaves one.
    """
    if job.frames < 1:
        raise InputError(f"--frames: expected at least 1 frame, got {job.frames}")
    if not (16 <= job.width <= 8192 and 16 <= job.height <= 8192):
        raise InputError(f"--resolution: expected 16..8192 pixels per side, got "
                         f"{job.width}x{job.height}")
    out = Path(job.out_dir)
    records: list[dict[str, Any] | None] = [None] * job.frames
    if resume:
        for index, entry in completed_records(job).items():
            if 0 <= index < job.frames:
                records[index] = entry
    for sub in (RGB_DIR, DEPTH_DIR, LABEL_DIR):
        (out / sub).mkdir(parents=True, exist_ok=True)
    digits = max(6, len(str(job.frames - 1)))
    names = [f"{i:0{digits}d}" for i in range(job.frames)]
    workers = max(1, min(job.workers, job.frames))
    nthreads = 1 if workers > 1 else 0
    tasks = [(job.scene, job.seed, i, names[i], str(out), job.width, job.height, job.sequence,
              job.frames, nthreads) for i in range(job.frames) if records[i] is None]
    start = time.perf_counter()
    bar = _progress_bar(job.frames - len(tasks), job.frames, progress)
    last_partial = time.monotonic()

    def finished(record: dict[str, Any]) -> None:
        nonlocal last_partial
        records[record["index"]] = record
        bar.update(1)
        if time.monotonic() - last_partial > PARTIAL_EVERY_S:
            _write_dataset(job, records, complete=False)
            last_partial = time.monotonic()

    try:
        if workers == 1 or len(tasks) <= 1:
            for task in tasks:
                finished(_render_and_write(task))
        else:
            # spawn, not fork: the parent may hold Open3D/OpenMP threads that fork would copy
            # in a locked state.
            context = multiprocessing.get_context("spawn")
            with _single_threaded_children():
                pool = context.Pool(min(workers, len(tasks)), initializer=_init_worker)
            try:
                results = pool.imap_unordered(_render_and_write, tasks)
                for _ in range(len(tasks)):
                    while True:
                        try:  # a timeout keeps the wait short enough for Ctrl-C to land
                            record = results.next(timeout=0.2)
                            break
                        except multiprocessing.TimeoutError:
                            continue
                    finished(record)
                pool.close()
            except BaseException:
                pool.terminate()  # queued and running frames are dropped, not finished
                raise
            finally:
                pool.join()
    except KeyboardInterrupt:
        bar.close()
        _remove_temporary_files(out)
        done = _write_dataset(job, records, complete=False)
        raise SynthInterrupted(done, job.frames) from None
    except BaseException:
        bar.close()
        _remove_temporary_files(out)
        _write_dataset(job, records, complete=False)
        raise
    bar.close()
    seconds = time.perf_counter() - start
    _write_dataset(job, records, complete=True)
    ordered = _counts_by_split(job, records)
    table = frequency_table(CLASS_NAMES, ordered)
    atomic_write_text(out / "class_frequencies.md",
                      f"# Class pixel frequencies [%] (cf. thesis table 4.2)\n\n{table}")
    rendered = max(len(tasks), 1)
    return SynthResult(frames=job.frames, seconds=seconds, frames_per_s=rendered / seconds,
                       counts_by_split=ordered, table=table)


PARTIAL_EVERY_S = 10.0


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(initial: int, total: int, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # optional
        return _NoBar()
    return tqdm(total=total, initial=initial, desc="synth", unit="frame")


def _remove_temporary_files(out: Path) -> None:
    """Drop the temporary files of frames a terminated worker was writing (atomic_write's
    ``.<name>.*.tmp.png``): they are not part of the dataset."""
    for sub in (RGB_DIR, DEPTH_DIR, LABEL_DIR):
        for tmp in (out / sub).glob(".*.tmp.png"):
            tmp.unlink(missing_ok=True)


def _counts_by_split(job: SynthJob, records: list[dict[str, Any] | None]
                     ) -> dict[str, np.ndarray]:
    splits = assign_splits(job.frames, job.splits, job.seed, contiguous=job.sequence)
    counts: dict[str, np.ndarray] = {}
    for record, split in zip(records, splits):
        if record is not None:
            counts.setdefault(split, np.zeros(len(CLASS_NAMES), np.int64))
            counts[split] += np.asarray(record["class_pixels"], np.int64)
    ordered = {name: counts[name] for name, _ in job.splits if name in counts}
    ordered["all"] = sum(ordered.values()) if ordered else np.zeros(len(CLASS_NAMES), np.int64)
    return ordered


def _write_dataset(job: SynthJob, records: list[dict[str, Any] | None], *, complete: bool
                   ) -> int:
    """Write ``dataset.yaml`` listing the finished frames; returns how many it lists.

    Splits are assigned over all ``job.frames`` first, so a frame keeps its split whether
    the run finished or not (a resumed run gives the uninterrupted run's file).
    """
    splits = assign_splits(job.frames, job.splits, job.seed, contiguous=job.sequence)
    frames_yaml = []
    for record, split in zip(records, splits):
        if record is None:
            continue
        name = record["name"]
        frames_yaml.append({"name": name, "index": record["index"],
                            "rgb": f"{RGB_DIR}/{name}.png",
                            "depth": f"{DEPTH_DIR}/{name}.png", "label": f"{LABEL_DIR}/{name}.png",
                            "split": split, "ground_plane": record["ground_plane"],
                            "timestamp_s": record["timestamp_s"],
                            "class_pixels": record["class_pixels"]})
    ordered = _counts_by_split(job, records)
    intrinsics = frame_intrinsics(job.scene, job.width, job.height)
    data = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "generator": {"name": "edgeseg synth", "edgeseg_version": __version__,
                      "generator_version": GENERATOR_VERSION, "seed": job.seed,
                      "frames": job.frames, "resolution": [job.width, job.height],
                      "sequence": job.sequence,
                      "fps": job.scene.sequence.fps if job.sequence else None,
                      # false: an interrupted run; `edgeseg synth --resume` renders the rest.
                      "complete": complete, "frames_done": len(frames_yaml),
                      "job": job_signature(job)},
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
    write_dataset_yaml(job.out_dir, data)
    return len(frames_yaml)


def default_workers() -> int:
    """One worker per core (the render is single-threaded numpy per frame)."""
    return max(1, os.cpu_count() or 1)
