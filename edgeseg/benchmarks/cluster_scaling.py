"""``edgeseg bench cluster``: the same bags recorded serially, by the job driver in this
process, and on a local Ray cluster of 1, 2, … workers, side by side in one run.

What it shows: the cluster's frames/s per worker count, and its cost per task against a
plain serial replay (the wall-time difference over the task count, with starting the cluster
apart), so the time for N machines can be projected from measured terms instead of guessed.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write_text
from edgeseg.cluster.executor import RayExecutor, SerialExecutor
from edgeseg.cluster.fleet_run import run_bags
from edgeseg.cluster.tasks import RunSettings
from edgeseg.reports.report import environment_info, markdown_table, write_json

CPU_FLAGS = ("avx2", "avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16", "avx512_vnni",
             "amx_tile")


def cpu_flags() -> list[str]:
    """The vector extensions of this CPU that matter for inference (Linux /proc/cpuinfo)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                present = set(line.split(":", 1)[1].split())
                return [flag for flag in CPU_FLAGS if flag in present]
    except OSError:
        pass
    return []


def _cpu_seconds() -> float:
    """CPU seconds (user + system) used so far by this process and every live descendant
    (a local Ray cluster's GCS, raylet and worker processes are descendants of its driver)."""
    import psutil

    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:  # gone meanwhile
            continue
    return total


def _serial_replay(bags: Sequence[Path], out: Path, settings: RunSettings) -> tuple[float, int]:
    """(wall s, frames) of the plain replay, bag after bag, one model for all (the work
    itself, without any job machinery: the baseline)."""
    from edgeseg.config import load_profile
    from edgeseg.robot.replay import OutputTopics, ReplayJob, replay_bag
    from edgeseg.robot.segment import onnx_segmenter
    from edgeseg.robot.source import TopicSelection

    ground = load_profile(settings.ground_profile).ground if settings.ground_profile else None
    segment = onnx_segmenter(settings.model, ground=ground, threads=settings.threads)
    topics = TopicSelection(settings.image_topic, settings.cloud_topic, settings.depth_topic,
                            settings.camera_info_topic)
    out.mkdir(parents=True)
    frames = 0
    t0 = time.perf_counter()
    for i, bag in enumerate(bags):
        segment.reset_sequence()
        job = ReplayJob(bag=bag, out=out / f"{i:04d}{'.bag' if bag.suffix == '.bag' else ''}",
                        topics=topics, slop_ms=settings.slop_ms, queue_size=settings.queue_size,
                        depth_scale_m=settings.depth_scale_m,
                        output_topics=OutputTopics.under(settings.prefix), storage=settings.storage)
        frames += replay_bag(job, segment, progress=False).frames_processed
    return time.perf_counter() - t0, frames


def run_cluster_scaling(bags: Sequence[Path], out_dir: Path, settings: RunSettings, *,
                        workers: Sequence[int] = (1, 2), chunk_frames: int = 0,
                        keep_outputs: bool = False) -> dict[str, Any]:
    """Record ``bags`` serially, with the serial job driver, and on local clusters of each
    worker count; writes ``cluster_scaling.json/.md`` into ``out_dir`` and returns the report.
    The outputs of each run are deleted after it unless ``keep_outputs``."""
    from edgeseg.cluster.connect import ray_session

    load_before = os.getloadavg()
    rows: list[dict[str, Any]] = []
    runs = out_dir / "runs"
    shutil.rmtree(runs, ignore_errors=True)

    def finish(path: Path) -> None:
        if not keep_outputs:
            shutil.rmtree(path, ignore_errors=True)

    cpu0 = _cpu_seconds()
    wall, frames = _serial_replay(bags, runs / "serial", settings)
    serial_cpu = _cpu_seconds() - cpu0
    finish(runs / "serial")
    serial_s = wall
    rows.append({"run": "serial replay", "slots": 1, "tasks": len(bags), "frames": frames,
                 "wall_s": wall, "cpu_s": serial_cpu, "start_s": 0.0, "load_s": 0.0})
    cpu0 = _cpu_seconds()
    job = run_bags(bags, runs / "driver", settings, SerialExecutor(), chunk_frames=chunk_frames,
                   progress=False)
    rows.append({"run": "job driver, in process", "slots": 1, "tasks": job.tasks,
                 "frames": job.frames, "wall_s": job.wall_s, "cpu_s": _cpu_seconds() - cpu0,
                 "start_s": 0.0, "load_s": sum(w.load_s for w in job.workers.values())})
    finish(runs / "driver")
    for count in workers:
        t0 = time.perf_counter()
        with ray_session("local", workers=count) as (ray, owned):
            start_s = time.perf_counter() - t0
            cpu0 = _cpu_seconds()
            job = run_bags(bags, runs / f"ray{count}", settings,
                           RayExecutor(ray, owns_session=owned), chunk_frames=chunk_frames,
                           progress=False, connect_s=start_s)
            cpu_s = _cpu_seconds() - cpu0
        finish(runs / f"ray{count}")
        rows.append({"run": f"Ray local, {count} worker(s)", "slots": job.slots,
                     "tasks": job.tasks, "frames": job.frames, "wall_s": job.wall_s,
                     "cpu_s": cpu_s, "start_s": start_s,
                     "load_s": sum(w.load_s for w in job.workers.values())})
    for row in rows:
        row["frames_per_s"] = row["frames"] / row["wall_s"] if row["wall_s"] > 0 else 0.0
        row["speedup"] = serial_s / row["wall_s"] if row["wall_s"] > 0 else 0.0
        # What the row's machinery costs per task over the plain replay: wall seconds on the
        # same slots (k slots: k x wall - serial, the slot-seconds lost), and CPU seconds of
        # every process involved (driver, Ray's daemons, workers), which a loaded machine
        # does not distort.
        row["overhead_per_task_s"] = (row["slots"] * row["wall_s"] - serial_s) / row["tasks"] \
            if row["tasks"] else 0.0
        row["cpu_overhead_per_task_s"] = (row["cpu_s"] - serial_cpu) / row["tasks"] \
            if row["tasks"] else 0.0
        row["frames_per_cpu_s"] = row["frames"] / row["cpu_s"] if row["cpu_s"] > 0 else 0.0
    report = {"schema": "edgeseg-bench-cluster/1", "bags": [str(b) for b in bags],
              "model": settings.model, "threads_per_task": settings.threads,
              "chunk_frames": chunk_frames, "cpu_flags": cpu_flags(),
              "load_average_before": list(load_before),
              "load_average_after": list(os.getloadavg()), "rows": rows,
              "environment": environment_info()}
    write_json(out_dir / "cluster_scaling.json", report)
    atomic_write_text(out_dir / "cluster_scaling.md", cluster_markdown(report))
    return report


def cluster_markdown(report: dict[str, Any]) -> str:
    """The scaling table with the conditions it was measured under."""
    rows = [[r["run"], r["slots"], r["tasks"], r["frames"], r["wall_s"], r["frames_per_s"],
             r["speedup"], r["overhead_per_task_s"], r["cpu_s"], r["frames_per_cpu_s"],
             r["cpu_overhead_per_task_s"], r["start_s"], r["load_s"]]
            for r in report["rows"]]
    table = markdown_table(["run", "slots", "tasks", "frames", "wall s", "frames/s",
                            "speed-up", "wall overhead s/task", "CPU s", "frames/CPU s",
                            "CPU overhead s/task", "cluster start s", "model load s"], rows)
    return (f"# edgeseg bench cluster\n\n{len(report['bags'])} bag(s), model "
            f"`{Path(report['model']).name}`, {report['threads_per_task']} thread(s) per task, "
            f"CPU flags {', '.join(report['cpu_flags'])}, load average "
            f"{report['load_average_before'][0]:.2f} before / "
            f"{report['load_average_after'][0]:.2f} after.\n\n{table}\n")
