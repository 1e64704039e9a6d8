"""``edgeseg profile``: per-stage latency of the edge runtime against the thesis, or (with
``--accuracy``) mIU against latency over every variant of an export folder, or (with
``--stream``) sustained throughput of ``Segmenter.stream``.

(Named ``profiling`` so as not to shadow the standard library's ``profile``.)
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``profile``."""
    p = sub.add_parser(
        "profile", help="per-stage latency of the runtime (or --accuracy: mIU vs latency)",
        description="Time the edge runtime stage by stage on realistic synthetic frames (or "
                    "--data frames): p50/p90/p99, frames/s, RSS, CPU, versions, speed-up "
                    "against the thesis, with baselines measured in the same run; writes "
                    "profile.json/.md and stages.png. With --accuracy: every ONNX file of "
                    "--model (a file or an export folder) x CRF settings on the labelled --data "
                    "→ accuracy.json/.md and pareto.png.")
    p.add_argument("--model", type=Path, default=None,
                   help="ONNX file, or with --accuracy an export folder (default: the bundled "
                        "edge model, CRF as a stage)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--resolution", default="960x540", metavar="WxH",
                   help="synthetic frame size (default 960x540, the thesis's)")
    p.add_argument("--frames", type=int, default=100, help="timed frames (default 100)")
    p.add_argument("--warmup", type=int, default=10, help="untimed frames first (default 10)")
    p.add_argument("--crf-iters", default=None,
                   help="CRF stage iterations (default: the model's, as `edgeseg segment` runs "
                        "it); with --accuracy a list, e.g. 0,5,10 (default: 0 and the model's)")
    p.add_argument("--threads", type=int, default=2, help="engine threads (default 2)")
    p.add_argument("--engine", choices=("auto", "onnxruntime", "openvino"), default="auto")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                   help="OpenVINO inference precision (default auto: measured); bf16 only "
                        "where OpenVINO has bf16 kernels for this CPU")
    p.add_argument("--data", type=Path, default=None,
                   help="dataset folder: frames to time (optional) / labelled frames (--accuracy)")
    p.add_argument("--split", default="test", help="--accuracy: split of --data (default test)")
    p.add_argument("--max-frames", type=int, default=0, help="--accuracy: first N frames (0 = all)")
    p.add_argument("--zoom", type=float, default=1.0,
                   help="run the net at this multiple of its training scale (default 1.0)")
    p.add_argument("--accuracy", action="store_true", help="accuracy vs latency over variants")
    p.add_argument("--stream", action="store_true",
                   help="Segmenter.stream (stages of consecutive frames overlapped): sustained "
                        "frames/s, latency p50/p99, RSS; writes stream.json/.md/.png")
    p.add_argument("--queue-size", type=int, default=1,
                   help="--stream: frames per queue between the stage threads (default 1)")
    p.add_argument("--spin-wait", action="store_true",
                   help="--stream: let ONNX Runtime's idle threads busy-wait (its default for "
                        "single calls; off in a stream, where they take the other stages' cores)")
    p.add_argument("--no-baselines", action="store_true", help="skip the baseline timings")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="checkpoint of the model, for the torch eager baseline")
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into a folder that already holds files")
    p.set_defaults(run=run)


def _resolution(text: str) -> tuple[int, int]:
    from edgeseg.errors import InputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--resolution: expected WxH like 960x540, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise InputError(f"--resolution: expected 16..8192 pixels a side, got {text!r}")
    return w, h


def run(args: argparse.Namespace) -> int:
    """Profile and print the summary."""
    from edgeseg.benchmarks import runtime_accuracy as ra
    from edgeseg.benchmarks import runtime_profile as rp
    from edgeseg.cli.common import parse_floats, prepare_out_dir
    from edgeseg.errors import InputError
    from edgeseg.pretrained import default_model_path
    from edgeseg.runtime.config import RuntimeConfig

    model = args.model or default_model_path("runtime")
    # The engine options checked before --out is made (a bf16 request to ONNX Runtime, …).
    RuntimeConfig(engine=args.engine, precision=args.precision, threads=args.threads)
    # None: the model's own iterations (Segmenter.crf_iterations), what the runtime runs.
    iterations: list[int | None] = [None] if args.crf_iters is None else [
        int(v) for v in parse_floats(args.crf_iters, len(args.crf_iters.split(",")), "--crf-iters")]
    if args.accuracy:
        if args.data is None:
            raise InputError("--accuracy: expected --data DIR (a labelled dataset), got none")
        files = ra.model_files(model)
        prepare_out_dir(args.out, args.overwrite)
        settings = [0, None] if args.crf_iters is None else iterations
        report = ra.profile_accuracy(files, args.data, split=args.split, crf_iterations=settings,
                                     threads=args.threads, engine=args.engine,
                                     max_frames=args.max_frames, zoom=args.zoom, progress=print)
        ra.write_accuracy(args.out, report)
        print(ra.accuracy_markdown(report))
        print(f"profile: wrote {args.out}/accuracy.json, accuracy.md, pareto.png")
        return 0
    if len(iterations) != 1:
        raise InputError(f"--crf-iters: expected one number without --accuracy, got {args.crf_iters}")
    resolution = _resolution(args.resolution)
    if args.stream:
        if args.queue_size < 1:
            raise InputError(f"--queue-size: expected at least 1, got {args.queue_size}")
        prepare_out_dir(args.out, args.overwrite)
        report = rp.profile_stream(model, resolution=resolution, frames=args.frames,
                                   warmup=args.warmup, crf_iterations=iterations[0],
                                   threads=args.threads, engine=args.engine,
                                   precision=args.precision, data=args.data, zoom=args.zoom,
                                   queue_size=args.queue_size, spin_wait=args.spin_wait)
        rp.write_stream(args.out, report)
        print(rp.stream_markdown(report))
        print(f"profile: wrote {args.out}/stream.json, stream.md, stream.png")
        return 0
    prepare_out_dir(args.out, args.overwrite)
    report = rp.profile_runtime(model, resolution=resolution, frames=args.frames,
                                warmup=args.warmup, crf_iterations=iterations[0],
                                threads=args.threads, engine=args.engine, precision=args.precision,
                                data=args.data, with_baselines=not args.no_baselines, zoom=args.zoom,
                                checkpoint=args.checkpoint)
    rp.write_profile(args.out, report)
    print(rp.profile_markdown(report))
    print(f"profile: wrote {args.out}/profile.json, profile.md, stages.png")
    return 0
