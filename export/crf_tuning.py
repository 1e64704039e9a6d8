"""``edgeseg tune-crf``: the CRF stage's kernel widths searched on validation unaries (Optuna).

The thesis chose the CRF's θα, θβ, θγ by Bayesian optimisation on validation data; this is that
search, graph-in, graph-out: an ONNX file exported with ``--crf stage`` (the graph is the FCN
alone, the runtime's ``SeparableCRF`` reads θ and the trained weights from the file's
metadata) → the same file with the best values in its metadata.

The FCN runs once per frame: the engine behind every trial's ``Segmenter`` is a
``CachedEngine`` that keeps each input's scores, so a trial re-runs only the scale and
preprocessing stages (cheap, and exactly the runtime's) and the CRF. Each trial is scored by
``evaluate_split``, the function ``edgeseg eval`` uses, so the best trial's score is the score
``edgeseg eval`` gives the written file (a test checks it to the last digit).

Objective: whole-image validation mIU by default. The CRF's job is boundaries, and the trimap
mIU (the band of ``trimap_width_px`` around label edges) is the sharper signal of it, but a
search on the band alone rewards kernels that bleed labels across object interiors (the band
never sees them); mIU counts both. ``objective="trimap_mIU"`` searches the band instead; every
trial reports both.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from edgeseg.atomic import atomic_write, atomic_write_text
from edgeseg.data.reader import DatasetReader
from edgeseg.errors import InputError
from edgeseg.evaluation.runner import evaluate_split
from edgeseg.frame import Frame
from edgeseg.reports.report import cpu_flags, environment_info, markdown_table, write_json
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.crf import CRFParameters
from edgeseg.runtime.engines import OnnxRuntimeEngine
from edgeseg.runtime.model_file import PipelineMetadata, metadata_from_map
from edgeseg.runtime.segmenter import Segmenter

Objective = Literal["mIU", "trimap_mIU"]
OBJECTIVES = ("mIU", "trimap_mIU")
# Search ranges (log-uniform). θα, θγ in pixels of the model's input, θβ in 8-bit colour units;
# the weight scales multiply the trained per-class weights.
THETA_ALPHA_PX = (2.0, 200.0)
THETA_BETA = (2.0, 80.0)
THETA_GAMMA_PX = (0.5, 10.0)
WEIGHT_SCALE = (0.25, 4.0)


@dataclass(frozen=True)
class CRFValues:
    """The searched values: kernel widths and scales of the trained kernel weights."""

    theta_alpha_px: float
    theta_beta: float
    theta_gamma_px: float
    spatial_scale: float = 1.0
    bilateral_scale: float = 1.0


@dataclass(frozen=True)
class CRFTrial:
    """One trial: its values, both scores on the split, and its wall time (s)."""

    number: int
    values: CRFValues
    mIU: float
    trimap_mIU: float
    seconds: float


@dataclass(frozen=True)
class TuneResult:
    """The trials in order, the best one (by the objective), the start, and the written files."""

    trials: tuple[CRFTrial, ...]
    best: CRFTrial
    model_out: Path
    report: dict[str, Any]
    files: tuple[Path, ...]


class CachedEngine:
    """An engine that runs the network once per distinct input and replays its scores.

    Inputs are keyed by a hash of their bytes and shapes; ``runs`` counts network runs and
    ``hits`` replays. Scores float32 (1, C, h, w) as the wrapped engine gives them.
    """

    def __init__(self, engine: OnnxRuntimeEngine) -> None:
        self.engine = engine
        self.name = engine.name
        self.input_names = engine.input_names
        self._scores: dict[bytes, np.ndarray] = {}
        self.runs = 0
        self.hits = 0

    def run(self, feed: dict[str, np.ndarray]) -> np.ndarray:
        digest = hashlib.blake2b(digest_size=16)
        for name in sorted(feed):
            array = np.ascontiguousarray(feed[name])
            digest.update(f"{name}{array.shape}{array.dtype}".encode())
            digest.update(array.data)
        key = digest.digest()
        scores = self._scores.get(key)
        if scores is None:
            scores = self.engine.run(feed)
            self._scores[key] = scores
            self.runs += 1
        else:
            self.hits += 1
        return scores


class _TrialPredictor:
    """``evaluate_split``'s predictor for one trial: the runtime with the trial's CRF."""

    kind = "onnx"

    def __init__(self, segmenter: Segmenter) -> None:
        self.segmenter = segmenter
        self.profile = segmenter.profile

    def predict(self, frame: Frame) -> np.ndarray:
        return self.segmenter(frame).labels


def read_crf_stage_model(path: Path) -> tuple[OnnxRuntimeEngine, PipelineMetadata]:
    """The engine and metadata of an ONNX file whose CRF runs as the runtime's stage."""
    path = Path(path)
    if path.suffix.lower() != ".onnx":
        raise InputError(f"--model: expected an ONNX file exported with --crf stage, got {path}")
    engine = OnnxRuntimeEngine(path)
    meta = metadata_from_map(engine.metadata_map(), path)
    if meta.crf.placement != "stage":
        raise InputError(f"--model {path}: expected an ONNX file exported with --crf stage (its CRF "
                         f"parameters in the metadata), got CRF placement {meta.crf.placement!r}; "
                         "re-export: edgeseg export --model CKPT --crf stage --out FILE")
    return engine, meta


def current_values(meta: PipelineMetadata) -> CRFValues:
    """The CRF values a model file holds now (weight scales 1)."""
    config = meta.crf.config
    assert config is not None
    return CRFValues(config.theta_alpha_px, config.theta_beta, config.theta_gamma_px)


def with_crf_values(meta: PipelineMetadata, values: CRFValues) -> PipelineMetadata:
    """``meta`` with ``values``: θ in the CRF stage's config and in the profile's ``crf``
    section (one truth: the upsample stage reads θβ from the profile), weights scaled."""
    stage = meta.crf
    assert stage.config is not None and stage.parameters is not None
    thetas = {"theta_alpha_px": values.theta_alpha_px, "theta_beta": values.theta_beta,
              "theta_gamma_px": values.theta_gamma_px}
    config = replace(stage.config, **thetas)
    parameters = CRFParameters(
        (stage.parameters.spatial_weight * np.float32(values.spatial_scale)).astype(np.float32),
        (stage.parameters.bilateral_weight * np.float32(values.bilateral_scale)).astype(np.float32),
        stage.parameters.compatibility)
    profile = replace(meta.profile, crf=replace(meta.profile.crf, **thetas))
    return replace(meta, profile=profile, crf=replace(stage, config=config, parameters=parameters))


def write_crf_model(model_in: Path, model_out: Path, meta: PipelineMetadata) -> Path:
    """Copy the ONNX file ``model_in`` to ``model_out`` (atomically; may be the same path) with
    the pipeline metadata of ``meta`` (the graph is unchanged)."""
    import onnx

    from edgeseg.export.metadata import attach_pipeline_metadata

    model = onnx.load(str(model_in))
    attach_pipeline_metadata(model, meta.profile, crf="stage", crf_parameters=meta.crf.parameters,
                             train_camera=meta.train_camera, variant=meta.variant)
    return atomic_write(model_out, lambda tmp: onnx.save(model, str(tmp)))


def read_exported_checkpoint(path: Path, meta: PipelineMetadata) -> dict[str, Any]:
    """The edgeseg checkpoint ``path`` (``load_checkpoint``'s payload) after checking it is the
    one the ONNX file of ``meta`` was exported from (the same CRF weights); ``InputError``
    otherwise."""
    from edgeseg.train.checkpoint import load_checkpoint

    if not Path(path).is_file():
        raise InputError(f"--checkpoint: expected the edgeseg checkpoint the model was exported "
                         f"from, got missing path {path}")
    payload = load_checkpoint(path)
    exported = payload.get("ema") or payload["model"]
    stage = meta.crf.parameters
    assert stage is not None
    mine = exported.get("crf.spatial_weight")
    if mine is None or tuple(mine.shape) != stage.spatial_weight.shape or not np.allclose(
            mine.float().numpy(), stage.spatial_weight, atol=1e-6):
        raise InputError(f"--checkpoint {path}: expected the checkpoint the ONNX file was exported "
                         "from (the same CRF weights), got different or no CRF weights")
    return payload


def write_crf_checkpoint(payload: dict[str, Any], checkpoint_out: Path, values: CRFValues) -> Path:
    """Write the checkpoint ``payload`` (``read_exported_checkpoint``) to ``checkpoint_out``
    (atomically) with ``values``: θ in its profile's ``crf`` section, the CRF weights (of
    ``model`` and ``ema``) scaled. Optimiser state is dropped (a model copy, as ``RUN/model.pt``)."""
    import torch

    from edgeseg.train.checkpoint import save_checkpoint

    states = {key: dict(payload[key]) for key in ("model", "ema") if payload.get(key) is not None}
    for state in states.values():
        for name, scale in (("crf.spatial_weight", values.spatial_scale),
                            ("crf.bilateral_weight", values.bilateral_scale)):
            state[name] = state[name] * torch.tensor(scale, dtype=state[name].dtype)
    profile = payload["profile"]
    profile = replace(profile, crf=replace(profile.crf, theta_alpha_px=values.theta_alpha_px,
                                           theta_beta=values.theta_beta,
                                           theta_gamma_px=values.theta_gamma_px))
    return save_checkpoint(checkpoint_out, profile=profile, model=states["model"],
                           step=payload["step"], extra={**payload["extra"], "crf_tuned": asdict(values)},
                           ema=states.get("ema"))


def _suggest(trial: Any, tune_weights: bool) -> CRFValues:
    values = {"theta_alpha_px": trial.suggest_float("theta_alpha_px", *THETA_ALPHA_PX, log=True),
              "theta_beta": trial.suggest_float("theta_beta", *THETA_BETA, log=True),
              "theta_gamma_px": trial.suggest_float("theta_gamma_px", *THETA_GAMMA_PX, log=True)}
    if tune_weights:
        values["spatial_scale"] = trial.suggest_float("spatial_scale", *WEIGHT_SCALE, log=True)
        values["bilateral_scale"] = trial.suggest_float("bilateral_scale", *WEIGHT_SCALE, log=True)
    return CRFValues(**values)


def _import_optuna() -> Any:
    try:
        import optuna
    except ImportError:
        raise InputError("tune-crf: expected the optuna package, got none (pip install "
                         "'edgeseg[tune]')") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def tune_crf(model: Path, data: Path, out: Path, *, split: str = "val", trials: int = 30,
             objective: Objective = "mIU", tune_weights: bool = False, seed: int = 0,
             max_frames: int = 0, trimap_width_px: float = 20.0, threads: int | None = None,
             model_out: Path | None = None, checkpoint: Path | None = None,
             on_trial: Callable[[CRFTrial], None] | None = None) -> TuneResult:
    """Search the CRF of ``model`` on ``data``/``split`` for ``trials`` trials (the first is the
    file's current values) and write the best into ``model_out`` (default ``out/<model name>``)
    and the trial reports into ``out`` (tune_crf.json, tune_crf.md, tune_crf.png).

    objective: "mIU" (whole image) or "trimap_mIU" (the ``trimap_width_px`` band); see the
    module docstring. tune_weights: also scale the trained spatial and bilateral weights.
    checkpoint: the edgeseg checkpoint the file was exported from (checked first); a copy with
    the best values is written to ``out/<its name>`` (``write_crf_checkpoint``).
    """
    if not isinstance(trials, int) or trials < 1:
        raise InputError(f"--trials: expected at least 1, got {trials}")
    if objective not in OBJECTIVES:
        raise InputError(f"--objective: expected one of {list(OBJECTIVES)}, got {objective!r}")
    if max_frames < 0:
        raise InputError(f"--max-frames: expected 0 (all) or more, got {max_frames}")
    optuna = _import_optuna()
    model = Path(model)
    engine, meta = read_crf_stage_model(model)
    # Checked before the search: a wrong checkpoint must not cost the trials.
    payload = None if checkpoint is None else read_exported_checkpoint(checkpoint, meta)
    reader = DatasetReader(data, split=split, validate=True)
    cached = CachedEngine(engine)
    config = RuntimeConfig(engine="onnxruntime", threads=threads, plane_policy="per_frame")
    start = current_values(meta)
    model_out = Path(model_out) if model_out is not None else out / model.name

    study = optuna.create_study(direction="maximize",
                                sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial({k: v for k, v in asdict(start).items()
                         if tune_weights or not k.endswith("_scale")})
    done: list[CRFTrial] = []
    for number in range(trials):
        trial = study.ask()
        values = _suggest(trial, tune_weights)
        began = time.perf_counter()
        segmenter = Segmenter(cached, with_crf_values(meta, values), config, path=model)
        result = evaluate_split(_TrialPredictor(segmenter), reader, trimap_widths_px=(),
                                trimap_width_px=trimap_width_px, overlay_frames=0,
                                max_frames=max_frames)
        scores = result.scores
        mean_iu, band_iu = scores["mIU"], scores["trimap"][f"{trimap_width_px:g}"]["mIU"]
        score = mean_iu if objective == "mIU" else band_iu
        study.tell(trial, -math.inf if score is None else float(score))
        done.append(CRFTrial(number, values, _as_float(mean_iu), _as_float(band_iu),
                             time.perf_counter() - began))
        if on_trial is not None:
            on_trial(done[-1])
        report = _report(model, data, split, objective, tune_weights, done, start, cached,
                         trimap_width_px, model_out, result.frames)
        write_json(out / "tune_crf.json", report)  # after every trial: Ctrl-C keeps the record
    best = _best(done, objective)
    written = write_crf_model(model, model_out, with_crf_values(meta, best.values))
    extra_files: tuple[Path, ...] = ()
    if payload is not None:
        extra_files = (write_crf_checkpoint(payload, out / Path(checkpoint).name, best.values),)
        report["checkpoint_out"] = str(extra_files[0])
    report["written"] = True
    files = (written, *extra_files, write_json(out / "tune_crf.json", report),
             atomic_write_text(out / "tune_crf.md", _markdown(report)))
    png = _plot(report, out / "tune_crf.png")
    return TuneResult(tuple(done), best, written, report, files + ((png,) if png else ()))


def _as_float(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _best(done: list[CRFTrial], objective: Objective) -> CRFTrial:
    """The first trial with the highest objective (NaN never wins)."""
    key = (lambda t: t.mIU) if objective == "mIU" else (lambda t: t.trimap_mIU)
    return max(done, key=lambda t: -math.inf if math.isnan(key(t)) else key(t))


def _report(model: Path, data: Path, split: str, objective: Objective, tune_weights: bool,
            done: list[CRFTrial], start: CRFValues, cached: CachedEngine, trimap_width_px: float,
            model_out: Path, frames: int) -> dict[str, Any]:
    best = _best(done, objective)
    flags = cpu_flags()
    return {
        "schema": "edgeseg.tune_crf/1",
        "model": str(model), "model_out": str(model_out), "written": False,
        "data": str(data), "split": split, "frames": frames,
        "objective": objective, "trimap_width_px": trimap_width_px, "tune_weights": tune_weights,
        "search_space": {"theta_alpha_px": THETA_ALPHA_PX, "theta_beta": THETA_BETA,
                         "theta_gamma_px": THETA_GAMMA_PX,
                         **({"spatial_scale": WEIGHT_SCALE, "bilateral_scale": WEIGHT_SCALE}
                            if tune_weights else {})},
        "start": {**asdict(start), "mIU": done[0].mIU, "trimap_mIU": done[0].trimap_mIU},
        "best": {"trial": best.number, **asdict(best.values), "mIU": best.mIU,
                 "trimap_mIU": best.trimap_mIU},
        "network_runs": cached.runs, "network_replays": cached.hits,
        "trials": [{"trial": t.number, **asdict(t.values), "mIU": t.mIU,
                    "trimap_mIU": t.trimap_mIU, "seconds": round(t.seconds, 3)} for t in done],
        "environment": {**environment_info(), "optuna": _optuna_version(),
                        "cpu_flags": sorted(f for f in flags if f.startswith(("avx", "amx")))},
    }


def _optuna_version() -> str:
    import optuna

    return optuna.__version__


def _markdown(report: dict[str, Any]) -> str:
    best, start = report["best"], report["start"]
    rows = [[t["trial"], f"{t['theta_alpha_px']:.2f}", f"{t['theta_beta']:.2f}",
             f"{t['theta_gamma_px']:.2f}", f"{t['spatial_scale']:.2f}", f"{t['bilateral_scale']:.2f}",
             f"{t['mIU']:.4f}", f"{t['trimap_mIU']:.4f}", f"{t['seconds']:.1f}"]
            for t in report["trials"]]
    return (f"# tune-crf: {report['model']}\n\n"
            f"{report['frames']} frame(s) of {report['data']} split {report['split']!r}; objective "
            f"{report['objective']} (trimap band {report['trimap_width_px']:g} px); "
            f"{len(report['trials'])} trial(s), {report['network_runs']} network run(s).\n\n"
            f"Start (the file's values): mIU {start['mIU']:.4f}, trimap mIU {start['trimap_mIU']:.4f}. "
            f"Best: trial {best['trial']}, θα {best['theta_alpha_px']:.2f} px, θβ "
            f"{best['theta_beta']:.2f}, θγ {best['theta_gamma_px']:.2f} px → mIU {best['mIU']:.4f}, "
            f"trimap mIU {best['trimap_mIU']:.4f}; written to {report['model_out']}.\n\n"
            + markdown_table(["trial", "θα px", "θβ", "θγ px", "spatial ×", "bilateral ×", "mIU",
                              "trimap mIU", "s"], rows))


def _plot(report: dict[str, Any], path: Path) -> Path | None:
    """The objective per trial (with the running best) and the trials over (θα, θβ)."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key = report["objective"]
    trials = report["trials"]
    scores = np.array([t[key] for t in trials], float)
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot([t["trial"] for t in trials], scores, "o", label="trial")
    left.plot([t["trial"] for t in trials], np.fmax.accumulate(np.nan_to_num(scores, nan=-1)),
              "-", label="best so far")
    left.set(xlabel="trial", ylabel=f"validation {key}", title="search")
    left.legend()
    points = right.scatter([t["theta_alpha_px"] for t in trials], [t["theta_beta"] for t in trials],
                           c=scores, cmap="viridis")
    best = report["best"]
    right.plot(best["theta_alpha_px"], best["theta_beta"], "r*", markersize=14, label="best")
    right.set(xscale="log", yscale="log", xlabel="θα (px)", ylabel="θβ (colour)", title="trials")
    right.legend()
    fig.colorbar(points, ax=right, label=key)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100))
    plt.close(fig)
    return path
