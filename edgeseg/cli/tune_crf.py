"""``edgeseg tune-crf``: search the CRF stage's kernel widths on validation data (Optuna)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``tune-crf``."""
    p = sub.add_parser(
        "tune-crf", help="search the CRF's θα, θβ, θγ on a validation split (Optuna)",
        description="Bayesian optimisation (Optuna's TPE) of the CRF kernel widths θα, θβ, θγ "
                    "(and with --tune-weights scales of the trained kernel weights) of an ONNX "
                    "file exported with --crf stage, on a validation split: the network runs "
                    "once per frame, trials re-run only the CRF. The first trial is the file's "
                    "own values. Writes the best into a copy of the model (or the model itself "
                    "with --in-place), atomically, and every trial to tune_crf.json/.md/.png.")
    p.add_argument("--model", type=Path, required=True,
                   help="ONNX file exported with edgeseg export --crf stage")
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
    p.add_argument("--split", default="val",
                   help="split to tune on (default val; never the test split you report)")
    p.add_argument("--trials", type=int, default=30, help="trials, the start included (default 30)")
    p.add_argument("--out", type=Path, required=True,
                   help="folder for the reports and the tuned model copy (OUT/<model name>)")
    p.add_argument("--in-place", action="store_true",
                   help="write the best values into --model itself instead of a copy")
    p.add_argument("--checkpoint", type=Path, metavar="CKPT",
                   help="the checkpoint the model was exported from: also write OUT/<its name> "
                        "with the best values (its profile's crf section, scaled CRF weights)")
    p.add_argument("--objective", choices=("mIU", "trimap_mIU"), default="mIU",
                   help="what to maximise: whole-image mIU (default) or the trimap band's mIU")
    p.add_argument("--trimap-width", type=float, default=20.0,
                   help="trimap band width in px (default 20)")
    p.add_argument("--tune-weights", action="store_true",
                   help="also search scales (0.25-4x) of the trained spatial and bilateral weights")
    p.add_argument("--max-frames", type=int, default=0, help="tune on the first N frames (0 = all)")
    p.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    p.add_argument("--threads", type=int, default=None, help="ONNX Runtime intra-op threads")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Tune, write the model and reports, print the best trial."""
    from edgeseg.cli.common import prepare_out_dir
    from edgeseg.errors import InputError
    from edgeseg.export.crf_tuning import tune_crf

    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads: expected at least 1, got {args.threads}")
    if not args.model.is_file():
        raise InputError(f"--model: expected an ONNX file exported with --crf stage, got missing "
                         f"path {args.model}")
    prepare_out_dir(args.out, overwrite=True, require_empty=False)
    result = tune_crf(args.model, args.data, args.out, split=args.split, trials=args.trials,
                      objective=args.objective, tune_weights=args.tune_weights, seed=args.seed,
                      max_frames=args.max_frames, trimap_width_px=args.trimap_width,
                      threads=args.threads, model_out=args.model if args.in_place else None,
                      checkpoint=args.checkpoint)
    best, start = result.report["best"], result.report["start"]
    print(f"tune-crf: {len(result.trials)} trial(s) on {result.report['frames']} frame(s) of "
          f"{args.split!r}: start mIU {start['mIU']:.4f} (trimap {start['trimap_mIU']:.4f}), best "
          f"trial {best['trial']}: θα {best['theta_alpha_px']:.2f} px, θβ {best['theta_beta']:.2f}, "
          f"θγ {best['theta_gamma_px']:.2f} px → mIU {best['mIU']:.4f} (trimap "
          f"{best['trimap_mIU']:.4f}); wrote {result.model_out} and tune_crf.json/.md/.png to "
          f"{args.out}")
    return 0
