"""The driver of ``edgeseg run --bags``: bags (or parts of long bags) as tasks, a manifest of
what is done, a summary of the job.

A bag whose index counts more than ``chunk_frames`` colour (or cloud) messages is cut into
parts of ``chunk_frames`` synchronised frames: a part task reads the bag from its start, only
tracks the ground plane over the frames before its part (``ReplayJob.first_frame``), records
its part and stops; a merge task concatenates the parts, in order, into the bag's output.
So a bag's output is the same, message for message, however it was cut. The price is the
re-reading of the frames before each part (``read_s`` of the bag's summary), which is why
bags are cut only when they are long.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgeseg.cluster.executor import Finished
from edgeseg.cluster.inputs import output_names
from edgeseg.cluster.manifest import Manifest
from edgeseg.cluster.tasks import BagPart, RunSettings, TaskReport, merge_bag_parts, run_bag_part
from edgeseg.errors import EdgesegError, InputError

SUMMARY_JSON, SUMMARY_MD = "job_summary.json", "job_summary.md"
SCHEMA = "edgeseg-cluster-job/1"


@dataclass
class WorkerStats:
    """One worker process: tasks run, frames recorded, busy seconds (its tasks' wall time,
    model loading included: ``load_s``), CPU seconds of those tasks."""

    tasks: int = 0
    frames: int = 0
    busy_s: float = 0.0
    load_s: float = 0.0
    cpu_s: float = 0.0

    def add(self, report: TaskReport, frames: int) -> None:
        """Count one finished task of this worker that recorded (or scored) ``frames``."""
        self.tasks += 1
        self.frames += frames
        self.busy_s += report.task_s
        self.load_s += report.load_s
        self.cpu_s += report.cpu_s

    @property
    def frames_per_s(self) -> float:
        """Frames per busy second."""
        return self.frames / self.busy_s if self.busy_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return {"tasks": self.tasks, "frames": self.frames, "busy_s": round(self.busy_s, 3),
                "load_s": round(self.load_s, 3), "cpu_s": round(self.cpu_s, 3),
                "frames_per_s": round(self.frames_per_s, 3)}


@dataclass
class JobSummary:
    """What one run of a job did. ``frames``/``wall_s``: this run only (bags finished by an
    earlier run are ``skipped``); ``connect_s``: starting or joining the cluster, not in
    ``wall_s``."""

    out_dir: str
    executor: str
    slots: int
    bags: int = 0
    done: int = 0
    skipped: int = 0
    tasks: int = 0
    frames: int = 0
    wall_s: float = 0.0
    connect_s: float = 0.0
    interrupted: bool = False
    failed: dict[str, str] = field(default_factory=dict)
    workers: dict[str, WorkerStats] = field(default_factory=dict)

    @property
    def frames_per_s(self) -> float:
        """Frames recorded per wall-clock second of this run."""
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    def add_task(self, report: TaskReport, frames: int) -> None:
        """Count a finished task, which recorded ``frames`` frames, for its worker."""
        self.workers.setdefault(report.worker, WorkerStats()).add(report, frames)
        self.tasks += 1
        self.frames += frames

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON): the fields, frames/s, per-worker rows, environment."""
        from edgeseg.reports.report import environment_info

        return {"schema": SCHEMA, "out_dir": self.out_dir, "executor": self.executor,
                "slots": self.slots, "bags": self.bags, "done": self.done,
                "skipped": self.skipped, "failed": self.failed, "tasks": self.tasks,
                "frames": self.frames, "wall_s": round(self.wall_s, 3),
                "connect_s": round(self.connect_s, 3),
                "frames_per_s": round(self.frames_per_s, 3), "interrupted": self.interrupted,
                "workers": {w: s.to_dict() for w, s in sorted(self.workers.items())},
                "environment": environment_info()}

    def markdown(self) -> str:
        """Counts, the per-worker table and the failures."""
        lines = [f"# edgeseg run --bags: {self.out_dir}", "",
                 f"- {self.executor}, {self.slots} task(s) at once; {self.bags} bag(s): "
                 f"{self.done} done now, {self.skipped} done before (skipped), "
                 f"{len(self.failed)} failed" + ("; interrupted (Ctrl-C)" if self.interrupted
                                                 else ""),
                 f"- {self.frames} frames in {self.wall_s:.2f} s: {self.frames_per_s:.2f} "
                 f"frames/s over {self.tasks} task(s) (cluster start/connect {self.connect_s:.2f} s"
                 " not included)", "",
                 "| worker | tasks | frames | busy s | model load s | frames/s |",
                 "|---|---:|---:|---:|---:|---:|"]
        for name, s in sorted(self.workers.items()):
            lines.append(f"| {name} | {s.tasks} | {s.frames} | {s.busy_s:.2f} | {s.load_s:.2f} | "
                         f"{s.frames_per_s:.2f} |")
        if self.failed:
            lines += ["", "Failed (the other bags finished; rerun the job to retry these):", ""]
            lines += [f"- `{bag}`: {error}" for bag, error in self.failed.items()]
        return "\n".join(lines) + "\n"


def plan_parts(bag: Path, settings: RunSettings, chunk_frames: int) -> list[tuple[int, int | None]]:
    """The parts of ``bag``: [(first frame, stop frame or None)]; one part unless its index
    counts more than ``chunk_frames`` (> 0) colour (or cloud) messages."""
    if chunk_frames <= 0:
        return [(0, None)]
    from edgeseg.robot.bag import BagReader
    from edgeseg.robot.source import TopicSelection, resolve_topics

    with BagReader(bag) as reader:
        topics = resolve_topics(reader.topics, TopicSelection(
            settings.image_topic, settings.cloud_topic, settings.depth_topic,
            settings.camera_info_topic))
        count = reader.message_counts().get(topics.image or topics.geometry, 0)
    parts = max(1, math.ceil(count / chunk_frames))
    return [(i * chunk_frames, (i + 1) * chunk_frames if i < parts - 1 else None)
            for i in range(parts)]


def part_path(out_dir: Path, output: Path, index: int) -> Path:
    """Where part ``index`` of the bag recorded into ``output`` goes (same dialect)."""
    suffix = ".bag" if output.suffix == ".bag" else ""
    return out_dir / ".parts" / output.name / f"part-{index:05d}{suffix}"


def run_bags(bags: Sequence[Path], out_dir: Path, settings: RunSettings, executor: Any, *,
             chunk_frames: int = 0, overwrite: bool = False, progress: bool = True,
             connect_s: float = 0.0) -> JobSummary:
    """Record every bag of ``bags`` into ``out_dir`` on ``executor`` (a ``RayExecutor`` or
    ``SerialExecutor``); returns the job's summary, also written as ``job_summary.json/.md``.

    Bags the manifest lists as done are skipped; a failed bag is reported and the others go
    on; Ctrl-C cancels the running tasks (their outputs stay unfinished in the manifest) and
    returns with ``interrupted`` set. overwrite: forget the manifest and redo every bag.
    """
    from edgeseg.robot.bag import default_output_path

    if chunk_frames < 0:
        raise InputError(f"--chunk-frames: expected 0 (whole bags) or more, got {chunk_frames}")
    out_dir.mkdir(parents=True, exist_ok=True)
    names = output_names(list(bags), lambda b: default_output_path(b).name)
    manifest = Manifest(out_dir, {**settings.to_dict(), "chunk_frames": chunk_frames},
                        fresh=overwrite)
    known = set(manifest.data["bags"])
    foreign = [out_dir / names[b] for b in bags
               if str(b) not in known and (out_dir / names[b]).exists()]
    if foreign and not overwrite:
        raise InputError(f"--out: expected no outputs that this job did not write, got "
                         f"{', '.join(str(p) for p in foreign[:3])}"
                         f"{' …' if len(foreign) > 3 else ''} (pass --overwrite to replace them)")
    summary = JobSummary(str(out_dir), executor.name, executor.workers, bags=len(bags),
                         connect_s=connect_s)
    driver = _Driver(out_dir, settings, executor, manifest, summary)
    started = time.perf_counter()
    try:
        for bag in bags:
            driver.start(bag, out_dir / names[bag], chunk_frames)
        manifest.save()
        driver.follow(progress)
    except KeyboardInterrupt:
        # What finished is on disk before the cancel, whatever the cancel does to this process.
        summary.interrupted = True
        manifest.save()
        executor.cancel_all()
    finally:
        summary.wall_s = time.perf_counter() - started
        manifest.save()
        _write_job_summary(out_dir, summary)
    return summary


class _Driver:
    """The bookkeeping of ``run_bags``: task id → (bag, kind, part index), parts per bag."""

    def __init__(self, out_dir: Path, settings: RunSettings, executor: Any, manifest: Manifest,
                 summary: JobSummary) -> None:
        self.out_dir = out_dir
        self.settings = settings
        self.executor = executor
        self.manifest = manifest
        self.summary = summary
        self.jobs: dict[int, tuple[Path, str, int]] = {}
        self.outputs: dict[Path, list[Path]] = {}

    def start(self, bag: Path, output: Path, chunk_frames: int) -> None:
        """Submit what ``bag`` still needs: nothing (done), its parts, or the merge."""
        entry = self.manifest.bag(bag, output)
        if self.manifest.is_done(bag):
            self.summary.skipped += 1
            return
        entry.update(status="pending", error=None)
        try:
            plan = plan_parts(bag, self.settings, chunk_frames)
        except EdgesegError as err:
            self._fail(bag, str(err))
            return
        if entry.get("plan") != [list(p) for p in plan]:
            entry["parts"] = {}  # another cut (the bag or --chunk-frames changed): redo all
        entry["plan"] = [list(p) for p in plan]
        done = self.manifest.done_parts(bag)
        entry["parts"] = {str(i): r for i, r in done.items()}
        outputs = [output] if len(plan) == 1 else [part_path(self.out_dir, output, i)
                                                    for i in range(len(plan))]
        self.outputs[bag] = outputs
        for i, (first, stop) in enumerate(plan):
            if i not in done:
                part = BagPart(str(bag), str(outputs[i]), i, len(plan), first, stop)
                self.jobs[self.executor.submit(run_bag_part, part, self.settings)] = (bag, "part",
                                                                                     i)
        if len(done) == len(plan):
            self._finish_parts(bag)

    def follow(self, progress: bool) -> None:
        """Hand each finished task to ``_finished`` until none is left."""
        bar = task_bar(progress, "run --bags", self.executor.pending)
        try:
            while self.executor.pending:
                self._finished(self.executor.next_finished())
                if bar is not None:
                    bar.update(1)
                if self.summary.interrupted:
                    self.executor.cancel_all()
        finally:
            if bar is not None:
                bar.close()

    def _finished(self, finished: Finished) -> None:
        bag, kind, index = self.jobs.pop(finished.task_id)
        if finished.error is not None:
            report = TaskReport(str(bag), index, "failed", "unknown", 0.0, error=finished.error)
        else:
            report = finished.value
            # Frames count where they were segmented: the parts, not their merge.
            self.summary.add_task(report, report.frames if kind == "part" else 0)
        entry = self.manifest.bag(bag, Path(self.manifest.data["bags"][str(bag)]["output"]))
        if report.status == "interrupted":
            self.summary.interrupted = True
        elif report.status == "failed":
            self._fail(bag, report.error or "failed")
        elif kind == "part":
            entry["parts"][str(index)] = report.to_dict()
            if entry["status"] != "failed" and len(entry["parts"]) == len(entry["plan"]):
                self._finish_parts(bag)
        else:
            self._done(bag, report)
        self.manifest.save()

    def _finish_parts(self, bag: Path) -> None:
        entry = self.manifest.data["bags"][str(bag)]
        reports = [entry["parts"][str(i)] for i in range(len(entry["plan"]))]
        if len(reports) == 1:
            self._done(bag, TaskReport(**reports[0]))
            return
        output = entry["output"]
        task = self.executor.submit(merge_bag_parts, str(bag),
                                    [str(p) for p in self.outputs[bag]], output,
                                    [r["summary"] for r in reports])
        self.jobs[task] = (bag, "merge", len(reports))

    def _done(self, bag: Path, report: TaskReport) -> None:
        entry = self.manifest.data["bags"][str(bag)]
        entry.update(status="done", frames=report.frames, error=None)
        self.summary.done += 1

    def _fail(self, bag: Path, error: str) -> None:
        entry = self.manifest.data["bags"][str(bag)]
        entry.update(status="failed", error=error)
        self.summary.failed[str(bag)] = error


def finished_tasks(executor: Any, ids: dict[int, Any], *, desc: str,
                   progress: bool) -> Iterator[tuple[Any, Finished]]:
    """(what ``ids`` maps the task to, its ``Finished``) for every submitted task, as they
    finish, with a progress bar. Ctrl-C cancels the tasks still running and re-raises."""
    bar = task_bar(progress, desc, len(ids))
    try:
        while executor.pending:
            finished = executor.next_finished()
            yield ids[finished.task_id], finished
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:
        executor.cancel_all()
        raise
    finally:
        if bar is not None:
            bar.close()


def task_bar(enabled: bool, desc: str, total: int) -> Any:
    """A tqdm bar over tasks, or None (disabled, or tqdm not installed)."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit="task")


def _write_job_summary(out_dir: Path, summary: JobSummary) -> None:
    import json

    from edgeseg.atomic import atomic_write_text

    atomic_write_text(out_dir / SUMMARY_JSON, json.dumps(summary.to_dict(), indent=2) + "\n")
    atomic_write_text(out_dir / SUMMARY_MD, summary.markdown())
