"""``edgeseg segment``: frames (PCD, depth + RGB, dataset folders) → labels, overlays, clouds,
objects and a per-stage timing report, through the edge runtime (no torch)."""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.cli.common import add_depth_image_arguments


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``segment``."""
    p = sub.add_parser(
        "segment", help="segment frames with an exported model (the edge runtime)",
        description="Run the edge runtime (scale → preprocess → infer → CRF → upsample) on PCD "
                    "clouds, depth images with --intrinsics and --rgb, or dataset folders, and "
                    "write labels/, overlays/, clouds/, objects/ (with --objects) and "
                    "segment.json/.md with per-stage timings.")
    p.add_argument("inputs", nargs="+", type=Path,
                   help=".pcd organized clouds, 16-bit depth PNGs or dataset folders, in order")
    p.add_argument("--model", type=Path, default=None,
                   help="exported .onnx model (default: the bundled edge model, CRF as a stage)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--engine", choices=("auto", "onnxruntime", "openvino"), default="auto",
                   help="inference engine (default auto: the fastest installed engine and "
                        "precision, measured, whose labels agree with ONNX Runtime's)")
    p.add_argument("--threads", type=int, default=None, help="engine intra-op threads")
    p.add_argument("--crf-iters", type=int, default=None,
                   help="CRF stage iterations (default: the model's; 0 = no CRF stage)")
    p.add_argument("--objects", action="store_true",
                   help="also write objects/NAME.json: pallets, people, forklifts with 3D "
                        "centroid, extent, nearest point and distances")
    p.add_argument("--cloud", choices=("pcd", "ply", "none"), default="pcd",
                   help="coloured point cloud format (default pcd, organized)")
    add_depth_image_arguments(p)
    p.add_argument("--rgb", type=Path, nargs="+", default=[],
                   help="colour images, one per depth-image input, in the same order")
    p.add_argument("--split", default=None, help="dataset folders: only this split")
    p.add_argument("--plane-policy", choices=("per_sequence", "per_frame"), default="per_sequence",
                   help="frames without a recorded plane: one plane per sequence (default, "
                        "re-estimated as the profile says) or a fit per frame")
    p.add_argument("--zoom", type=float, default=1.0,
                   help="run the net at this multiple of its training scale (default 1.0)")
    p.add_argument("--no-scale", action="store_true",
                   help="feed frames at their own size (no scale stage)")
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into a folder that already holds files")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Segment the inputs and print one line per frame and the stage summary."""
    from edgeseg.cli.common import check_depth_image_arguments, parse_intrinsics, prepare_out_dir
    from edgeseg.evaluation.segment_files import iter_frames, segment_files
    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime import RuntimeConfig, Segmenter

    check_depth_image_arguments(args)
    model = args.model or default_model_path("runtime")
    intrinsics = None
    if args.intrinsics:
        intrinsics = parse_intrinsics(args.intrinsics)
    config = RuntimeConfig(engine=args.engine, threads=args.threads, crf_iterations=args.crf_iters,
                           scale_to_model=not args.no_scale, zoom=args.zoom,
                           plane_policy=args.plane_policy)
    segmenter = Segmenter.from_onnx(model, config)
    frames = iter_frames(args.inputs, intrinsics=intrinsics, rgb_paths=args.rgb,
                         depth_scale_m=args.depth_scale, max_valid_raw=args.max_valid_raw,
                         split=args.split)
    prepare_out_dir(args.out, args.overwrite)
    print(f"segment: {model} on {segmenter.engine_reason}, CRF {segmenter.crf_placement}"
          f" ({segmenter.crf_iterations} stage iterations)")
    report = segment_files(segmenter, frames, args.out, cloud_format=args.cloud,
                           objects=args.objects, model=str(model), on_frame=print)
    stats = report["stages_ms"]
    print("segment: p50 ms " + ", ".join(f"{k} {v['p50']:.1f}" for k, v in stats.items())
          + f"; wrote {len(report['frames'])} frame(s) to {args.out} (segment.json, segment.md)")
    return 0
