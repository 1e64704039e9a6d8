"""``edgeseg eval``: a checkpoint or ONNX model on a dataset split → the thesis's metrics."""

from __future__ import annotations

import argparse
from pathlib import Path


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
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="split to evaluate (default test)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--overlays", type=int, default=4, help="frames to draw overlays of (default 4)")
    p.add_argument("--no-crf", action="store_true",
                   help="checkpoints: evaluate the same weights without the CRF-RNN (its ablation)")
    p.add_argument("--max-frames", type=int, default=0, help="evaluate the first N frames (0 = all)")
    p.add_argument("--trimap-width", type=float, default=20.0,
                   help="headline trimap band width in px (default 20, thesis § 4.2.1)")
    p.add_argument("--trimap-widths", default="2,5,10,20,40,80",
                   help="band widths of the trimap curve, px (default 2,5,10,20,40,80)")
    p.add_argument("--threads", type=int, default=None, help="ONNX Runtime intra-op threads")
    p.add_argument("--device", default="cpu", help="torch device for checkpoints (default cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate and write the report files."""
    from edgeseg.cli.common import parse_floats
    from edgeseg.data.reader import DatasetReader
    from edgeseg.evaluation.outputs import eval_report, write_eval_outputs
    from edgeseg.evaluation.predictors import open_model
    from edgeseg.evaluation.runner import evaluate_split

    widths = parse_floats(args.trimap_widths, len(args.trimap_widths.split(",")), "--trimap-widths")
    predictor = open_model(args.model, device=args.device, threads=args.threads,
                           without_crf=args.no_crf)
    reader = DatasetReader(args.data, split=args.split, validate=True)
    result = evaluate_split(predictor, reader, trimap_widths_px=widths,
                            trimap_width_px=args.trimap_width, overlay_frames=args.overlays,
                            max_frames=args.max_frames, progress=not args.no_progress)
    report = eval_report(result, model=str(args.model), model_kind=predictor.kind,
                         data=str(args.data), split=args.split)
    write_eval_outputs(args.out, report, result)
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"eval: {result.frames} frame(s) of {args.split!r} in {result.seconds:.1f} s: PA "
          f"{fmt(report['PA'])}, mPA {fmt(report['mPA'])}, mIU {fmt(report['mIU'])}, fwIU "
          f"{fmt(report['fwIU'])}, mFP {fmt(report['mFP'])}, trimap {args.trimap_width:g}px mIU "
          f"{fmt(report['trimap_mIU'])}; wrote {args.out}/metrics.json, .csv, .md, trimap.png")
    return 0
