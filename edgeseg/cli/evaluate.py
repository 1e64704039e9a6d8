"""``edgeseg eval``: a checkpoint or ONNX model on a dataset split → the thesis's metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.cli import fleet


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``eval``."""
    p = sub.add_parser(
        "eval", help="evaluate a model (checkpoint or ONNX) on a dataset split",
        description="Confusion matrix → PA, mPA, mIU, fwIU, mFP, per-class PA/IU and trimap-band "
                    "scores over band widths (thesis § 4.2.1), as metrics.json/.csv/.md, "
                    "trimap.png and colourised overlays. ONNX files run on ONNX Runtime without "
                    "torch; checkpoints in torch.")
    p.add_argument("--model", type=Path, required=True,
                   help="edgeseg checkpoint (RUN/model.pt, RUN/<stage>/last.pt) or .onnx file")
    p.add_argument("--data", action="append", required=True, metavar="DIR|GLOB|LIST",
                   help="dataset folder; several (repeat it, a glob, comma-separated, @FILE) "
                        "are scored as one: their confusion matrices summed")
    p.add_argument("--split", default="test",
                   help="split to evaluate (default test; 'all': every frame, e.g. of a folder "
                        "without splits)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--overlays", type=int, default=4, help="frames to draw overlays of (default 4)")
    p.add_argument("--no-crf", action="store_true",
                   help="checkpoints: evaluate the same weights without the CRF-RNN (its ablation)")
    p.add_argument("--max-frames", type=int, default=0, help="evaluate the first N frames (0 = all)")
    p.add_argument("--trimap-width", type=float, default=20.0,
                   help="headline trimap band width in px (default 20, thesis § 4.2.1)")
    p.add_argument("--trimap-widths", default=None,
                   help="band widths of the trimap curve, px, comma-separated (default "
                        "2,5,10,20,40,80: DEFAULT_TRIMAP_WIDTHS_PX)")
    p.add_argument("--threads", type=int, default=None, help="ONNX Runtime intra-op threads")
    p.add_argument("--device", default="cpu", help="torch device for checkpoints (default cpu)")
    p.add_argument("--fallback-plane", metavar="A,B,C,D",
                   help="ground plane (camera frame) for frames whose plane cannot be fitted "
                        "(default: the model profile's ground.fallback_plane; without one such "
                        "frames are skipped and listed in the report)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    fleet.add_cluster_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate and write the report files."""
    from edgeseg.cli.common import parse_floats, prepare_out_dir
    from edgeseg.evaluation.job import evaluate_model
    from edgeseg.evaluation.metrics import DEFAULT_TRIMAP_WIDTHS_PX

    widths = (DEFAULT_TRIMAP_WIDTHS_PX if args.trimap_widths is None else parse_floats(
        args.trimap_widths, len(args.trimap_widths.split(",")), "--trimap-widths"))
    # Checked first: a bad --out must not cost the whole evaluation. An existing folder is
    # written into (its metrics files replaced); a file or a read-only place is an error.
    prepare_out_dir(args.out, overwrite=True, require_empty=False)
    fallback = None
    if args.fallback_plane:
        from edgeseg.geometry.plane import GroundPlane

        fallback = GroundPlane.from_coefficients(parse_floats(args.fallback_plane, 4,
                                                              "--fallback-plane"))
    if fleet.is_many(args.data, args):  # many datasets, on a cluster or in turn
        return fleet.evaluate_many_datasets(args, tuple(widths), None if fallback is None else
                                            tuple(parse_floats(args.fallback_plane, 4,
                                                               "--fallback-plane")))
    args.data = Path(args.data[0])
    done = evaluate_model(args.model, args.data, args.out, split=args.split, device=args.device,
                          threads=args.threads, without_crf=args.no_crf, trimap_widths_px=widths,
                          trimap_width_px=args.trimap_width, overlay_frames=args.overlays,
                          max_frames=args.max_frames, fallback_plane=fallback,
                          progress=not args.no_progress)
    result, report = done.result, done.report
    files = ", ".join(p.name for p in done.files if p.parent == args.out)
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"eval: {result.frames} frame(s) of {args.split!r} in {result.seconds:.1f} s: PA "
          f"{fmt(report['PA'])}, mPA {fmt(report['mPA'])}, mIU {fmt(report['mIU'])}, fwIU "
          f"{fmt(report['fwIU'])}, mFP {fmt(report['mFP'])}, trimap {args.trimap_width:g}px mIU "
          f"{fmt(report['trimap_mIU'])}; wrote {files} to {args.out}")
    if result.skipped:
        print(f"eval: skipped {len(result.skipped)} frame(s) (listed in metrics.md): "
              f"{', '.join(name for name, _ in result.skipped[:10])}"
              f"{' …' if len(result.skipped) > 10 else ''}")
    if result.fallback_plane:
        print(f"eval: {len(result.fallback_plane)} frame(s) used ground.fallback_plane")
    return 0
