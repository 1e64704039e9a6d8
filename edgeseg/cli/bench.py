"""``edgeseg bench encode|crf|ablation|pcd|thesis-net|memory|fit-check|train-step``: the measuring
tools behind docs/results.md.

Each parses its arguments, calls one function of ``edgeseg.benchmarks`` and prints its table;
the reports (JSON, Markdown, PNG) land in ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgeseg.cli.common import add_profile_arguments, prepare_out_dir, profile_from_args
from edgeseg.config import write_resolved_profile
from edgeseg.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and its benchmarks."""
    p = sub.add_parser("bench", help="benchmarks: encoding, CRF, model ablation, overfit check",
                       description="Measure, side by side in one run, and write JSON/Markdown/PNG.")
    benches = p.add_subparsers(dest="bench", metavar="BENCHMARK", required=True)

    enc = benches.add_parser("encode", help="our depth encoding vs Open3D at 960x540 and 512x424")
    enc.add_argument("--out", type=Path, required=True, help="output folder")
    enc.add_argument("--repeats", type=int, default=20, help="timed repeats per entry")
    enc.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    add_profile_arguments(enc)
    enc.set_defaults(run=run_encode)

    crf = benches.add_parser("crf", help="our separable CRF vs pydensecrf on synthetic frames")
    crf.add_argument("--out", type=Path, required=True, help="output folder")
    crf.add_argument("--frames", type=int, default=8, help="synthetic frames")
    crf.add_argument("--width", type=int, default=960, help="frame width, pixels")
    crf.add_argument("--height", type=int, default=540, help="frame height, pixels")
    crf.add_argument("--repeats", type=int, default=5, help="timed repeats per frame")
    crf.add_argument("--seed", type=int, default=0, help="seed of the synthetic frames")
    crf.add_argument("--no-torch", action="store_true", help="skip timing the torch layer")
    crf.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    add_profile_arguments(crf)
    crf.set_defaults(run=run_crf)

    abl = benches.add_parser("ablation", help="several models on one split → one table and PNG")
    abl.add_argument("models", nargs="+", metavar="NAME=PATH", help="checkpoint or .onnx")
    abl.add_argument("--data", type=Path, required=True, help="dataset folder")
    abl.add_argument("--split", default="test", help="split (default test)")
    abl.add_argument("--out", type=Path, required=True, help="output folder")
    abl.add_argument("--max-frames", type=int, default=0, help="first N frames (0 = all)")
    abl.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    abl.set_defaults(run=run_ablation)

    pcd = benches.add_parser("pcd", help="binary_compressed PCD reading: compiled vs Python LZF "
                                          "vs Open3D")
    pcd.add_argument("files", nargs="+", type=Path, metavar="FILE.pcd",
                     help="PCD files (e.g. tests/data/mosd/test0.pcd)")
    pcd.add_argument("--repeats", type=int, default=5, help="timed repeats per reader")
    pcd.set_defaults(run=run_pcd)

    thesis = benches.add_parser("thesis-net", help="the thesis network (random weights) on each "
                                                   "engine and precision")
    thesis.add_argument("--out", type=Path, required=True, help="folder for ONNX files, reports")
    thesis.add_argument("--resolution", default="960x540", metavar="WxH", help="frame size")
    thesis.add_argument("--repeats", type=int, default=3, help="timed repeats per row")
    thesis.add_argument("--threads", type=int, default=2, help="inference threads")
    thesis.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    thesis.set_defaults(run=run_thesis_net)

    mem = benches.add_parser("memory", help="runtime RSS over frames of random sizes, ONNX "
                                            "Runtime's CPU arena on vs off, and fixed-size latency")
    mem.add_argument("--out", type=Path, required=True, help="output folder")
    mem.add_argument("--model", type=Path, help="ONNX file (default: the bundled runtime model)")
    mem.add_argument("--frames", type=int, default=300, help="random-size frames per setting")
    mem.add_argument("--seed", type=int, default=0, help="seed of the frame sizes and intrinsics")
    mem.add_argument("--threads", type=int, default=1, help="inference threads (default 1)")
    mem.add_argument("--crf-iters", type=int, default=0,
                     help="CRF stage iterations (default 0: the engine is what is measured)")
    mem.add_argument("--rounds", type=int, default=30, help="fixed-size latency rounds")
    mem.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    mem.set_defaults(run=run_memory)

    clu = benches.add_parser("cluster", help="bags serially vs on a local Ray cluster of 1, 2, "
                                             "… workers (frames/s, cost per task)")
    clu.add_argument("--bags", action="append", required=True, metavar="GLOB|LIST",
                     help="the bags (as for edgeseg run --bags)")
    clu.add_argument("--model", type=Path, required=True, help="exported edgeseg ONNX model")
    clu.add_argument("--out", type=Path, required=True, help="output folder")
    clu.add_argument("--workers", default="1,2", help="worker counts (default 1,2)")
    clu.add_argument("--chunk-frames", type=int, default=0, help="as for edgeseg run --bags")
    clu.add_argument("--ground-profile", default=None, metavar="PROFILE")
    for topic in ("--image-topic", "--cloud-topic", "--depth-topic", "--camera-info-topic"):
        clu.add_argument(topic, default=None, help="as for edgeseg run")
    clu.add_argument("--threads", type=int, default=1, help="engine threads per task (default 1)")
    clu.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    clu.set_defaults(run=run_cluster)

    fit = benches.add_parser("fit-check", help="can a profile's network fit a few frames")
    fit.add_argument("--data", type=Path, required=True, help="dataset folder")
    fit.add_argument("--split", default="train", help="split (default train)")
    fit.add_argument("--stage", default="rgb", choices=("rgb", "rgbh", "crf"))
    fit.add_argument("--frames", type=int, default=16, help="frames to fit")
    fit.add_argument("--steps", type=int, default=300, help="training steps")
    fit.add_argument("--batch", type=int, default=4, help="frames per step")
    add_profile_arguments(fit, default="edge")
    fit.set_defaults(run=run_fit_check)

    step = benches.add_parser("train-step", help="seconds per training step with each speed "
                                                  "lever on and off, interleaved")
    step.add_argument("--data", type=Path, required=True, help="dataset folder (its train split)")
    step.add_argument("--out", type=Path, required=True, help="output folder")
    step.add_argument("--stage", default="rgbh", choices=("rgb", "rgbh", "crf"))
    step.add_argument("--rounds", type=int, default=4, help="interleaved rounds")
    step.add_argument("--warmup", type=int, default=2, help="untimed steps per block")
    step.add_argument("--steps", type=int, default=4, help="timed steps per block")
    step.add_argument("--compile", action="store_true",
                      help="also time torch.compile (compiling takes minutes on a CPU)")
    step.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    step.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_profile_arguments(step, default="edge")
    step.set_defaults(run=run_train_step)


def run_encode(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.encoding import run_encoding_benchmark

    profile = profile_from_args(args)
    prepare_out_dir(args.out, args.overwrite)
    write_resolved_profile(profile, args.out)
    run_encoding_benchmark(profile, args.out, repeats=args.repeats)
    return 0


def run_crf(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.crf import run_crf_benchmark

    profile = profile_from_args(args)
    prepare_out_dir(args.out, args.overwrite)
    write_resolved_profile(profile, args.out)
    run_crf_benchmark(out_dir=args.out, config=profile.crf, frames=args.frames, width=args.width,
                      height=args.height, repeats=args.repeats, seed=args.seed,
                      with_torch=not args.no_torch)
    return 0


def run_ablation(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.ablation import parse_named_models
    from edgeseg.benchmarks.ablation import run_ablation as ablation

    models = parse_named_models(args.models)
    prepare_out_dir(args.out, args.overwrite)
    print(ablation(models, args.data, args.split, args.out, max_frames=args.max_frames))
    return 0


def run_fit_check(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.fit_check import fit_check

    fit_check(profile_from_args(args), args.data, split=args.split, stage=args.stage,
              frames=args.frames, steps=args.steps, batch=args.batch,
              on_point=lambda point: print(point.line(), flush=True))
    return 0


def run_train_step(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.train_step import bench_train_step, train_step_markdown

    profile = profile_from_args(args)
    prepare_out_dir(args.out, args.overwrite)
    write_resolved_profile(profile, args.out)
    report = bench_train_step(profile, args.data, args.out, stage=args.stage, rounds=args.rounds,
                              warmup=args.warmup, steps=args.steps, with_compile=args.compile,
                              progress=not args.no_progress)
    print(train_step_markdown(report))
    return 0


def run_memory(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.runtime_memory import memory_markdown, run_memory_benchmark
    from edgeseg.pretrained import default_model_path

    for name, value, low in (("--frames", args.frames, 50), ("--threads", args.threads, 1),
                             ("--rounds", args.rounds, 1), ("--crf-iters", args.crf_iters, 0)):
        if value < low:
            raise InputError(f"{name}: expected at least {low}, got {value}")
    model = args.model or default_model_path("runtime")
    if not Path(model).is_file():
        raise InputError(f"--model: expected an ONNX file, got missing path {model}")
    prepare_out_dir(args.out, args.overwrite)
    print(memory_markdown(run_memory_benchmark(model, args.out, count=args.frames, seed=args.seed,
                                               threads=args.threads, crf_iterations=args.crf_iters,
                                               rounds=args.rounds)), end="")
    return 0


def run_pcd(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.pcd import pcd_report_line

    for path in args.files:
        print(pcd_report_line(path, args.repeats))
    return 0


def run_thesis_net(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.thesis_net import run_benchmark, thesis_markdown
    from edgeseg.cli.synth import parse_resolution

    width, height = parse_resolution(args.resolution)
    for name, value in (("--repeats", args.repeats), ("--threads", args.threads)):
        if value < 1:
            raise InputError(f"{name}: expected at least 1, got {value}")
    prepare_out_dir(args.out, args.overwrite)
    print(thesis_markdown(run_benchmark(args.out, width=width, height=height,
                                        repeats=args.repeats, threads=args.threads)))
    return 0


def run_cluster(args: argparse.Namespace) -> int:
    from edgeseg.benchmarks.cluster_scaling import cluster_markdown, run_cluster_scaling
    from edgeseg.cluster.inputs import expand_inputs
    from edgeseg.cluster.tasks import RunSettings

    workers = [int(w) for w in args.workers.split(",") if w.strip()]
    if not workers or min(workers) < 1 or args.threads < 1:
        raise InputError(f"--workers/--threads: expected counts of at least 1, got "
                         f"{args.workers!r} and {args.threads}")
    if not args.model.is_file():
        raise InputError(f"--model: expected an ONNX file, got {args.model} (no such file)")
    bags = expand_inputs(args.bags, "--bags")
    prepare_out_dir(args.out, args.overwrite)
    settings = RunSettings(str(args.model.resolve()), args.ground_profile, args.threads,
                           args.image_topic, args.cloud_topic, args.depth_topic,
                           args.camera_info_topic)
    print(cluster_markdown(run_cluster_scaling(bags, args.out, settings, workers=workers,
                                               chunk_frames=args.chunk_frames)), end="")
    return 0
