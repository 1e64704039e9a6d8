"""The many-recordings options of ``edgeseg run`` (``--bags``), ``edgeseg eval`` (several
``--data``) and ``edgeseg select`` (several inputs), with ``--cluster``: argument parsing
only; the work is ``edgeseg.cluster``."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from edgeseg.errors import InputError


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """``--cluster``, ``--workers``, ``--cpus-per-task``, ``--retries``, ``--chunk-frames``."""
    from edgeseg.cluster.connect import CLUSTER_HELP

    g = p.add_argument_group("many inputs, on a Ray cluster (docs/cluster.md; the [cluster] extra)")
    g.add_argument("--cluster", default=None, metavar="auto|local|ray://HOST:PORT",
                   help=f"run the inputs as Ray tasks: {CLUSTER_HELP} (default: one after "
                        "another in this process)")
    g.add_argument("--workers", type=int, default=None,
                   help="--cluster local: tasks at once (its CPUs; default: every core)")
    g.add_argument("--cpus-per-task", type=float, default=1.0,
                   help="CPUs Ray reserves per task (default 1; ONNX Runtime threads default to it)")
    g.add_argument("--retries", type=int, default=3,
                   help="re-runs of a task whose worker process died (default 3)")
    g.add_argument("--chunk-frames", type=int, default=0, metavar="N",
                   help="cut inputs longer than N frames into parts of N frames (default 0: "
                        "one task per input)")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``edgeseg run --bags GLOB|LIST`` and the cluster options."""
    p.add_argument("--bags", action="append", default=None, metavar="GLOB|LIST",
                   help="many bags: a glob, comma-separated paths, or @FILE (one a line); "
                        "repeatable; --out is then a folder with one output bag per input, "
                        "manifest.json and job_summary.json/.md (an interrupted job resumes)")
    add_cluster_options(p)


@contextlib.contextmanager
def executor_for(args: argparse.Namespace) -> Iterator[tuple[Any, float]]:
    """(executor, seconds to start or join the cluster) for ``--cluster`` (serial without)."""
    from edgeseg.cluster.executor import RayExecutor, SerialExecutor

    if args.retries < 0 or args.cpus_per_task <= 0:
        raise InputError(f"--retries/--cpus-per-task: expected >= 0 and > 0, got {args.retries} "
                         f"and {args.cpus_per_task}")
    if args.cluster is None:
        if args.workers is not None:
            raise InputError("--workers: expected it with --cluster local, got no --cluster")
        yield SerialExecutor(), 0.0
        return
    from edgeseg.cluster.connect import ray_session

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: expected at least 1, got {args.workers}")
    t0 = time.perf_counter()
    with ray_session(args.cluster, workers=args.workers) as (ray, owned):
        yield RayExecutor(ray, cpus_per_task=args.cpus_per_task, retries=args.retries,
                          owns_session=owned), \
            time.perf_counter() - t0


def task_threads(args: argparse.Namespace) -> int | None:
    """ONNX Runtime threads per task: ``--threads``, else on a cluster the task's CPUs (so two
    tasks on two cores do not fight over four threads), else the engine's default."""
    if args.threads is not None or args.cluster is None:
        return args.threads
    return max(1, int(args.cpus_per_task))


def run_many_bags(args: argparse.Namespace) -> int:
    """``edgeseg run --bags``: every bag into the folder ``--out``; exit 130 after Ctrl-C,
    2 when a bag failed (the others are done), else 0."""
    from edgeseg.cluster.fleet_run import SUMMARY_MD, run_bags
    from edgeseg.cluster.inputs import expand_inputs
    from edgeseg.cluster.tasks import RunSettings

    if getattr(args, "bag", None) is not None:
        raise InputError("--bags: expected either --bag or --bags, got both")
    if args.out is None:
        raise InputError("--out: expected an output folder with --bags, got none")
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"--out: expected a folder with --bags, got the file {args.out}")
    model = getattr(args, "model", None)
    if model is None or not Path(model).is_file():
        raise InputError(f"--model: expected an ONNX file, got {model} (no such file)")
    bags = expand_inputs(args.bags, "--bags")
    settings = RunSettings(str(Path(model).resolve()), args.ground_profile, task_threads(args),
                           args.image_topic, args.cloud_topic, args.depth_topic,
                           args.camera_info_topic, args.slop_ms, args.queue_size,
                           args.depth_scale, args.prefix, args.storage)
    with executor_for(args) as (executor, connect_s):
        summary = run_bags(bags, args.out.resolve(), settings, executor,
                           chunk_frames=args.chunk_frames, overwrite=args.overwrite,
                           progress=not args.no_progress and sys.stderr.isatty(),
                           connect_s=connect_s)
    print(summary.markdown(), end="")
    print(f"run: {summary.done} bag(s) done, {summary.skipped} done before, "
          f"{len(summary.failed)} failed; {summary.frames} frames at {summary.frames_per_s:.2f} "
          f"frames/s; wrote {args.out / 'manifest.json'} and {args.out / SUMMARY_MD}")
    if summary.interrupted:
        print(f"edgeseg run: interrupted; {args.out / 'manifest.json'} lists the finished bags: "
              "run the same command again to finish the rest", file=sys.stderr)
        return 130
    if summary.failed:
        print(f"edgeseg run: error: {len(summary.failed)} bag(s) failed (listed above); the "
              "others are done", file=sys.stderr)
        return 2
    return 0


def exit_for_failures(command: str, failed: dict[str, str], summary: str) -> int:
    """0 when nothing ``failed``; else each failure (where → error) and ``summary`` on
    stderr, and 2."""
    if not failed:
        return 0
    for where, error in failed.items():
        print(f"{command}: failed: {where}: {error}", file=sys.stderr)
    print(f"edgeseg {command}: error: {summary}", file=sys.stderr)
    return 2


def is_many(specs: list[str], args: argparse.Namespace) -> bool:
    """Whether ``eval --data`` (or ``select``'s inputs) names more than one plain folder (or
    asks for a cluster, or for parts)."""
    import glob

    return (len(specs) > 1 or args.cluster is not None or args.chunk_frames > 0
            or any(glob.has_magic(s) or "," in s or s.startswith("@") for s in specs))


def evaluate_many_datasets(args: argparse.Namespace, widths: tuple[float, ...],
                           fallback: tuple[float, float, float, float] | None) -> int:
    """``edgeseg eval`` with many ``--data``: one merged report in ``--out``."""
    from edgeseg.cluster.fleet_eval import evaluate_many
    from edgeseg.cluster.inputs import expand_inputs
    from edgeseg.cluster.tasks import EvalSettings

    datasets = expand_inputs(args.data, "--data")
    settings = EvalSettings(str(Path(args.model).resolve()), args.split, args.device,
                            task_threads(args), args.no_crf, widths, args.trimap_width,
                            args.overlays, fallback)
    with executor_for(args) as (executor, connect_s):
        done = evaluate_many(datasets, args.out, settings, executor,
                             chunk_frames=args.chunk_frames, max_frames=args.max_frames,
                             progress=not args.no_progress, connect_s=connect_s)
    report, job = done.report, done.report["job"]
    fmt = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"eval: {report['frames']} frame(s) of {len(datasets)} dataset(s) in "
          f"{job['wall_s']:.1f} s on {job['executor']} ({job['slots']} at once, {job['parts']} "
          f"part(s)): PA {fmt(report['PA'])}, mIU {fmt(report['mIU'])}, trimap "
          f"{args.trimap_width:g}px mIU {fmt(report['trimap_mIU'])}; wrote metrics.json to "
          f"{args.out}")
    return exit_for_failures("eval", done.failed, f"{len(done.failed)} part(s) failed; the "
                             "report scores the others")


BAG_OPTIONS = ("every", "image_topic", "cloud_topic", "depth_topic", "camera_info_topic")


def add_select_options(p: argparse.ArgumentParser) -> None:
    """``edgeseg select``'s options for bag inputs (as ``edgeseg extract``) and the cluster
    options."""
    from edgeseg.cli.common import add_bag_reading_arguments

    g = p.add_argument_group("bag inputs (read as edgeseg extract reads them)")
    g.add_argument("--every", type=int, default=None, metavar="N",
                   help="score every Nth synchronised frame of a bag (default 1)")
    add_bag_reading_arguments(g, "metres per raw depth unit of a bag's depth images and of "
                                 "the extracted frames (default 0.001)")
    add_cluster_options(p)


def select_is_many(args: argparse.Namespace) -> bool:
    """Whether ``select`` takes the many-input path: several inputs, a bag, a cluster, parts,
    ``--workers`` or a bag option (the one-folder path is ``select_frames``, as before)."""
    from edgeseg.cluster.fleet_select import is_dataset

    return is_many(args.inputs, args) or args.workers is not None or not is_dataset(
        Path(args.inputs[0])) or any(getattr(args, o) is not None for o in BAG_OPTIONS)


def select_many_inputs(args: argparse.Namespace, model: Path, min_distance: float) -> int:
    """``edgeseg select`` over many dataset folders and bags: one picked dataset in ``--out``;
    exit 2 when an input failed (the pick is over the others)."""
    from edgeseg.cli.common import check_depth_image_arguments, prepare_out_dir
    from edgeseg.cluster.fleet_select import clear_staging, is_dataset, select_many
    from edgeseg.cluster.inputs import expand_inputs
    from edgeseg.cluster.tasks import SelectSettings

    inputs = expand_inputs(args.inputs, "INPUT")
    if all(is_dataset(p) for p in inputs):
        given = [f"--{o.replace('_', '-')}" for o in BAG_OPTIONS if getattr(args, o) is not None]
        if given:
            raise InputError(f"{given[0]}: expected a bag among the inputs, got only dataset "
                             "folders")
    if args.every is not None and args.every < 1:
        raise InputError(f"--every: expected at least 1, got {args.every}")
    check_depth_image_arguments(args)
    if args.out.resolve() in inputs:
        raise InputError(f"--out: expected a folder apart from the inputs, got {args.out}")
    clear_staging(args.out)
    prepare_out_dir(args.out, args.overwrite)
    settings = SelectSettings(str(Path(model).resolve()), task_threads(args), args.ground_profile,
                              args.split, args.every or 1, args.image_topic, args.cloud_topic,
                              args.depth_topic, args.camera_info_topic, args.slop_ms,
                              args.depth_scale)
    with executor_for(args) as (executor, connect_s):
        done = select_many(inputs, args.out, settings, executor, count=args.count,
                           min_distance=min_distance, chunk_frames=args.chunk_frames,
                           progress=not args.no_progress and sys.stderr.isatty(),
                           connect_s=connect_s)
    job = done.report["job"]
    print(f"select: picked {len(done.picked)} of {done.scored} frames of {len(inputs)} input(s) "
          f"in {done.seconds:.1f} s on {job['executor']} ({job['slots']} at once, "
          f"{job['parts']} part(s)): {', '.join(done.picked)}; wrote {args.out} (select.md "
          "ranks every frame)")
    return exit_for_failures("select", done.failed, f"{len(done.failed)} input(s) failed; the "
                             "pick is over the others")
