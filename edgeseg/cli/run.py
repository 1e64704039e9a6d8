"""``edgeseg run``: replay a ROS bag through a model and record the results as a bag."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgeseg.cli import fleet
from edgeseg.cli.common import add_bag_reading_arguments, add_ground_profile_argument
from edgeseg.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``run``."""
    p = sub.add_parser(
        "run", help="segment a ROS 1/2 bag and record labels, overlay, cloud and objects",
        description="Read a ROS 1 .bag or ROS 2 .db3/.mcap bag (streamed), pair colour and depth "
                    "by approximate time (as message_filters.ApproximateTimeSynchronizer), "
                    "segment every pair and write a bag with <prefix>/labels (mono8), "
                    "<prefix>/overlay (rgb8), <prefix>/cloud (PointCloud2 xyz+rgb) and "
                    "<prefix>/objects (MarkerArray), stamped like the input. Ctrl-C or a "
                    "damaged input leave a complete bag of what was processed.")
    p.add_argument("--model", type=Path, default=None,
                   help="exported edgeseg ONNX model (default: the bundled edge model, CRF as a "
                        "stage)")
    p.add_argument("--bag", type=Path, default=None,
                   help="input bag: .bag, .db3, .mcap or a rosbag2 folder (or --bags)")
    p.add_argument("--out", type=Path, default=None,
                   help="output bag (.bag: ROS 1, else a ROS 2 folder; default: IN_edgeseg)")
    add_bag_reading_arguments(p, "metres per 16UC1 depth unit (default 0.001)")
    p.add_argument("--queue-size", type=int, default=10,
                   help="messages per topic waiting for a partner (default 10)")
    p.add_argument("--prefix", default="/edgeseg", help="output topic prefix (default /edgeseg)")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default=None,
                   help="ROS 2 output storage (default: like the input)")
    add_ground_profile_argument(p)
    p.add_argument("--threads", type=int, default=None, help="ONNX Runtime threads")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output bag")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    fleet.add_run_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Replay, print the summary; exit 130 after Ctrl-C (the output bag is complete)."""
    from edgeseg.cli.common import check_depth_image_arguments
    from edgeseg.config import load_profile
    from edgeseg.pretrained import default_model_path
    from edgeseg.robot.bag import default_output_path
    from edgeseg.robot.replay import OutputTopics, ReplayJob, replay_bag_with_model, summary_paths
    from edgeseg.robot.source import TopicSelection

    if args.model is None:
        args.model = default_model_path("runtime")
    if args.bags:  # many bags, on a cluster or one after another (edgeseg.cluster)
        return fleet.run_many_bags(args)
    if args.bag is None:
        raise InputError("--bag: expected a bag (or --bags GLOB|LIST for many), got neither")
    if args.cluster is not None or args.chunk_frames:
        raise InputError("--cluster/--chunk-frames: expected them with --bags, got --bag")
    model = args.model
    if not model.is_file():
        raise InputError(f"--model: expected an ONNX file, got {model} (no such file)")
    check_depth_image_arguments(args)
    out = args.out or default_output_path(args.bag)
    ground = load_profile(args.ground_profile).ground if args.ground_profile else None
    job = ReplayJob(bag=args.bag, out=out,
                    topics=TopicSelection(args.image_topic, args.cloud_topic, args.depth_topic,
                                          args.camera_info_topic),
                    slop_ms=args.slop_ms, queue_size=args.queue_size,
                    depth_scale_m=args.depth_scale, output_topics=OutputTopics.under(args.prefix),
                    storage=args.storage, overwrite=args.overwrite)
    summary = replay_bag_with_model(job, model, ground=ground, threads=args.threads,
                                    progress=not args.no_progress and sys.stderr.isatty())
    print(summary.markdown(), end="")
    print(f"run: {summary.frames_processed} frames at {summary.frames_per_s:.2f} frames/s, "
          f"{100 * summary.outside_share:.1f} % of the time outside the segmenter; wrote {out} "
          f"and {summary_paths(out)[0]}")
    if summary.interrupted:
        print(f"edgeseg run: interrupted; {out} holds the {summary.frames_processed} frames "
              "processed before Ctrl-C", file=sys.stderr)
        return 130
    return 0
