"""One synthetic dataset, start to finish: render the frames, then its preview and summary.

The library side of ``edgeseg synth``: ``generate_dataset`` writes the frames and
``dataset.yaml``; this adds ``preview.png`` (the first frame: RGB, depth, labels, H) and
``synth.json`` (what was generated, how fast, on which machine).
"""

from __future__ import annotations

from edgeseg.atomic import atomic_write_png
from edgeseg.data.format import default_colours
from edgeseg.data.preview import frame_preview
from edgeseg.data.reader import DatasetReader
from edgeseg.reports.report import environment_info, write_json
from edgeseg.synth.dataset_writer import SynthJob, SynthResult, generate_dataset


def synthesize(job: SynthJob, *, progress: bool = True, resume: bool = False) -> SynthResult:
    """Generate ``job`` into ``job.out_dir`` (existing, empty or allowed to overwrite) and
    write its ``preview.png`` and ``synth.json``. resume: keep the frames an interrupted run
    finished (``SynthInterrupted`` leaves a readable ``dataset.yaml`` of them)."""
    result = generate_dataset(job, progress=progress, resume=resume)
    reader = DatasetReader(job.out_dir, validate=False)
    atomic_write_png(job.out_dir / "preview.png",
                     frame_preview(reader[0], default_colours(reader.info.class_names)))
    write_json(job.out_dir / "synth.json", {
        "command": "synth", "scene": job.scene.name, "frames": result.frames, "seed": job.seed,
        "resolution": [job.width, job.height], "sequence": job.sequence, "workers": job.workers,
        "seconds": result.seconds, "frames_per_s": result.frames_per_s,
        "environment": environment_info()})
    return result
