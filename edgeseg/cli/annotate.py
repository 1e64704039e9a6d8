"""``edgeseg select``, ``edgeseg prelabel``, ``edgeseg import-labels``: from extracted frames to
labelled ones (docs/real-data.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgeseg.cli.common import add_ground_profile_argument, add_split_arguments, prepare_out_dir
from edgeseg.cli.fleet import add_select_options
from edgeseg.errors import InputError

FORMAT_CHOICES = ("cvat", "coco", "labelme", "label-studio")


def _default_model() -> Path:
    from edgeseg.pretrained import default_model_path

    return Path(default_model_path("runtime"))


def _add_runtime_arguments(p: argparse.ArgumentParser) -> None:
    """What select and prelabel share: the model's rig, threads, the output folder, progress."""
    add_ground_profile_argument(p)
    p.add_argument("--threads", type=int, default=None, help="ONNX Runtime intra-op threads")
    p.add_argument("--overwrite", action="store_true", help="allow a folder that holds files")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``select``, ``prelabel`` and ``import-labels``."""
    p = sub.add_parser(
        "select", help="pick the frames whose labels would teach the model most",
        description="Score every frame of a dataset folder by the model's uncertainty (mean "
                    "softmax entropy), pick the N most uncertain, skipping near-duplicates of "
                    "frames already picked, and copy them into a new dataset folder "
                    "(select.json/.md list every frame's scores). Several dataset folders and "
                    "bags are scored together, on a Ray cluster with --cluster "
                    "(docs/cluster.md).")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="dataset folder (e.g. from edgeseg extract) or bag (.bag, .db3, .mcap, "
                        "rosbag2 folder; read as edgeseg extract --every N reads it); also a "
                        "glob, comma-separated paths or @FILE (one a line); with two or more, "
                        "a frame's name in --out is INPUT-FRAME")
    p.add_argument("--model", type=Path, default=None,
                   help="ONNX model (default: the bundled default model)")
    p.add_argument("--count", type=int, required=True, metavar="N", help="frames to pick")
    p.add_argument("--min-distance", type=float, default=None, metavar="D",
                   help="skip frames closer than D (mean abs. difference of grey and depth "
                        "thumbnails, 0..1) to a picked one (default 0.04)")
    p.add_argument("--split", default=None, help="score only this split (default: all frames)")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder (new or empty)")
    _add_runtime_arguments(p)
    add_select_options(p)
    p.set_defaults(run=run_select)

    p = sub.add_parser(
        "prelabel", help="write a model's labels as editable annotations",
        description="Segment every frame of a dataset folder and write the labels as polygons "
                    "per region with class names (CVAT 1.1 XML, COCO RLE JSON, LabelMe JSON or "
                    "Label Studio tasks with predictions), the images and mask PNGs, so an "
                    "annotator corrects instead of drawing.")
    p.add_argument("frames", type=Path, help="dataset folder (e.g. from edgeseg extract/select)")
    p.add_argument("--model", type=Path, default=None,
                   help="ONNX model (default: the bundled default model)")
    p.add_argument("--format", required=True, choices=FORMAT_CHOICES, help="annotation format")
    p.add_argument("--split", default=None, help="only this split (default: all frames)")
    p.add_argument("--out", type=Path, required=True, help="output folder (new or empty)")
    p.add_argument("--image-url-prefix", default=None,
                   help="label-studio: prefix of each task's image URL (default "
                        "/data/local-files/?d=, Label Studio's local file serving)")
    _add_runtime_arguments(p)
    p.set_defaults(run=run_prelabel)

    p = sub.add_parser(
        "import-labels", help="turn a corrected annotation export into a dataset folder",
        description="Read a CVAT / COCO / LabelMe / Label Studio export, map its class names to "
                    "the frames' classes by name, paint each image's regions in order, and "
                    "write a dataset folder with each frame's colour, depth, camera and the "
                    "labels; frames without a label are listed and skipped.")
    p.add_argument("export", type=Path,
                   help="the export: a prelabel folder edited in place, or the exported file")
    p.add_argument("--format", required=True, choices=FORMAT_CHOICES, help="annotation format")
    p.add_argument("--frames", type=Path, default=None,
                   help="the dataset folder the export was made from (default: the one its "
                        "prelabel.yaml names)")
    p.add_argument("--rename", action="append", default=[], metavar="THEIRS=OURS",
                   help="map a class name of the export to one of ours (repeatable)")
    add_split_arguments(p)
    p.add_argument("--out", type=Path, required=True, help="output dataset folder (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="allow a folder that holds files")
    p.set_defaults(run=run_import)


def run_select(args: argparse.Namespace) -> int:
    """Score, pick, copy; print the picks. Many inputs (or a cluster): ``select_many_inputs``."""
    from edgeseg.annotate.select import DEFAULT_MIN_DISTANCE, select_frames
    from edgeseg.cli.fleet import select_is_many, select_many_inputs

    model = args.model or _default_model()
    min_distance = DEFAULT_MIN_DISTANCE if args.min_distance is None else args.min_distance
    if select_is_many(args):
        return select_many_inputs(args, model, min_distance)
    prepare_out_dir(args.out, args.overwrite)
    summary = select_frames(Path(args.inputs[0]), model, args.count, args.out,
                            min_distance=min_distance, split=args.split, threads=args.threads,
                            ground_profile=args.ground_profile,
                            progress=not args.no_progress and sys.stderr.isatty())
    print(f"select: picked {len(summary.picked)} of {summary.scored} frames in "
          f"{summary.seconds:.1f} s: {', '.join(summary.picked)}; wrote {args.out} "
          "(select.md ranks every frame)")
    return 0


def run_prelabel(args: argparse.Namespace) -> int:
    """Pre-label and print where the annotations are."""
    from edgeseg.annotate.prelabel import prelabel_frames

    if args.image_url_prefix is not None and args.format != "label-studio":
        raise InputError(f"--image-url-prefix: expected --format label-studio, got --format "
                         f"{args.format}")
    model = args.model or _default_model()
    prepare_out_dir(args.out, args.overwrite)
    summary = prelabel_frames(args.frames, model, args.format, args.out, split=args.split,
                              threads=args.threads, image_url_prefix=args.image_url_prefix,
                              ground_profile=args.ground_profile,
                              progress=not args.no_progress and sys.stderr.isatty())
    print(f"prelabel: {summary.frames} frame(s) in {summary.seconds:.1f} s as {args.format}; wrote "
          f"{len(summary.files)} files to {args.out} (edit them, then: edgeseg import-labels "
          f"{args.out} --format {args.format} --out DATASET)")
    return 0


def _parse_rename(items: list[str]) -> dict[str, str]:
    mapping = {}
    for item in items:
        theirs, sep, ours = item.partition("=")
        if not sep or not theirs or not ours:
            raise InputError(f"--rename: expected THEIRS=OURS, got {item!r}")
        mapping[theirs] = ours
    return mapping


def run_import(args: argparse.Namespace) -> int:
    """Import and print what was written and what was skipped."""
    from edgeseg.annotate.importer import plan_import, write_import
    from edgeseg.data.splits import parse_splits

    splits = parse_splits(args.split)
    rename = _parse_rename(args.rename)
    if args.out.exists() and args.out.resolve() in (args.export.resolve(),
                                                    *([args.frames.resolve()] if args.frames
                                                      else [])):
        raise InputError(f"--out: expected a folder apart from the export and the frames, got "
                         f"{args.out}")
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"--out: expected a folder, got the file {args.out}")
    # Everything is read and checked first: a bad export leaves no folder behind.
    plan = plan_import(args.export, args.format, frames=args.frames, splits=splits,
                       seed=args.seed, rename=rename)
    prepare_out_dir(args.out, args.overwrite)
    summary = write_import(plan, args.out)
    counts = ", ".join(f"{n} {k}" for k, n in summary.split_counts.items())
    print(f"import-labels: {len(summary.imported)} labelled frame(s) ({counts}); wrote {args.out}")
    if summary.unlabelled:
        shown = ", ".join(summary.unlabelled[:20])
        print(f"import-labels: skipped {len(summary.unlabelled)} frame(s) without a label: {shown}"
              f"{' …' if len(summary.unlabelled) > 20 else ''}")
    return 0
