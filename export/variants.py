"""``edgeseg export --out DIR``: the FP32 graph of a checkpoint and its compressed variants,
each checked against its parent, measured, and listed in the folder's manifest.

Variants (thesis ch. 5 "Runtime"; issue 11): ``fp32`` (always: the parent of the others),
``fc6-reduced`` (DeepLab-LargeFOV decimation), ``pruned`` (gradual magnitude pruning, stored
sparse), ``structured`` (whole filters removed), ``hashed`` (HashedNets fc6/fc7) and ``int8``
(ORT static QDQ), which combines with the dense FP32 variants: ``int8`` of ``fp32``,
``fc6-reduced+int8``, ``structured+int8``. Steps that change weights fine-tune in torch with
the training recipe; INT8 and the sparse storage are graph in, graph out.

The folder is built under a hidden temporary name beside it and renamed when complete, so an
interrupted or failed export leaves nothing (and never a half-written file).
"""

from __future__ import annotations

import copy
import json
import os
import platform
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.export.manifest import MANIFEST_JSON, write_manifest
from edgeseg.export.measure import (
    file_sizes,
    interleaved_latency,
    op_types,
    opencv_check,
    ort_latency_ms,
    scores_of,
    split_scores,
    stored_zero_fraction,
)
from edgeseg.export.onnx_graph import SUPPORTED_OPSETS, export_onnx, trace_onnx, write_checked
from edgeseg.export.parity import (
    NetFrame,
    ParityReport,
    compare_scores,
    load_net_frames,
    onnx_scores,
    ort_session,
    torch_scores,
)
from edgeseg.export.provenance import add_compression_step, file_sha256

VARIANTS = ("fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8")
# INT8 applies to dense FP32 graphs; sparse storage and in-graph hashing are not QDQ material.
INT8_BASES = ("fp32", "fc6-reduced", "structured")
# An INT8 graph's argmax must agree with its FP32 parent on at least this fraction of pixels.
INT8_MIN_AGREEMENT = 0.9
Log = Callable[[str], None]


@dataclass(frozen=True)
class ExportOptions:
    """What to export and how to measure it (the ``edgeseg export`` options).

    prune: target sparsity of the ``pruned`` variant, [0, 1); structured: fraction of filters
    removed per layer, (0, 1); hash_ratio: dense weights per stored bucket (≥ 1) of the
    ``hash_layers``; finetune_steps > 0 needs ``data_dir`` (its train split); calibration
    frames come from ``calib_dir`` (its train split); scores from ``eval_dir`` (default:
    data_dir or calib_dir) split ``eval_split``; parity on its first ``parity_frames`` frames.
    latency_sizes: (width, height) pairs. finetune_steps is the budget: fine-tuning stops
    earlier when the validation loss stops falling (``profile.compress``); distill: the FP32
    parent's scores as soft targets (False: label loss only); channel_multiple: rounding of
    structured pruning's filter counts (None: ``profile.compress.channel_multiple``);
    compress_overrides: ``compress.KEY=VALUE`` settings replacing the checkpoint profile's
    (distillation weight and temperature, patience, rounds …; nothing else may change).
    """

    variants: tuple[str, ...] = ("fp32",)
    prune: float = 0.8
    prune_scope: str = "global"
    structured: float = 0.5
    hash_ratio: float = 8.0
    hash_layers: tuple[str, ...] = ("fc6", "fc7")
    calib_dir: Path | None = None
    calib_frames: int = 32
    finetune_steps: int = 0
    finetune_lr: float | None = None
    distill: bool = True
    channel_multiple: int | None = None
    compress_overrides: tuple[str, ...] = ()
    data_dir: Path | None = None
    eval_dir: Path | None = None
    eval_split: str = "val"
    eval_frames: int = 40
    parity_frames: int = 4
    opset: int = 17
    simplify: bool = True
    latency_sizes: tuple[tuple[int, int], ...] = ((320, 180), (960, 540))
    threads: int = 1
    repeats: int = 3
    opencv: bool = True
    openvino: bool = True
    progress: bool = False
    command: str = ""
    extra_export_options: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        """Raise ``InputError`` naming every bad option."""
        problems = []
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown:
            problems.append(f"--variant: expected names from {list(VARIANTS)}, got {unknown}")
        if not 0.0 <= self.prune < 1.0:
            problems.append(f"--prune: expected a sparsity in [0, 1), got {self.prune}")
        if not 0.0 < self.structured < 1.0:
            problems.append(f"--structured: expected a filter fraction in (0, 1), got {self.structured}")
        if not self.hash_ratio >= 1.0:
            problems.append(f"--hash-ratio: expected a compression ratio ≥ 1, got {self.hash_ratio}")
        if "int8" in self.variants and self.calib_dir is None:
            problems.append("--quantize int8: expected calibration data (--calib DATA), got none")
        low, high = SUPPORTED_OPSETS
        if not low <= self.opset <= high:
            problems.append(f"--opset: expected {low}..{high}, got {self.opset}")
        if self.channel_multiple is not None and not 1 <= self.channel_multiple <= 256:
            problems.append(f"--channel-multiple: expected 1..256, got {self.channel_multiple}")
        if self.finetune_steps < 0:
            problems.append(f"--finetune-steps: expected ≥ 0, got {self.finetune_steps}")
        if self.finetune_steps > 0 and self.data_dir is None:
            problems.append(f"--finetune-steps {self.finetune_steps}: expected training data "
                            "(--data DATA), got none")
        for flag, folder in (("--calib", self.calib_dir), ("--data", self.data_dir),
                             ("--eval-data", self.eval_dir)):
            if folder is not None and not (Path(folder) / "dataset.yaml").is_file():
                problems.append(f"{flag}: expected a dataset folder (dataset.yaml), got {folder}")
        if problems:
            raise InputError("; ".join(problems))


def check_out_dir(out_dir: Path, overwrite: bool) -> None:
    """Raise ``InputError`` unless ``out_dir`` is new, empty, or (``overwrite``) an export."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: expected a folder for the export, got the file {out_dir}")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        holds_export = (out_dir / MANIFEST_JSON).is_file() or any(out_dir.glob("*.onnx"))
        if not holds_export:
            raise InputError(f"--out: expected a new or empty folder, got {out_dir} holding other "
                             "files")
        if not overwrite:
            raise InputError(f"--out: expected a new or empty folder, got {out_dir} holding another "
                             "export (pass --overwrite to replace it; nothing was changed)")


def export_folder(checkpoint: str | Path, out_dir: str | Path, options: ExportOptions, *,
                  overwrite: bool = False, log: Log = print) -> dict[str, Any]:
    """Export, check, measure and list every requested variant of ``checkpoint`` in ``out_dir``;
    returns the manifest. Bad options, data or folders raise ``InputError`` before any work."""
    from edgeseg.train.checkpoint import load_trained_net

    options.check()
    out_dir = Path(out_dir)
    check_out_dir(out_dir, overwrite)
    net, profile, _ = load_trained_net(checkpoint)
    profile = with_compress_overrides(profile, options.compress_overrides)
    work = finetune_work_dir(out_dir)
    run = _Run(net, profile, Path(checkpoint), options, log, work)
    partial = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        manifest = run.build(partial)
        write_manifest(partial, manifest)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(partial, out_dir)
        shutil.rmtree(work, ignore_errors=True)  # complete: nothing left to resume
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return manifest


def with_compress_overrides(profile: Profile, overrides: tuple[str, ...]) -> Profile:
    """``profile`` with ``compress.KEY=VALUE`` overrides applied (checked by the schema);
    ``InputError`` for any other key: the checkpoint fixes the network and its recipe."""
    from edgeseg.config.loader import apply_overrides, profile_from_dict, profile_to_dict

    others = [o for o in overrides if not o.startswith("compress.")]
    if others:
        raise InputError(f"--set: expected compress.KEY=VALUE (the checkpoint fixes the rest), got "
                         f"{others}")
    if not overrides:
        return profile
    return profile_from_dict(apply_overrides(profile_to_dict(profile), list(overrides)))


def finetune_work_dir(out_dir: Path) -> Path:
    """The hidden folder beside ``out_dir`` holding the fine-tuning states of an export in
    progress: an interrupted export run again with the same options resumes from it."""
    return out_dir.parent / f".{out_dir.name}.finetune"


class _Run:
    """One export run: the parent net, the frames, and the rows of the manifest."""

    def __init__(self, net: Any, profile: Profile, checkpoint: Path, options: ExportOptions,
                 log: Log, work_dir: Path) -> None:
        from edgeseg.export.sources import dataset_command

        self.net, self.profile, self.checkpoint, self.o, self.log = net, profile, checkpoint, options, log
        self.work_dir = work_dir
        self.names = tuple(profile.classes.names)
        eval_dir = options.eval_dir or options.data_dir or options.calib_dir
        self.eval_frames: list[NetFrame] = []
        self.metrics_split = "none (no --data, --calib or --eval-data)"
        if eval_dir is not None:
            self.eval_frames = load_net_frames(eval_dir, profile, split=options.eval_split,
                                               max_frames=options.eval_frames)
            self.metrics_split = (f"`{dataset_command(eval_dir)}` split {options.eval_split!r}, "
                                  f"{len(self.eval_frames)} frames")
        if self.eval_frames:
            self.parity = self.eval_frames[:options.parity_frames]
            self.parity_what = f"{len(self.parity)} real frames of the scored split"
        else:
            self.parity = _noise_frames(net, profile, options.parity_frames)
            self.parity_what = (f"{len(self.parity)} seeded random inputs (no data given: pass "
                                "--eval-data for real frames)")
        self.calib: list[NetFrame] = []
        if options.calib_dir is not None and "int8" in options.variants:
            self.calib = load_net_frames(options.calib_dir, profile, split=profile.train.train_split,
                                         max_frames=options.calib_frames)
        self.rows: list[dict[str, Any]] = []
        self.files: dict[str, Path] = {}
        self.checks: dict[str, dict[str, Any]] = {}
        self.scores: dict[str, list[np.ndarray]] = {}
        self.simplification: dict[str, Any] | None = None
        self.nets: dict[str, tuple[Any, Profile]] = {"fp32": (net, profile)}
        self.val_frames: list[NetFrame] = []
        self.teacher = None
        # Decoded training frames (train.data_cache), shared by every variant's fine-tuning:
        # each frame is decoded once per export. A frame depends on the split and the ground
        # settings only (the plane fit), which is the key.
        self.frame_caches: dict[str, dict[int, Any]] = {}
        if options.finetune_steps > 0 and options.data_dir is not None:
            from edgeseg.compress.distill import TeacherCache

            self.val_frames = load_net_frames(options.data_dir, profile, split=profile.train.val_split,
                                              max_frames=profile.compress.val_frames)
            if options.distill and profile.compress.distill_weight > 0:
                self.teacher = TeacherCache(copy.deepcopy(net))
        self.checkpoint_sha = file_sha256(checkpoint)

    # -- helpers ---------------------------------------------------------------------------
    def _finetune(self, name: str, net: Any, profile: Profile, *, steps: int | None = None,
                  first_step: int = 0, **keywords: Any) -> Any:
        """Fine-tune ``net`` for the variant ``name`` (budget ``steps``, default the option),
        resumable from the export's work folder; returns the ``FinetuneResult`` or None."""
        from edgeseg.compress.finetune import finetune

        steps = self.o.finetune_steps if steps is None else steps
        if steps <= 0:
            return None
        self.work_dir.mkdir(parents=True, exist_ok=True)
        fingerprint = finetune_fingerprint(name, self.checkpoint_sha, self.o, profile)
        result = finetune(net, profile, self.o.data_dir, steps=steps, learning_rate=self.o.finetune_lr,
                          progress=self.o.progress, teacher=self.teacher, val_frames=self.val_frames,
                          first_step=first_step, state_path=self.work_dir / f"{name}.pt",
                          fingerprint=fingerprint, desc=f"fine-tune {name}",
                          frame_cache=self.frame_caches.setdefault(repr(profile.ground), {}),
                          **keywords)
        if result.resumed_from:
            self.log(f"export: {name}: resumed fine-tuning at step {result.resumed_from}")
        best = "" if result.best_val_loss is None else (
            f", best validation loss {result.best_val_loss:.3f} at step {result.best_step}")
        self.log(f"export: {name}: fine-tuned {result.steps_run} of {steps} steps "
                 f"({result.stop_reason}), loss {result.losses[0]:.3f} → {result.losses[-1]:.3f}{best}")
        return result

    def _torch_metrics(self, net: Any) -> dict[str, Any] | None:
        if not self.eval_frames:
            return None
        predictions = [s.argmax(0) for s in torch_scores(net, self.eval_frames)]
        return scores_of(predictions, self.eval_frames, self.names, self.profile.classes.ignore_index)

    def _export(self, folder: Path, variant: str, net: Any, profile: Profile, parameters: dict[str, Any],
                transform: Callable[[Any], Any] | None = None) -> Path:
        parent = self.files.get("fp32")
        parent_sha = file_sha256(parent) if parent is not None else None

        def with_step(model: Any) -> Any:
            if transform is not None:
                model = transform(model)
            params = dict(parameters)
            if parent_sha is None:
                params["checkpoint_sha256"] = file_sha256(self.checkpoint)
            return add_compression_step(model, variant=variant, parameters=params,
                                        parent_sha256=parent_sha)

        report = export_onnx(net, profile, folder / f"{variant}.onnx", opset=self.o.opset,
                             verify=True, frames=self.parity, simplify=self.o.simplify,
                             transform=with_step, **self.o.extra_export_options)
        self.log(f"export: {variant}: wrote {report.path.name} "
                 f"({report.path.stat().st_size / 1e6:.2f} MB), ONNX Runtime vs torch on "
                 f"{report.parity.frames} frame(s): max |Δ| {report.parity.max_abs_diff:.2e} "
                 f"({report.parity.max_rel_diff:.1e} of the score scale), "
                 f"argmax agreement {report.parity.argmax_agreement:.5f}")
        if variant == "fp32":
            self.simplification = {"nodes_before": report.nodes_traced, "nodes_after": report.nodes}
        self.files[variant] = report.path
        self.checks[variant] = report.parity.as_dict()
        return report.path

    def _row(self, variant: str, path: Path, parameters: dict[str, Any], *, parent: str | None,
             macs: int, sparsity: float | None, export_parity: ParityReport | None = None,
             extra: dict[str, Any] | None = None, notes: list[str] | None = None) -> None:
        import onnx

        model = onnx.load(str(path))
        session = ort_session(path, self.o.threads)
        scores = onnx_scores(session, self.parity)
        self.scores[variant] = scores
        parity = None
        if parent is not None:
            parity = compare_scores(scores, self.scores[parent], f"parent {parent}").as_dict()
        metrics = (split_scores(path, self.eval_frames, self.names, self.profile.classes.ignore_index,
                                session=session) if self.eval_frames else None)
        is_fp32 = "int8" not in variant
        cv = opencv_check(path, self.parity[0]) if (self.o.opencv and is_fp32) else None
        if cv is not None and not cv["loads"]:
            plain = op_types(onnx.load(str(self.files["fp32"]))) if "fp32" in self.files else set()
            extra_ops = sorted(op_types(model) - plain)
            if not cv["missing_ops"] and extra_ops:
                cv["missing_ops"] = extra_ops
        row = {"variant": variant, "file": path.name, "parent": parent, "parameters": parameters,
               **file_sizes(path), "parameters_stored": _stored_parameters(model), "macs": macs,
               "macs_size": "x".join(str(s) for s in self.o.latency_sizes[0]),
               "sparsity": sparsity, "stored_zero_fraction": stored_zero_fraction(model),
               "export_check": self.checks.get(variant), "parity_vs_parent": parity,
               "metrics": metrics, "latency_ms": None, "opencv": cv,
               "notes": notes or []}
        if extra:
            row.update(extra)
        row["accuracy_guard"] = self._guard(variant, parent, metrics, row["notes"])
        self.rows.append(row)
        m = "–" if metrics is None else f"{metrics['mIU']:.3f}"
        self.log(f"export: {variant}: {row['bytes'] / 1e6:.2f} MB, mIU {m}")

    def _guard(self, variant: str, parent: str | None, metrics: dict[str, Any] | None,
               notes: list[str]) -> dict[str, Any] | None:
        """Per-class IU change against the parent; warns (log and notes) when person or pallet
        IU drops by more than 2 points (``edgeseg.compress.int8.accuracy_guard``)."""
        from edgeseg.compress.int8 import accuracy_guard

        parent_row = next((r for r in self.rows if r["variant"] == parent), None)
        if metrics is None or parent_row is None or parent_row["metrics"] is None:
            return None
        result = accuracy_guard(parent_row["metrics"]["IU"], metrics["IU"])
        for warning in result.warnings:
            self.log(f"export: WARNING {variant}: {warning}")
        notes += [f"guard: {w}" for w in result.warnings] or ["guard: person/pallet IU within 2 points"]
        return {"iu_change_points": result.iu_change_points, "warnings": list(result.warnings)}

    def _macs(self, net: Any) -> int:
        from edgeseg.compress.structured import fcn_macs

        width, height = self.o.latency_sizes[0]
        return fcn_macs(net, height, width)

    # -- variants --------------------------------------------------------------------------
    def build(self, folder: Path) -> dict[str, Any]:
        from edgeseg.compress.magnitude import sparsity

        o = self.o
        self._export(folder, "fp32", self.net, self.profile, {})
        self._measure_simplification()
        self._row("fp32", self.files["fp32"], {}, parent=None, macs=self._macs(self.net),
                  sparsity=sparsity(self.net))
        if "fc6-reduced" in o.variants:
            self._fc6_reduced(folder)
        if "structured" in o.variants:
            self._structured(folder)
        if "pruned" in o.variants:
            self._pruned(folder)
        if "hashed" in o.variants:
            self._hashed(folder)
        if "int8" in o.variants:
            for base in INT8_BASES:
                if base in self.files:
                    self._int8(folder, base)
        manifest = {"context": self._context(), "simplification": self.simplification,
                    "variants": self.rows}
        measure_latency(manifest, folder, threads=o.threads, repeats=o.repeats, openvino=o.openvino)
        for row in self.rows:
            self.log(f"export: {row['variant']}: ORT " + ", ".join(
                f"{k} {v:.1f} ms" for k, v in row["latency_ms"]["ort"].items()))
        return manifest

    def _measure_simplification(self) -> None:
        """Latency of the unsimplified graph next to the simplified one (first size)."""
        import tempfile

        if not self.o.simplify:
            return
        width, height = self.o.latency_sizes[0]
        with tempfile.TemporaryDirectory(prefix="edgeseg-unsimplified-") as tmp:
            raw = Path(tmp) / "raw.onnx"
            raw.write_bytes(trace_onnx(self.net, opset=self.o.opset).SerializeToString())
            before = ort_latency_ms(raw, height, width, threads=self.o.threads, repeats=self.o.repeats)
        after = ort_latency_ms(self.files["fp32"], height, width, threads=self.o.threads,
                               repeats=self.o.repeats)
        assert self.simplification is not None
        self.simplification.update({"size": f"{width}x{height}", "latency_ms_before": before,
                                    "latency_ms_after": after, "simplified": self.o.simplify})

    def _fc6_reduced(self, folder: Path) -> None:
        from edgeseg.compress.fc6_reduce import reduce_fc6
        from edgeseg.compress.magnitude import sparsity

        small, small_profile = reduce_fc6(self.net, self.profile)
        before = self._torch_metrics(small)
        result = self._finetune("fc6-reduced", small, small_profile)
        after = self._torch_metrics(small)
        params = {"fc6": "3x3 dilation 3, every 4th filter (decimated)", **self._ft_params(result)}
        path = self._export(folder, "fc6-reduced", small, small_profile, params)
        self.nets["fc6-reduced"] = (small, small_profile)
        notes = []
        if before is not None and after is not None:
            notes.append(f"mIU before fine-tuning {before['mIU']:.3f}, after {after['mIU']:.3f}")
        self._row("fc6-reduced", path, params, parent="fp32", macs=self._macs(small),
                  sparsity=sparsity(small), notes=notes,
                  extra={"mIU_before_finetune": None if before is None else before["mIU"],
                         "finetune": None if result is None else result.as_dict()})

    def _structured(self, folder: Path) -> None:
        """Iterative filter pruning: ``compress.structured_rounds`` rounds of pruning then
        fine-tuning, each round with the learning-rate schedule rewound to its start (Renda et
        al. 2020) over its share of the budget; the last round runs until the validation loss
        stops falling."""
        from edgeseg.compress.magnitude import sparsity
        from edgeseg.compress.structured import IterativeFilterPruner, filter_counts

        cfg = self.profile.compress
        multiple = cfg.channel_multiple if self.o.channel_multiple is None else self.o.channel_multiple
        rounds = cfg.structured_rounds if self.o.finetune_steps >= cfg.structured_rounds else 1
        net = copy.deepcopy(self.net)
        pruner = IterativeFilterPruner(net, self.o.structured, rounds=rounds, channel_multiple=multiple,
                                       min_filters=cfg.min_filters)
        share = self.o.finetune_steps // rounds
        results, before = [], None
        for k in range(rounds):
            pruner.step()
            if k == 0:
                before = self._torch_metrics(net)
            last = k == rounds - 1
            steps = self.o.finetune_steps - share * k if last else share
            # Rounds before the last run their whole share: stopping early there would hand
            # the next round a net that has not recovered yet.
            results.append(self._finetune(f"structured-round{k + 1}", net, self.profile, steps=steps,
                                          first_step=share * k,
                                          stop_from_step=0 if last else steps + 1))
        done = [r for r in results if r is not None]
        params = {"filters_removed_per_layer": self.o.structured, "importance": "L1",
                  "rounds": rounds, "channel_multiple": multiple, "min_filters": cfg.min_filters,
                  "lr_rewinding": True,
                  "filters_kept": filter_counts(net), **self._ft_params(done[-1] if done else None)}
        params["finetune_steps_run"] = sum(r.steps_run for r in done)
        path = self._export(folder, "structured", net, self.profile, params)
        self.nets["structured"] = (net, self.profile)
        notes = [] if before is None else [f"mIU after the first round's removal {before['mIU']:.3f}"]
        self._row("structured", path, params, parent="fp32", macs=self._macs(net),
                  sparsity=sparsity(net), notes=notes,
                  extra={"finetune": [r.as_dict() for r in done] or None})

    def _pruned(self, folder: Path) -> None:
        from edgeseg.compress.magnitude import magnitude_prune, store_sparse

        net = copy.deepcopy(self.net)

        def run_finetune(**keywords: Any) -> Any:
            return self._finetune("pruned", net, self.profile, **keywords)

        ramp = self.profile.compress.prune_ramp_fraction
        achieved, result = magnitude_prune(
            net, self.o.prune, scope=self.o.prune_scope,  # type: ignore[arg-type]
            finetune=run_finetune if self.o.finetune_steps > 0 else None,
            steps=self.o.finetune_steps, ramp_fraction=ramp)
        params = {"sparsity": self.o.prune, "scope": self.o.prune_scope,
                  "schedule": f"cubic over {ramp:g} of the budget, masks kept",
                  "storage": "packed keep-bits + values", **self._ft_params(result)}
        path = self._export(folder, "pruned", net, self.profile, params, transform=store_sparse)
        self._row("pruned", path, params, parent="fp32", macs=self._macs(net), sparsity=achieved,
                  notes=["saves file size, not time: the convolutions run dense (same MACs)"],
                  extra={"finetune": None if result is None else result.as_dict()})

    def _hashed(self, folder: Path) -> None:
        from edgeseg.compress.hashing import dense_copy, hash_layers, hashed_buckets, hashed_graph
        from edgeseg.compress.magnitude import sparsity

        net = copy.deepcopy(self.net)
        specs = hash_layers(net, self.o.hash_ratio, self.o.hash_layers)
        result = self._finetune("hashed", net, self.profile)  # in hashed form: the buckets train
        buckets = hashed_buckets(net)
        params = {"ratio": self.o.hash_ratio, "layers": {k: s.as_dict() for k, s in specs.items()},
                  **self._ft_params(result)}
        dense = dense_copy(net)
        path = self._export(folder, "hashed", dense, self.profile, params,
                            transform=lambda m: hashed_graph(m, specs, buckets))
        layer_bytes = _hashed_layer_bytes(path, specs)
        self._row("hashed", path, params, parent="fp32", macs=self._macs(net),
                  sparsity=sparsity(dense),
                  extra={"hashed_layers": layer_bytes,
                         "finetune": None if result is None else result.as_dict()},
                  notes=[f"{k}: {v['dense_bytes'] / 1e6:.2f} → {v['stored_bytes'] / 1e6:.3f} MB "
                         f"({v['ratio']:.1f}x)" for k, v in layer_bytes.items()])

    def _int8(self, folder: Path, base: str) -> None:
        """Static INT8 of ``base``; quantisation-aware fine-tuning first where the static graph
        loses more than ``compress.qat_above_points`` mIU points against its parent."""
        import onnx

        name = "int8" if base == "fp32" else f"{base}+int8"
        parent_path = self.files[base]
        parent_row = next(r for r in self.rows if r["variant"] == base)
        params = {"format": "QDQ", "activations": "uint8", "weights": "int8 per channel",
                  "ops": "Conv of the FCN except the classifiers, the first layer and the score "
                         "upsamplers",
                  "calibration": f"{len(self.calib)} frames, min/max"}
        path, parity = self._quantize(folder, name, onnx.load(str(parent_path)), base, params)
        notes: list[str] = []
        qat = None
        cfg = self.profile.compress
        loss_points = None
        if self.eval_frames and parent_row["metrics"] is not None:
            child = split_scores(path, self.eval_frames, self.names, self.profile.classes.ignore_index)
            loss_points = 100.0 * (parent_row["metrics"]["mIU"] - child["mIU"])
        if (loss_points is not None and loss_points > cfg.qat_above_points
                and self.o.finetune_steps > 0 and base in self.nets):
            qat, path, parity = self._qat(folder, name, base, params, loss_points)
            notes.append(f"static calibration lost {loss_points:.2f} mIU points (> "
                         f"{cfg.qat_above_points:g}): quantisation-aware fine-tuning "
                         f"{qat['finetune']['steps_run']} steps, then calibrated again")
        self.files[name] = path
        self.checks[name] = parity.as_dict()
        self._row(name, path, params, parent=base, macs=parent_row["macs"],
                  sparsity=parent_row["sparsity"], notes=notes,
                  extra={"static_mIU_loss_points": loss_points, "qat": qat,
                         "finetune": None if qat is None else qat["finetune"]})

    def _quantize(self, folder: Path, name: str, model: Any, base: str, params: dict[str, Any],
                  reference: tuple[str, list[np.ndarray]] | None = None
                  ) -> tuple[Path, ParityReport]:
        """Quantise an FP32 ModelProto into ``folder/name.onnx``, checked against the FP32
        graph it was quantised from: ``base``'s, or ``reference`` = (what, scores on the parity
        frames) when that graph is another net (the QAT-fine-tuned copy of ``base``)."""
        from edgeseg.compress.int8 import quantize_int8

        quantized = quantize_int8(model, self.calib)
        add_compression_step(quantized, variant="int8", parameters=params,
                             parent_sha256=file_sha256(self.files[base]))
        what, scores = reference if reference is not None else (f"parent {base}", self.scores[base])

        def check(tmp: Path) -> ParityReport:
            return compare_scores(onnx_scores(ort_session(tmp), self.parity), scores, what)

        path = folder / f"{name}.onnx"
        parity = write_checked(quantized, path, check=check, max_rel_diff=None,
                               min_agreement=INT8_MIN_AGREEMENT)
        return path, parity

    def _qat(self, folder: Path, name: str, base: str, params: dict[str, Any], static_loss: float
             ) -> tuple[dict[str, Any], Path, ParityReport]:
        """Fine-tune a copy of ``base``'s torch net with simulated INT8 rounding, export its FP32
        weights to a temporary graph and quantise that (replacing the static graph)."""
        import tempfile

        import onnx

        from edgeseg.compress.qat import attach_fake_quant, detach_fake_quant

        net, profile = self.nets[base]
        student = copy.deepcopy(net)
        attach_fake_quant(student, len(self.names))
        # compute_levers off: the fake quantisation models INT8 rounding of float32 values.
        result = self._finetune(f"{name}-qat", student, profile, compute_levers=False)
        detach_fake_quant(student)
        with tempfile.TemporaryDirectory(prefix="edgeseg-qat-") as tmp:
            report = export_onnx(student, profile, Path(tmp) / "qat_fp32.onnx", opset=self.o.opset,
                                 verify=True, frames=self.parity, simplify=self.o.simplify,
                                 **self.o.extra_export_options)
            params["qat"] = True
            # The INT8 check is of the quantisation: against the FP32 net it quantised (the
            # QAT copy, whose weights moved), not the parent — a label-only QAT run drifts
            # from the parent (argmax agreement 0.889 on the thesis network) with an INT8 graph
            # as faithful to its own FP32 net as any. Its distance from the parent is the
            # guard's and the mIU's to report.
            own = onnx_scores(ort_session(report.path), self.parity)
            path, parity = self._quantize(folder, name, onnx.load(str(report.path)), base, params,
                                          reference=(f"its QAT-fine-tuned fp32 copy of {base}", own))
            versus_parent = compare_scores(own, self.scores[base], f"parent {base}")
        return {"static_mIU_loss_points": static_loss, "finetune": result.as_dict(),
                "fp32_copy_vs_parent": versus_parent.as_dict()}, path, parity

    def _ft_params(self, result: Any) -> dict[str, Any]:
        """The fine-tuning parameters recorded with a variant (budget, steps run, distillation)."""
        out: dict[str, Any] = {"finetune_steps": self.o.finetune_steps}
        if result is not None:
            out["finetune_steps_run"] = result.steps_run
            out["finetune_stop"] = result.stop_reason
            kd = self.profile.compress
            out["distillation"] = ({"weight": kd.distill_weight, "temperature": kd.distill_temperature}
                                   if self.teacher is not None else None)
        return out

    def _context(self) -> dict[str, Any]:
        from edgeseg.export.sources import checkpoint_name, dataset_command
        from edgeseg.reports.report import cpu_flags, environment_info

        data = {flag: dataset_command(folder) for flag, folder in (
            ("data", self.o.data_dir), ("calib", self.o.calib_dir), ("eval_data", self.o.eval_dir))
            if folder is not None}
        simd = sorted(f for f in cpu_flags() if f.startswith(("avx", "amx", "fma", "vnni")))
        return {"checkpoint": checkpoint_name(self.checkpoint, self.profile.name,
                                              sha256=self.checkpoint_sha),
                "checkpoint_sha256": self.checkpoint_sha, "data": data,
                "environment": {**environment_info(), "cpu_flags": simd},
                "profile": self.profile.name, "metrics_split": self.metrics_split,
                "parity_frames": self.parity_what, "latency_sizes": [list(s) for s in self.o.latency_sizes],
                "threads": self.o.threads, "repeats": self.o.repeats,
                "machine": f"{platform.machine()} {platform.processor() or ''}".strip() +
                           f", {os.cpu_count()} cores",
                "command": self.o.command, "macs_note": "FCN convolutions only (CRF excluded)"}


def measure_latency(manifest: dict[str, Any], folder: Path, *, threads: int, repeats: int,
                    openvino: bool) -> dict[str, Any]:
    """Fill every row's ``latency_ms`` (ONNX Runtime, OpenVINO) by ``interleaved_latency`` over
    the folder's graphs at the manifest's sizes; returns the manifest (changed in place)."""
    sizes = tuple(tuple(s) for s in manifest["context"]["latency_sizes"])
    paths = {row["variant"]: Path(folder) / row["file"] for row in manifest["variants"]}
    latency = interleaved_latency(paths, sizes, threads=threads, repeats=repeats, openvino=openvino)
    for row in manifest["variants"]:
        row["latency_ms"] = latency[row["variant"]]
    manifest["context"]["latency_method"] = (f"interleaved rounds over the {len(paths)} graphs, "
                                             f"median of {repeats} after a warm-up")
    if hasattr(os, "getloadavg"):
        manifest["context"]["load_average"] = [round(v, 2) for v in os.getloadavg()]
    annotate_tradeoffs(manifest)
    return manifest


def annotate_tradeoffs(manifest: dict[str, Any]) -> dict[str, Any]:
    """Add ``time_vs_macs`` (``edgeseg.export.pareto.time_against_macs``) and every row's
    ``pareto`` flags {engine: {size: bool}} to a measured manifest; returns it."""
    from edgeseg.export.pareto import ENGINES, pareto_flags, time_against_macs

    rows = manifest["variants"]
    sizes = [f"{w}x{h}" for w, h in manifest["context"]["latency_sizes"]]
    manifest["time_vs_macs"] = time_against_macs(rows, sizes)
    for row in rows:
        row["pareto"] = {}
    for engine in ENGINES:
        for size in sizes:
            for name, flag in pareto_flags(rows, engine, size).items():
                next(r for r in rows if r["variant"] == name)["pareto"].setdefault(engine, {})[size] = flag
    return manifest


def _stored_parameters(model: Any) -> int:
    """Elements of all initializers as stored (buckets, packed bits and values count as stored)."""
    return int(sum(int(np.prod(i.dims)) for i in model.graph.initializer))


def _hashed_layer_bytes(path: Path, specs: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Dense FP32 bytes vs stored bytes (buckets, hash constants, per-channel scale) per layer."""
    import onnx

    model = onnx.load(str(path))
    out = {}
    for layer, spec in specs.items():
        stored = sum(len(i.raw_data) or int(np.prod(i.dims)) * 8 for i in model.graph.initializer
                     if i.name.startswith(f"{layer}__hash"))
        dense = spec.size * 4
        out[layer] = {"dense_bytes": dense, "stored_bytes": stored, "ratio": dense / max(stored, 1)}
    return out


def _noise_frames(net: Any, profile: Profile, count: int) -> list[NetFrame]:
    """Seeded random inputs at the profile's resolution (only when no dataset is given)."""
    rng = np.random.default_rng(0)
    width, height = profile.data.resolution
    frames = []
    for k in range(max(1, count)):
        rgb = (rng.standard_normal((3, height, width)) * 50).astype(np.float32)
        depth = ((rng.standard_normal((net.depth_channels, height, width)) * 50).astype(np.float32)
                 if net.depth_channels else None)
        frames.append(NetFrame(f"noise{k}", rgb, depth, np.full((height, width), 255, np.uint8)))
    return frames


def finetune_fingerprint(name: str, checkpoint_sha: str, options: ExportOptions,
                         profile: Profile) -> str:
    """What a saved fine-tuning state of variant ``name`` must match to be resumed: the parent
    file, the data, the profile's compress section and the options that shape the variant
    (sparsity and its scope, filter fraction and rounding, hashing). ``finetune`` adds the
    step budget, learning rate, distillation and parameter shapes; options that only measure
    (evaluation frames, latency sizes) leave it unchanged."""
    shaping = {"prune": options.prune, "prune_scope": options.prune_scope,
               "structured": options.structured, "channel_multiple": options.channel_multiple,
               "hash_ratio": options.hash_ratio, "hash_layers": list(options.hash_layers)}
    return (f"{name} {checkpoint_sha} data={options.data_dir} "
            f"{json.dumps(_profile_compress(profile), sort_keys=True)} "
            f"{json.dumps(shaping, sort_keys=True)}")


def _profile_compress(profile: Profile) -> dict[str, Any]:
    from edgeseg.config.loader import section_to_dict

    return section_to_dict(profile.compress)
