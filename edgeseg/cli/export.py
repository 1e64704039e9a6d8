"""``edgeseg export``: a trained checkpoint → one self-describing ONNX graph (FCN + CRF).

The graph has dynamic batch, height and width and carries the pipeline metadata (profile,
preprocessing spec, class names), so ``edgeseg eval`` and ``edgeseg.runtime`` need the file
alone. The file is checked against torch on a frame-sized random input before the command
reports success. The compressed variants (reduced fc6, pruned, hashed, INT8) belong to the
export issue and will be options of this command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.errors import InputError

# An export whose ONNX Runtime scores drift further than this from torch's is a failure.
MAX_ABS_DIFF = 1e-2
MIN_ARGMAX_AGREEMENT = 0.999


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``export``."""
    p = sub.add_parser(
        "export", help="export a checkpoint to ONNX (FCN + CRF, dynamic size, with metadata)",
        description="Trace a trained network (eval mode, CRF with its inference iterations) into "
                    "one ONNX graph with standard ops, attach the pipeline metadata, write it "
                    "atomically and compare ONNX Runtime with torch on a frame-sized input.")
    p.add_argument("--model", type=Path, required=True,
                   help="edgeseg checkpoint (RUN/model.pt or RUN/<stage>/last.pt)")
    p.add_argument("--out", type=Path, required=True, help="ONNX file to write (.onnx)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.add_argument("--crf", choices=("graph", "stage", "none"), default="graph",
                   help="graph: CRF inside the ONNX graph (default); stage: the graph holds the FCN "
                        "alone and the metadata the trained CRF, which the runtime runs as its own "
                        "stage (numpy/OpenCV, iterations adjustable); none: FCN only, no CRF")
    p.add_argument("--variant", help="variant name stored in the metadata (default: none)")
    p.add_argument("--train-camera", default="auto", metavar="auto|none|FX,FY,W,H",
                   help="pixel scale the net was trained at, for the runtime's scale stage: auto = "
                        "the profile's scene camera at data.resolution (default), none = no "
                        "scale stage, or focal lengths (px) and the size of the training frames")
    p.set_defaults(run=run)


def _train_camera(text: str):
    from edgeseg.cli.common import parse_floats
    from edgeseg.runtime.model_file import TrainCamera

    if text in ("auto", "none"):
        return None
    fx, fy, width, height = parse_floats(text, 4, "--train-camera")
    if not (fx > 0 and fy > 0 and width >= 1 and height >= 1):
        raise InputError(f"--train-camera: expected positive FX,FY,W,H, got {text!r}")
    return TrainCamera(fx, fy, int(width), int(height))


def run(args: argparse.Namespace) -> int:
    """Export, verify and report size and parity."""
    import torch

    from edgeseg.export.onnx_graph import export_onnx, verify_onnx
    from edgeseg.train.checkpoint import load_trained_net

    if args.out.suffix.lower() != ".onnx":
        raise InputError(f"--out: expected a path ending in .onnx, got {args.out}")
    if args.out.exists() and not args.overwrite:
        raise InputError(f"--out: expected a new file, got existing {args.out} (pass --overwrite "
                         "to replace it; nothing was changed)")
    net, profile, _ = load_trained_net(args.model)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    camera = _train_camera(args.train_camera)
    export_onnx(net, profile, args.out, opset=args.opset, crf=args.crf, variant=args.variant,
                train_camera=camera, scale_stage=args.train_camera != "none")
    width, height = profile.data.resolution
    generator = torch.Generator().manual_seed(0)
    rgb = torch.randn(1, 3, height, width, generator=generator) * 50.0
    depth = (torch.randn(1, net.depth_channels, height, width, generator=generator) * 50.0
             if net.depth_channels else None)
    parity = verify_onnx(args.out, net, rgb, depth, crf=args.crf)
    size_mb = args.out.stat().st_size / 1e6
    print(f"export: wrote {args.out} ({size_mb:.2f} MB, CRF: {args.crf}); ONNX Runtime vs torch at "
          f"{width}x{height}: max |Δscores| {parity.max_abs_diff:.2e}, argmax agreement "
          f"{parity.argmax_agreement:.5f}")
    if parity.max_abs_diff > MAX_ABS_DIFF or parity.argmax_agreement < MIN_ARGMAX_AGREEMENT:
        raise RuntimeError(f"export: expected ONNX Runtime to match torch (|Δ| ≤ {MAX_ABS_DIFF}, "
                           f"agreement ≥ {MIN_ARGMAX_AGREEMENT}), got {parity}")
    return 0
