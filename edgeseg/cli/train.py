"""``edgeseg train``: the three-stage training of thesis § 4.5 (see docs/training.md).

Under ``torchrun --nproc_per_node=N -m edgeseg train …`` it trains with DistributedDataParallel
(gloo on CPU, NCCL on GPU); the global batch stays ``batch_size x accumulate_steps``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.cli.common import add_profile_arguments, profile_from_args
from edgeseg.errors import InputError

STAGE_CHOICES = ("rgb", "rgbh", "crf", "all")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``train``."""
    p = sub.add_parser(
        "train", help="train the FCN (+ CRF) in the thesis's stages",
        description="Train on a dataset folder (edgeseg synth writes one): --stage all runs the "
                    "profile's train.stages (thesis § 4.5: RGB only → RGB-H → + CRF). Writes "
                    "checkpoints, CSV logs and learning curves under --out; Ctrl-C or SIGTERM "
                    "writes a checkpoint first, and --resume RUN continues exactly.")
    add_profile_arguments(p)
    p.add_argument("--data", nargs="+", metavar="DIR", help="dataset folder (dataset.yaml + "
                   "rgb/depth/label), then NAME=DIR for each of the profile's "
                   "data.resampled_sources (high-resolution folders resampled by the runtime's "
                   "scale stage into part of every batch)")
    p.add_argument("--out", type=Path, help="run folder to create (new or empty)")
    p.add_argument("--stage", choices=STAGE_CHOICES, default="all",
                   help="one stage, or all of train.stages (default: all)")
    p.add_argument("--resume", type=Path, metavar="RUN",
                   help="continue the run in this folder (its profile, data and stages)")
    p.add_argument("--init", type=Path, metavar="FILE",
                   help="initial weights of the first stage: an edgeseg checkpoint, a state dict "
                        "of that network or the stage before it, or torchvision VGG16 weights")
    p.add_argument("--class-map", metavar="MAP",
                   help="--init is a model trained on other classes: copy its classifier rows "
                        "through this class map YAML (source_classes + map: {ours: theirs}), or "
                        "'voc' for the bundled PASCAL VOC map (thesis § 4.4.1, full weight "
                        "transfer)")
    p.add_argument("--split", metavar="NAME",
                   help="the training split (default: the profile's train.train_split); 'all' "
                        "trains on every frame of a folder without splits, without validation")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="training device (default: CUDA if available)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def parse_data_arguments(values: list[str]) -> tuple[Path, tuple[tuple[str, Path], ...]]:
    """``--data MAIN [NAME=DIR ...]`` → (MAIN, ((NAME, DIR), ...))."""
    main, *rest = values
    if "=" in main:
        raise InputError(f"--data: expected the main dataset folder first, got {main!r} (then "
                         "NAME=DIR for each resampled source)")
    pairs: dict[str, Path] = {}
    for item in rest:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise InputError(f"--data: expected NAME=DIR after the main folder, got {item!r}")
        if name in pairs:
            raise InputError(f"--data: expected each source name once, got {name!r} twice")
        pairs[name] = Path(folder)
    return Path(main), tuple(pairs.items())


def run(args: argparse.Namespace) -> int:
    """Check the inputs, train, print where the model is."""
    from edgeseg.cli.common import prepare_out_dir
    from edgeseg.train.devices import check_torch_device
    from edgeseg.train.loop import RunSpec, read_run_spec, train_run

    check_torch_device(args.device)
    if args.resume is not None:
        extra = [flag for flag, value in (("--out", args.out), ("--init", args.init),
                                          ("--class-map", args.class_map),
                                          ("--data", args.data), ("--split", args.split))
                 if value is not None]
        extra += ["--set"] if args.overrides else []
        if extra:
            raise InputError(f"--resume: expected no {', '.join(extra)} (a resumed run keeps its "
                             "profile, data and stages), got them")
        spec = read_run_spec(args.resume, device=args.device, progress=not args.no_progress)
        prepare_out_dir(args.resume, overwrite=True, require_empty=False)  # writable?
    else:
        if args.data is None or args.out is None:
            raise InputError("expected --data DIR and --out RUN (or --resume RUN), got "
                             f"{'neither' if args.data is None and args.out is None else 'one'}")
        if args.out.exists() and not args.out.is_dir():
            raise InputError(f"--out: expected a run folder to create, got the file {args.out}")
        if args.out.is_dir() and any(args.out.iterdir()):
            raise InputError(f"--out: expected a new or empty folder, got {args.out} holding files "
                             f"(continue it with --resume {args.out})")
        if args.class_map is not None and args.init is None:
            raise InputError("--class-map: expected --init FILE (the model to transfer from), "
                             "got no --init")
        if args.split is not None:
            # After the user's --set, so --split wins; 'all' leaves no frame to validate on.
            args.overrides = [*args.overrides, f"train.train_split={args.split}"] + (
                ["train.validate_every=0"] if args.split == "all" else [])
        profile = profile_from_args(args)
        created = not args.out.exists()
        prepare_out_dir(args.out, overwrite=False, require_empty=False)  # emptiness: above
        if created:  # writable: checked; the run makes it once its inputs pass the preflight
            args.out.rmdir()
        stages = profile.train.stages if args.stage == "all" else (args.stage,)
        main, resampled = parse_data_arguments(args.data)
        spec = RunSpec(profile=profile, data_dir=main, out_dir=args.out, stages=tuple(stages),
                       init_path=args.init, class_map=args.class_map, device=args.device,
                       progress=not args.no_progress, resampled_dirs=resampled)
    model_path = train_run(spec)
    print(f"train: done; model {model_path} (evaluate with: edgeseg eval --model {model_path} "
          f"--data DIR --split test --out DIR)")
    return 0
