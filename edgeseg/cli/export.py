"""``edgeseg export``: a trained checkpoint → self-describing ONNX graphs (FCN + CRF).

Two forms. ``--out F.onnx``: one FP32 graph (dynamic batch, height and width, pipeline
metadata), checked against torch before it is kept. ``--out DIR``: the FP32 graph and the
compressed variants asked for (``--variant``, or implied by ``--prune``, ``--structured``,
``--hash-ratio``, ``--quantize int8``), each checked against its parent, measured and listed
in ``DIR/manifest.json`` + ``manifest.md`` (``edgeseg.export.variants``; docs/export.md).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from edgeseg.cli.common import prepare_out_dir
from edgeseg.errors import InputError

VARIANT_CHOICES = ("fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``export``."""
    p = sub.add_parser(
        "export", help="export a checkpoint to ONNX: one graph, or a folder of compressed variants",
        description="Trace a trained network (eval mode, CRF with its inference iterations) into "
                    "ONNX with standard ops and the pipeline metadata. --out F.onnx writes one "
                    "FP32 graph; --out DIR writes the FP32 graph and the compressed variants "
                    "(reduced fc6, magnitude pruning, structured pruning, hashed weights, INT8), "
                    "each checked against its parent on real frames, with a manifest of sizes, "
                    "MACs, parity, scores and latency. See docs/export.md.")
    p.add_argument("--model", type=Path, required=True,
                   help="edgeseg checkpoint (RUN/model.pt or RUN/<stage>/last.pt)")
    p.add_argument("--out", type=Path, required=True,
                   help="ONNX file to write (.onnx), or a folder for a variant export")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file or export folder")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset, 13..20 (default 17)")
    p.add_argument("--crf", choices=("graph", "stage", "none"), default="graph",
                   help="graph: CRF inside the ONNX graph (default); stage: the graph holds the FCN "
                        "alone and the metadata the trained CRF, which the runtime runs as its own "
                        "stage (numpy/OpenCV, iterations adjustable); none: FCN only, no CRF")
    p.add_argument("--train-camera", default="auto", metavar="auto|none|FX,FY,W,H",
                   help="pixel scale the net was trained at, for the runtime's scale stage: auto = "
                        "the profile's scene camera at data.resolution (default), none = no "
                        "scale stage, or focal lengths (px) and the size of the training frames")
    g = p.add_argument_group("variants (folder form)")
    g.add_argument("--variant", action="append", default=[], metavar="NAME",
                   help=f"variant(s) to add, repeatable or comma-separated: {', '.join(VARIANT_CHOICES)}")
    g.add_argument("--prune", type=float, metavar="SPARSITY",
                   help="magnitude pruning to this sparsity in [0, 1) (adds 'pruned'; default 0.8)")
    g.add_argument("--prune-scope", choices=("global", "layer"), default="global",
                   help="rank weights over all layers (default: small early layers lose less, as "
                        "in Han et al.) or per layer")
    g.add_argument("--structured", type=float, metavar="RATIO",
                   help="remove this fraction of each layer's filters (adds 'structured'; default 0.5)")
    g.add_argument("--hash-ratio", type=float, metavar="K",
                   help="HashedNets: K dense weights per stored value in the hashed layers (adds "
                        "'hashed'; default 8)")
    g.add_argument("--hash-layers", default="fc6,fc7", help="layers to hash (default fc6,fc7)")
    g.add_argument("--quantize", choices=("int8",), help="add INT8 (QDQ) graphs of the dense variants")
    g.add_argument("--calib", type=Path, metavar="DATA", help="dataset folder for INT8 calibration")
    g.add_argument("--calib-frames", type=int, default=32, help="calibration frames (default 32)")
    g.add_argument("--finetune-steps", type=int, default=0, metavar="N",
                   help="fine-tuning budget: at most N steps per weight-changing variant, fewer when "
                        "the validation loss stops falling (needs --data; an interrupted export "
                        "run again with the same options resumes)")
    g.add_argument("--finetune-lr", type=float, help="fine-tuning learning rate (default: the "
                                                     "profile's last stage)")
    g.add_argument("--no-distill", action="store_true",
                   help="fine-tune on the labels alone (default: plus distillation from the FP32 "
                        "parent, the profile's compress.distill_weight / distill_temperature)")
    g.add_argument("--set", action="append", default=[], metavar="compress.KEY=VALUE",
                   help="override the fine-tuning settings of the checkpoint's profile, e.g. "
                        "compress.distill_temperature=4 (repeatable; see docs/export.md)")
    g.add_argument("--channel-multiple", type=int, metavar="M",
                   help="structured pruning keeps filter counts that are multiples of M (default: "
                        "the profile's compress.channel_multiple)")
    g.add_argument("--data", type=Path, metavar="DATA", help="dataset folder for fine-tuning (train split)")
    g.add_argument("--eval-data", type=Path, metavar="DATA",
                   help="dataset folder for scores and parity (default: --data or --calib)")
    g.add_argument("--eval-split", default="val", help="split of the scores (default val)")
    g.add_argument("--eval-frames", type=int, default=40, help="frames scored (default 40)")
    g.add_argument("--no-simplify", action="store_true", help="keep the traced graph as is")
    g.add_argument("--latency-sizes", default="320x180,960x540", help="WxH list (default 320x180,960x540)")
    g.add_argument("--threads", type=int, default=1, help="latency threads (default 1)")
    g.add_argument("--repeats", type=int, default=3, help="latency runs per size (default 3)")
    g.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def _train_camera(text: str) -> Any:
    from edgeseg.cli.common import parse_floats
    from edgeseg.runtime.model_file import TrainCamera

    if text in ("auto", "none"):
        return None
    fx, fy, width, height = parse_floats(text, 4, "--train-camera")
    if not (fx > 0 and fy > 0 and width >= 1 and height >= 1):
        raise InputError(f"--train-camera: expected positive FX,FY,W,H, got {text!r}")
    return TrainCamera(fx, fy, int(width), int(height))


def _export_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``export_onnx`` keywords of ``--crf`` and ``--train-camera``."""
    return {"crf": args.crf, "train_camera": _train_camera(args.train_camera),
            "scale_stage": args.train_camera != "none"}


def _sizes(text: str) -> tuple[tuple[int, int], ...]:
    from edgeseg.cli.synth import parse_resolution

    return tuple(parse_resolution(part) for part in text.split(",") if part)


def _variants(args: argparse.Namespace) -> tuple[str, ...]:
    chosen = ["fp32"] + [v.strip() for text in args.variant for v in text.split(",") if v.strip()]
    implied = (("pruned", args.prune), ("structured", args.structured),
               ("hashed", args.hash_ratio), ("int8", args.quantize))
    chosen += [name for name, value in implied if value is not None]
    return tuple(dict.fromkeys(chosen))


def run(args: argparse.Namespace) -> int:
    """Single file or folder of variants, by the form of ``--out``."""
    if args.out.suffix.lower() == ".onnx":
        return run_single(args)
    if args.out.suffix and not args.out.is_dir():
        raise InputError(f"--out: expected a path ending in .onnx (one graph) or a folder name "
                         f"without a suffix (variants), got {args.out}")
    from edgeseg.export.variants import ExportOptions, export_folder

    options = ExportOptions(
        variants=_variants(args), prune=0.8 if args.prune is None else args.prune,
        prune_scope=args.prune_scope,
        structured=0.5 if args.structured is None else args.structured,
        hash_ratio=8.0 if args.hash_ratio is None else args.hash_ratio,
        hash_layers=tuple(x.strip() for x in args.hash_layers.split(",") if x.strip()),
        calib_dir=args.calib, calib_frames=args.calib_frames, finetune_steps=args.finetune_steps,
        finetune_lr=args.finetune_lr, distill=not args.no_distill,
        channel_multiple=args.channel_multiple, compress_overrides=tuple(args.set),
        data_dir=args.data, eval_dir=args.eval_data,
        eval_split=args.eval_split, eval_frames=args.eval_frames, opset=args.opset,
        simplify=not args.no_simplify, latency_sizes=_sizes(args.latency_sizes),
        threads=args.threads, repeats=args.repeats, progress=not args.no_progress,
        extra_export_options=_export_options(args),
        command="edgeseg " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    if not args.model.is_file():
        raise InputError(f"--model: expected an edgeseg checkpoint, got missing path {args.model}")
    # The folder is built beside --out and renamed: its parent must take files, checked before
    # the tracing and fine-tuning rather than after.
    prepare_out_dir(args.out.parent, overwrite=True, require_empty=False)
    manifest = export_folder(args.model, args.out, options, overwrite=args.overwrite)
    print(f"export: wrote {len(manifest['variants'])} graph(s) and manifest.json / manifest.md "
          f"to {args.out}")
    return 0


def run_single(args: argparse.Namespace) -> int:
    """Export one FP32 graph, check it against torch, report size and parity."""
    from edgeseg.export.onnx_graph import SUPPORTED_OPSETS, export_onnx
    from edgeseg.export.parity import load_net_frames
    from edgeseg.export.variants import _noise_frames
    from edgeseg.train.checkpoint import load_trained_net

    if args.out.is_dir():
        raise InputError(f"--out: expected an ONNX file path, got the folder {args.out}")
    if args.out.exists() and not args.overwrite:
        raise InputError(f"--out: expected a new file, got existing {args.out} (pass --overwrite to "
                         "replace it; nothing was changed)")
    if not SUPPORTED_OPSETS[0] <= args.opset <= SUPPORTED_OPSETS[1]:
        raise InputError(f"--opset: expected {SUPPORTED_OPSETS[0]}..{SUPPORTED_OPSETS[1]}, got {args.opset}")
    if not args.model.is_file():
        raise InputError(f"--model: expected an edgeseg checkpoint, got missing path {args.model}")
    prepare_out_dir(args.out.parent, overwrite=True, require_empty=False)  # before the tracing
    net, profile, _ = load_trained_net(args.model)
    data = args.eval_data or args.data or args.calib
    if data is not None:
        frames = load_net_frames(data, profile, split=args.eval_split, max_frames=2)
        what = f"{len(frames)} frame(s) of {data} split {args.eval_split!r}"
    else:
        frames = _noise_frames(net, profile, 1)
        what = "a seeded random input (pass --data DIR for real frames)"
    report = export_onnx(net, profile, args.out, opset=args.opset, verify=True, frames=frames,
                         simplify=not args.no_simplify, variant=f"fp32_crf_{args.crf}",
                         **_export_options(args))
    parity = report.parity
    print(f"export: wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, {report.nodes} nodes, "
          f"CRF: {args.crf}); ONNX Runtime vs torch on {what}: max |Δscores| "
          f"{parity.max_abs_diff:.2e} ({parity.max_rel_diff:.1e} of the score scale "
          f"{parity.score_scale:.3g}), argmax agreement {parity.argmax_agreement:.5f}")
    return 0
