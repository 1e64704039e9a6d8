"""Segment recorded frames to files: the library side of ``edgeseg segment``.

Inputs: organized PCD clouds, 16-bit depth images (with intrinsics and a colour image each),
or dataset folders (``dataset.yaml``, one split or all). Per frame, written as it is done so
an interrupted run keeps every finished frame and a valid report:

- ``labels/NAME.png``: uint8 class indices at the input's size;
- ``overlays/NAME.png``: class colours over the image;
- ``clouds/NAME.pcd`` (organized, x y z rgb label) or ``.ply`` (valid points);
- ``objects/NAME.json`` with ``objects=True``: pallets, people, forklifts with 3D positions;
- ``segment.json`` / ``segment.md``: model, engine, per-frame timings and per-stage p50/p90/p99.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_png, atomic_write_text
from edgeseg.data.reader import DatasetReader
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.io.frames import load_frame
from edgeseg.reports.report import environment_info, markdown_table, write_json
from edgeseg.runtime.result import STAGES, summarize_timings
from edgeseg.runtime.segmenter import Segmenter

CLOUD_FORMATS = ("pcd", "ply", "none")


def iter_frames(inputs: Sequence[Path], *, intrinsics: Intrinsics | None = None,
                rgb_paths: Sequence[Path] = (), depth_scale_m: float = 0.001,
                max_valid_raw: int | None = None, split: str | None = None) -> Iterator[Frame]:
    """Frames of ``inputs`` in order: dataset folders (every frame of ``split``, or all), PCD
    files, or depth images paired with ``rgb_paths`` (one colour image per depth image)."""
    if not inputs:
        raise InputError("expected at least one input (PCD, depth image or dataset folder), "
                         "got none")
    depth_inputs = [p for p in inputs if Path(p).is_file() and Path(p).suffix.lower() != ".pcd"]
    if rgb_paths and len(rgb_paths) != len(depth_inputs):
        raise InputError(f"--rgb: expected one colour image per depth input ({len(depth_inputs)}), "
                         f"got {len(rgb_paths)}")
    missing = [str(p) for p in inputs if not Path(p).exists()]
    if missing:
        raise InputError(f"expected existing inputs, got missing {missing}")
    rgb_of = dict(zip(map(str, depth_inputs), rgb_paths))
    for path in map(Path, inputs):
        if path.is_dir():
            reader = DatasetReader(path, split=split)
            for index in range(len(reader)):
                yield reader[index]
        else:
            yield load_frame(path, intrinsics=intrinsics, depth_scale_m=depth_scale_m,
                             max_valid_raw=max_valid_raw, rgb_path=rgb_of.get(str(path)))


def segment_files(segmenter: Segmenter, frames: Iterator[Frame], out: Path, *,
                  cloud_format: str = "pcd", objects: bool = False, model: str = "",
                  on_frame: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Segment ``frames`` into the existing folder ``out``; returns the report written to
    ``out/segment.json`` (after every frame) and ``out/segment.md``."""
    if cloud_format not in CLOUD_FORMATS:
        raise InputError(f"cloud format: expected one of {list(CLOUD_FORMATS)}, got "
                         f"{cloud_format!r}")
    report: dict[str, Any] = {
        "command": "segment", "model": model, "engine": segmenter.engine.name,
        "engine_reason": segmenter.engine_reason, "crf": segmenter.crf_placement,
        "crf_iterations": segmenter.crf_iterations, "class_names": list(segmenter.class_names),
        "environment": environment_info(), "frames": [], "stages_ms": {}}
    for folder in ("labels", "overlays") + (("clouds",) if cloud_format != "none" else ()) + (
            ("objects",) if objects else ()):
        (out / folder).mkdir(parents=True, exist_ok=True)
    timings = []
    for frame in frames:
        result = segmenter(frame)
        name = frame.name
        files = {"labels": str(atomic_write_png(out / "labels" / f"{name}.png", result.labels)),
                 "overlay": str(atomic_write_png(out / "overlays" / f"{name}.png",
                                                 result.overlay()))}
        if cloud_format != "none":
            files["cloud"] = str(result.write_cloud(out / "clouds" / f"{name}.{cloud_format}"))
        entry = result.to_dict()
        if objects:
            found = [o.to_dict() for o in result.objects()]
            path = out / "objects" / f"{name}.json"
            write_json(path, {"frame": name, "plane": result.plane.coefficients,
                              "objects": found})
            files["objects"] = str(path)
            entry["objects"] = len(found)
        entry["outputs"] = files
        report["frames"].append(entry)
        timings.append(result.timings_ms)
        report["stages_ms"] = summarize_timings(timings)
        write_json(out / "segment.json", report)  # after every frame: Ctrl-C loses nothing
        if on_frame is not None:
            t = result.timings_ms
            on_frame(f"{name}: {frame.size[1]}x{frame.size[0]} (net {result.model_size[1]}x"
                     f"{result.model_size[0]}) in {t['total']:.1f} ms"
                     + (f", {entry['objects']} object(s)" if objects else ""))
    if not timings:
        raise InputError("expected at least one frame in the inputs, got none")
    stats = report["stages_ms"]
    rows = [[stage, stats[stage]["p50"], stats[stage]["p90"], stats[stage]["p99"]]
            for stage in (*STAGES, "total")]
    atomic_write_text(out / "segment.md", (
        f"# edgeseg segment\n\nmodel `{model}`, engine {report['engine_reason']}, CRF "
        f"{report['crf']} ({report['crf_iterations']} iterations as a stage), "
        f"{len(timings)} frame(s)\n\n" + markdown_table(["stage", "p50 ms", "p90 ms", "p99 ms"],
                                                        rows)))
    return report
