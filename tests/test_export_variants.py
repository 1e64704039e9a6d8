"""edgeseg export's compressed variants on a tiny trained RGB-H net (issue 11).

One session fixture trains the tiny thesis graph (original 7x7 fc6, BatchNorm, CRF) for a few
seconds on a 12-frame synthetic dataset; one module fixture exports every variant once. The
tests read that folder: parity per variant, achieved sparsity, hashed storage, INT8 within its
guard, fewer MACs after structured pruning, OpenCV DNN, provenance; plus the bad inputs.
Latency is measured in the manifest, never asserted.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from edgeseg.cli.main import main
from edgeseg.compress.hashing import distinct_magnitudes, hash_layers
from edgeseg.compress.magnitude import cubic_schedule
from edgeseg.errors import ExportCheckError
from edgeseg.export.onnx_graph import write_checked
from edgeseg.export.parity import ParityReport, load_net_frames, torch_scores
from edgeseg.export.provenance import compression_chain, file_sha256
from edgeseg.export.variants import ExportOptions, export_folder, finetune_fingerprint
from edgeseg.runtime.model_file import read_pipeline_metadata
from edgeseg.train.checkpoint import load_trained_net
from edgeseg.train.loop import RunSpec, train_run

from .train_data import make_dataset, tiny_rgbh_profile

SPARSITY, RATIO, HASH_K = 0.8, 0.5, 8.0
SIZES = ((96, 64),)


# The tiny net's recipe: 80 Adam steps without class balancing (the thesis's ground and void
# subsampling made 40 steps predict "pallet" on every validation pixel, so every variant agreed).
RECIPE = ("model.norm=batch", "train.optimizer=adam", "model.width_multiplier=0.0625",
          "model.score_scale_init=[10.0, 2.0, 2.0]", "train.stages=[rgbh, crf]",
          "train.rgbh.iterations=80", "train.rgbh.learning_rate=0.01", "train.crf.iterations=2",
          "train.accumulate_steps=1", "train.batch_size=2", "train.crop_size=[96, 64]",
          "augment.enabled=false", "crf.iterations_infer=2", "balance.method=none")
# What the fixture's inputs are made of: a change to any of these retrains it.
TRAINING_SOURCES = ("edgeseg", "profiles", "tests/train_data.py")
# The packages the export tests exercise (and mutation testing mutates): not part of the key.
NOT_TRAINING = ("edgeseg/runtime", "edgeseg/robot", "edgeseg/evaluation", "edgeseg/benchmarks",
                "edgeseg/cli", "edgeseg/reports", "edgeseg/pretrained")


def _training_key() -> str:
    """sha256 of the training code, profiles, recipe and torch version (the cache key)."""
    import hashlib

    root = Path(__file__).parent.parent
    digest = hashlib.sha256(f"{torch.__version__}|{RECIPE}".encode())
    for source in TRAINING_SOURCES:
        path = root / source
        for file in sorted(path.rglob("*") if path.is_dir() else [path]):
            rel = file.relative_to(root).as_posix()
            if file.suffix in (".py", ".yaml") and not rel.startswith(NOT_TRAINING):
                digest.update(rel.encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()[:16]


def _train_tiny(root: Path) -> None:
    """The 12-frame dataset and the tiny net (original 7x7 fc6, BatchNorm, CRF) under ``root``,
    trained on one thread so its weights do not depend on the machine's core count."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        data = make_dataset(root / "data", frames=12)
        train_run(RunSpec(profile=tiny_rgbh_profile(*RECIPE), data_dir=data, out_dir=root / "run",
                          stages=("rgbh", "crf"), progress=False))
    finally:
        torch.set_num_threads(threads)  # the rest of the session keeps its threads


@pytest.fixture(scope="session")
def tiny_trained(request, tmp_path_factory) -> tuple[Path, Path]:
    """(checkpoint, dataset): the tiny net, trained once (~10 s) and cached in pytest's cache
    folder under a key of its training code, so reruns (and mutation runs) reuse it.

    The net must have learned something, or every variant trivially agrees with it: on the
    validation frames it predicts at least two classes on ≥ 10 % of the pixels each, and more
    pixels right than the most frequent label covers.
    """
    import shutil

    store = getattr(request.config, "cache", None)  # None under -p no:cacheprovider
    cache = (store.mkdir("edgeseg-tiny-variants-net") if store is not None
             else tmp_path_factory.mktemp("tiny-variants-net"))
    root = cache / _training_key()
    model, data = root / "run" / "model.pt", root / "data"
    if not model.is_file():
        for old in cache.iterdir():
            shutil.rmtree(old, ignore_errors=True)
        partial = cache / f"partial-{os.getpid()}"
        shutil.rmtree(partial, ignore_errors=True)
        _train_tiny(partial)
        os.replace(partial, root)
    assert_learned(model, data)
    return model, data


def assert_learned(model: Path, data: Path) -> None:
    """The net's labels vary on the validation frames (≥ 2 classes on ≥ 10 % of the pixels each)
    and beat the most frequent label by 10 points of pixel accuracy."""
    net, profile, _ = load_trained_net(model)
    frames = load_net_frames(data, profile, split="val", max_frames=3)
    predicted = np.concatenate([s.argmax(0).ravel() for s in torch_scores(net, frames)])
    labels = np.concatenate([f.labels.ravel() for f in frames])
    shares = np.bincount(predicted, minlength=6) / predicted.size
    assert (shares >= 0.1).sum() >= 2, f"the tiny net's labels do not vary: {shares}"
    majority = np.bincount(labels[labels < 6]).max() / labels.size
    accuracy = float(np.mean(predicted == labels))
    assert accuracy > majority + 0.1, f"the tiny net learned nothing: {accuracy:.3f} vs {majority:.3f}"


def _all_variants(data: Path, finetune_steps: int) -> ExportOptions:
    """Every variant of the tiny net, small and fast: QAT always, no OpenVINO, no onnxslim
    (half the time; the CLI test covers it), channel_multiple 1 and min_filters 0 (the MAC test
    below counts exact halves)."""
    return ExportOptions(variants=("fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8"),
                         prune=SPARSITY, structured=RATIO, hash_ratio=HASH_K, calib_dir=data,
                         calib_frames=6, finetune_steps=finetune_steps, data_dir=data,
                         eval_frames=3, parity_frames=2, latency_sizes=SIZES, repeats=1,
                         openvino=False, channel_multiple=1,
                         compress_overrides=("compress.qat_above_points=-1", "compress.min_filters=0"),
                         simplify=False)


@pytest.fixture(scope="module")
def exported(tiny_trained, tmp_path_factory) -> tuple[Path, dict]:
    """Every variant of the tiny net in one folder, and its manifest. No fine-tuning, so every
    compressed variant has a torch reference the tests rebuild independently."""
    model, data = tiny_trained
    out = tmp_path_factory.mktemp("variants") / "export"
    manifest = export_folder(model, out, _all_variants(data, finetune_steps=0), log=lambda _: None)
    return out, manifest


@pytest.fixture(scope="module")
def exported_finetuned(tiny_trained, tmp_path_factory) -> tuple[Path, dict]:
    """The same export with 2 fine-tuning steps per variant (distilled, QAT always): the
    manifest's fine-tuning curves, teacher cache and QAT rows."""
    model, data = tiny_trained
    out = tmp_path_factory.mktemp("variants_ft") / "export"
    manifest = export_folder(model, out, _all_variants(data, finetune_steps=2), log=lambda _: None)
    return out, manifest


def rows(manifest: dict) -> dict[str, dict]:
    return {row["variant"]: row for row in manifest["variants"]}


def test_every_variant_written_checked_and_listed(exported):
    out, manifest = exported
    by_name = rows(manifest)
    assert set(by_name) == {"fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8",
                            "fc6-reduced+int8", "structured+int8"}
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert "| structured+int8 |" in (out / "manifest.md").read_text()
    for name, row in by_name.items():
        assert (out / row["file"]).is_file()
        check = row["export_check"]
        assert check["frames"] == 2
        if "int8" in name:
            assert check["argmax_agreement"] >= 0.9, name
        else:  # FP32 graphs match their own torch net on real frames
            assert check["max_abs_diff"] <= 1e-2 and check["argmax_agreement"] >= 0.999, name
        assert row["metrics"]["frames"] == 3 and 0.0 <= row["metrics"]["mIU"] <= 1.0
        assert row["latency_ms"]["ort"]["96x64"] > 0
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name]


def _ort(path: Path, frames) -> list[np.ndarray]:
    """(C, H, W) scores of each frame: ONNX Runtime running the file, nothing of edgeseg's."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return [session.run(["scores"], {"rgb": f.rgb[None], "depth": f.depth[None]})[0][0] for f in frames]


def _torch(net, frames) -> list[np.ndarray]:
    """(C, H, W) scores of each frame from a torch net in eval mode (its full forward)."""
    net.eval()
    with torch.no_grad():
        return [net(torch.from_numpy(f.rgb)[None], torch.from_numpy(f.depth)[None])[0].numpy()
                for f in frames]


def _agreement(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    return float(np.mean(np.concatenate([(x.argmax(0) == y.argmax(0)).ravel() for x, y in zip(a, b)])))


def _close(ours: list[np.ndarray], reference: list[np.ndarray]) -> bool:
    scale = max(1.0, max(float(np.abs(r).max()) for r in reference))
    return (max(float(np.abs(o - r).max()) for o, r in zip(ours, reference)) <= 1e-3 * scale
            and _agreement(ours, reference) >= 0.999)


def _pruned_reference(net, sparsity: float):
    """The parent with the smallest ``sparsity`` of all FCN Conv2d kernels zeroed (global rank,
    ties pruned): Han et al.'s rule, brute force over a sorted copy."""
    import copy

    net = copy.deepcopy(net)
    kernels = [m.weight for m in net.fcn.modules() if type(m) is torch.nn.Conv2d]
    magnitudes = np.sort(np.concatenate([k.detach().abs().numpy().ravel() for k in kernels]))
    threshold = magnitudes[int(np.floor(sparsity * magnitudes.size)) - 1]
    with torch.no_grad():
        for k in kernels:
            k.mul_((k.abs() > threshold).float())
    return net


def _hashed_reference(net, layers: dict):
    """The parent with fc6/fc7 replaced by HashedNets kernels rebuilt from the manifest's hash
    constants (Chen et al. 2015): w_i = bucket[((a i + b) mod P) mod B] · (1 − 2 (((c i + d)
    mod P) mod 2)), each bucket the least-squares fit mean(ξ · w) of the dense weights in it."""
    import copy

    net = copy.deepcopy(net)
    for name, spec in layers.items():
        conv = getattr(net.fcn.head, name)
        dense = conv.weight.detach().numpy().ravel().astype(np.float64)
        i = np.arange(dense.size, dtype=object)  # Python integers: no overflow to reason about
        index = np.array(((spec["a"] * i + spec["b"]) % spec["prime"]) % spec["buckets"], np.int64)
        sign = 1.0 - 2.0 * np.array(((spec["c"] * i + spec["d"]) % spec["prime"]) % 2, np.float64)
        sums = np.bincount(index, weights=sign * dense, minlength=spec["buckets"])
        counts = np.maximum(np.bincount(index, minlength=spec["buckets"]), 1)
        kernel = (sums / counts)[index] * sign
        with torch.no_grad():
            conv.weight.copy_(torch.from_numpy(kernel.reshape(spec["shape"])).float())
    return net


# Argmax agreement with the FP32 parent, both sides: a variant that must differ (it dropped
# weights) does, and one packed or hashed wrongly falls below the floor. Measured on the
# cached tiny net (3 validation frames, 80 % pruned, half the filters, 8x hashed, no
# fine-tuning): fc6-reduced 0.964, pruned 0.668, structured 0.933, hashed 0.964; INT8 children
# ≥ 0.93 of their parents, never identical.
PARENT_AGREEMENT = {"fc6-reduced": (0.8, 0.995), "pruned": (0.5, 0.95), "structured": (0.75, 0.99),
                    "hashed": (0.8, 0.995)}


def test_variants_match_independent_references_and_differ_from_the_parent(exported, tiny_trained):
    """Each graph, run by ONNX Runtime, against a torch net rebuilt here (not the exporter's
    own check): the checkpoint, its brute-force magnitude pruning, its HashedNets kernels from
    the manifest's constants, torch-pruning's filter removal, the fc6 decimation."""
    import copy

    from edgeseg.compress.fc6_reduce import reduce_fc6
    from edgeseg.compress.structured import prune_filters

    out, manifest = exported
    by_name = rows(manifest)
    net, profile, _ = load_trained_net(tiny_trained[0])
    frames = load_net_frames(tiny_trained[1], profile, split="val", max_frames=3)
    parent = _torch(net, frames)
    references = {
        "fp32": parent,
        "pruned": _torch(_pruned_reference(net, SPARSITY), frames),
        "hashed": _torch(_hashed_reference(net, by_name["hashed"]["parameters"]["layers"]), frames),
        "structured": _torch(prune_filters(copy.deepcopy(net), RATIO), frames),
        "fc6-reduced": _torch(reduce_fc6(net, profile)[0], frames),
    }
    scores = {name: _ort(out / row["file"], frames) for name, row in by_name.items()}
    for name, reference in references.items():
        assert _close(scores[name], reference), name
    for name, (low, high) in PARENT_AGREEMENT.items():
        agreement = _agreement(scores[name], parent)
        assert low <= agreement <= high, (name, agreement)
    for child, base in (("int8", "fp32"), ("fc6-reduced+int8", "fc6-reduced"),
                        ("structured+int8", "structured")):
        diff = max(float(np.abs(a - b).max()) for a, b in zip(scores[child], scores[base]))
        assert _agreement(scores[child], scores[base]) >= 0.9 and diff > 1e-3, (child, diff)
    # The manifest's own parity numbers describe these same graphs.
    assert by_name["pruned"]["parity_vs_parent"]["argmax_agreement"] == pytest.approx(
        _agreement(scores["pruned"][:2], scores["fp32"][:2]), abs=1e-9)


def test_static_class_dim_metadata_and_parent_hashes(exported):
    out, manifest = exported
    fp32_sha = file_sha256(out / "fp32.onnx")
    for row in manifest["variants"]:
        model = onnx.load(str(out / row["file"]))
        assert model.graph.output[0].type.tensor_type.shape.dim[1].dim_value == 6
        assert read_pipeline_metadata(out / row["file"]).class_names[1] == "pallet"
        chain = compression_chain(model)
        if row["variant"] == "fp32":
            assert chain == [] or chain[0]["parent_sha256"] is None
            continue
        parent_file = out / by_file(manifest, row["parent"])
        assert chain[-1]["parent_sha256"] == file_sha256(parent_file)
        if row["parent"] == "fp32":
            assert chain[-1]["parent_sha256"] == fp32_sha


def by_file(manifest: dict, variant: str) -> str:
    return rows(manifest)[variant]["file"]


def test_pruned_sparsity_and_smaller_file(exported):
    _, manifest = exported
    pruned, fp32 = rows(manifest)["pruned"], rows(manifest)["fp32"]
    assert abs(pruned["sparsity"] - SPARSITY) <= 0.005
    assert pruned["macs"] == fp32["macs"]  # size, not time
    # 80 % zeros stored as bits + values: the big kernels shrink to ~1/4.
    assert pruned["bytes"] < 0.5 * fp32["bytes"]


def test_hashed_layers_store_buckets_only(exported, tiny_trained):
    out, manifest = exported
    row = rows(manifest)["hashed"]
    for layer in ("fc6", "fc7"):
        info = row["hashed_layers"][layer]
        assert info["ratio"] >= 0.8 * HASH_K, (layer, info)
        spec = row["parameters"]["layers"][layer]
        assert spec["buckets"] == math.ceil(np.prod(spec["shape"]) / HASH_K)
    model = onnx.load(str(out / "hashed.onnx"))
    buckets = {i.name: i for i in model.graph.initializer if i.name.endswith("__hash_buckets")}
    assert sorted(buckets) == ["fc6__hash_buckets", "fc7__hash_buckets"]
    # The dense kernels are gone: no initializer has fc6's shape.
    fc6_shape = row["parameters"]["layers"]["fc6"]["shape"]
    assert not [i for i in model.graph.initializer if list(i.dims) == fc6_shape]


def test_hashed_torch_layers_hold_at_most_k_magnitudes(tiny_trained):
    net, _, _ = load_trained_net(tiny_trained[0])
    specs = hash_layers(net, HASH_K)
    counts = distinct_magnitudes(net)
    assert counts["fcn.head.fc6"] <= specs["fc6"].buckets
    assert counts["fcn.head.fc7"] <= specs["fc7"].buckets
    # The graph's hashing against Python integers: tests/test_compress_graphs.py.


def _iu(scores: list[np.ndarray], frames) -> dict[str, float | None]:
    """Per-class IU over the frames, None for a class neither labelled nor predicted."""
    names = ("ground", "pallet", "person", "forklift", "marker", "void")
    out: dict[str, float | None] = {}
    for k, name in enumerate(names):
        tp = fp = fn = 0
        for s, f in zip(scores, frames):
            predicted, labelled = s.argmax(0) == k, f.labels == k
            valid = f.labels != 255
            tp += int((predicted & labelled).sum())
            fp += int((predicted & ~labelled & valid).sum())
            fn += int((~predicted & labelled).sum())
        out[name] = tp / (tp + fp + fn) if tp + fp + fn else None
    return out


def test_int8_guard_from_independent_scores_and_smaller(exported, tiny_trained):
    out, manifest = exported
    by_name = rows(manifest)
    profile = load_trained_net(tiny_trained[0])[1]
    frames = load_net_frames(tiny_trained[1], profile, split="val", max_frames=3)
    for name, base in (("int8", "fp32"), ("fc6-reduced+int8", "fc6-reduced"),
                       ("structured+int8", "structured")):
        row = by_name[name]
        assert row["parent"] == base
        # The guard's input, recomputed here: per-class IU (TP / (TP + FP + FN), brute force)
        # of ONNX Runtime's argmax for child and parent on the evaluation frames.
        child_iu = _iu(_ort(out / row["file"], frames), frames)
        parent_iu = _iu(_ort(out / by_name[base]["file"], frames), frames)
        change = {c: 100 * (child_iu[c] - parent_iu[c]) for c in child_iu
                  if child_iu[c] is not None and parent_iu[c] is not None}
        guard = row["accuracy_guard"]
        assert guard["iu_change_points"] == pytest.approx(change, abs=1e-3)
        expected = [c for c in ("person", "pallet") if change.get(c, 0.0) < -2.0]
        assert [w.split()[0] for w in guard["warnings"]] == expected, guard
        # int8 kernels; the FP32 classifiers, biases and CRF weigh more in the thinner bases.
        assert row["bytes"] < (0.5 if base == "fp32" else 0.8) * by_name[base]["bytes"]


def test_structured_lowers_macs_and_reduced_fc6_too(exported):
    _, manifest = exported
    by_name = rows(manifest)
    # Half the filters of every layer: MACs fall to about a quarter.
    assert by_name["structured"]["macs"] < 0.4 * by_name["fp32"]["macs"]
    assert by_name["fc6-reduced"]["macs"] < by_name["fp32"]["macs"]
    assert by_name["fc6-reduced"]["mIU_before_finetune"] is not None


def test_fp32_graphs_run_in_opencv_or_name_the_op(exported):
    _, manifest = exported
    for row in manifest["variants"]:
        cv = row["opencv"]
        if "int8" in row["variant"]:
            assert cv is None
        elif row["variant"] == "fp32":
            assert cv["loads"] and cv["max_abs_diff_vs_ort"] < 1e-3
        else:
            assert (cv["loads"] and cv["argmax_agreement_vs_ort"] > 0.999) or cv["missing_ops"]


def test_finetuning_curves_distillation_and_tradeoffs_in_the_manifest(exported_finetuned,
                                                                       tiny_trained):
    out, manifest = exported_finetuned
    by_name = rows(manifest)
    # 2 steps of batch 2 per variant: the parent ran once per sample (4 samples) for the first
    # variant fine-tuned (fc6-reduced); structured, pruned, hashed read the same 4 from the cache.
    first = by_name["fc6-reduced"]["finetune"]
    assert first["steps_run"] == 2 and [c["step"] for c in first["curve"]] == [2]
    assert (first["distillation"]["teacher_runs"], first["distillation"]["teacher_cache_hits"]) == (4, 0)
    hashed = by_name["hashed"]["finetune"]["distillation"]
    assert (hashed["teacher_runs"], hashed["teacher_cache_hits"]) == (4, 12)
    assert by_name["structured"]["finetune"][0]["steps_run"] == 2
    # Time against MACs, and Pareto flags recomputed from the rows' own numbers.
    entry = manifest["time_vs_macs"]["structured"]
    assert entry["reference"] == "fp32"
    assert entry["mac_ratio"] == pytest.approx(by_name["fp32"]["macs"] / by_name["structured"]["macs"])
    size = "96x64"
    points = {n: (r["latency_ms"]["ort"][size], r["metrics"]["mIU"]) for n, r in by_name.items()}
    for name, (t, miu) in points.items():
        beaten = any(t2 <= t and m2 >= miu and (t2 < t or m2 > miu)
                     for other, (t2, m2) in points.items() if other != name)
        assert by_name[name]["pareto"]["ort"][size] is (not beaten), name
    assert (out / "pareto.png").stat().st_size > 0
    # Data named by the command that makes it, never by this machine's folders.
    command = "edgeseg synth --frames 12 --seed 3 --resolution 96x64 --split train=0.6,val=0.2,test=0.2"
    assert manifest["context"]["data"] == {"data": command, "calib": command}
    text = (out / "manifest.md").read_text()
    assert command in text and str(tiny_trained[1]) not in text and str(tiny_trained[0]) not in text


def test_int8_quantisation_aware_fine_tuning_replaces_the_static_graph(exported_finetuned):
    out, manifest = exported_finetuned
    for name in ("int8", "fc6-reduced+int8", "structured+int8"):
        row = rows(manifest)[name]
        assert row["qat"]["finetune"]["steps_run"] == 2, name
        assert row["parameters"]["qat"] is True
        assert any("quantisation-aware" in note for note in row["notes"]), row["notes"]
        # The INT8 check is against the FP32 net it quantised (the QAT copy, which moved);
        # the distance from the parent is reported beside it, not held to the INT8 limit.
        base = row["parent"]
        assert row["export_check"]["reference"] == f"its QAT-fine-tuned fp32 copy of {base}", name
        assert row["export_check"]["argmax_agreement"] >= 0.9
        assert row["parity_vs_parent"]["reference"] == f"parent {base}"
        assert row["qat"]["fp32_copy_vs_parent"]["reference"] == f"parent {base}"
        chain = compression_chain(onnx.load(str(out / row["file"])))
        assert chain[-1]["variant"] == "int8" and chain[-1]["parameters"]["qat"] is True


def test_cubic_schedule_rises_to_target():
    at = cubic_schedule(0.8, 100)
    values = [at(t) for t in range(0, 101)]
    assert values[0] == 0.0 and values[-1] == pytest.approx(0.8)
    assert all(b >= a for a, b in zip(values, values[1:]))


def test_failed_check_leaves_nothing(tmp_path, tiny_trained):
    net, _, _ = load_trained_net(tiny_trained[0])
    from edgeseg.export.onnx_graph import trace_onnx

    graph = trace_onnx(net)
    target = tmp_path / "bad.onnx"
    with pytest.raises(ExportCheckError, match="nothing written"):
        report = ParityReport(1.0, 0.5, 1, "torch", score_scale=20.0, max_prob_diff=0.5)
        write_checked(graph, target, check=lambda tmp: report)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_export_leaves_no_folder(tmp_path, tiny_trained):
    model, data = tiny_trained
    out = tmp_path / "export"

    def interrupt(message: str) -> None:
        if "wrote fp32.onnx" in message:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        export_folder(model, out, ExportOptions(variants=("fp32", "pruned"), eval_dir=data,
                                                latency_sizes=SIZES, repeats=1), log=interrupt)
    assert list(tmp_path.iterdir()) == []


def test_single_file_form_still_works(tmp_path, tiny_trained, capsys):
    model, data = tiny_trained
    out = tmp_path / "net.onnx"
    assert main(["export", "--model", str(model), "--out", str(out), "--data", str(data)]) == 0
    assert out.is_file() and "2 frame(s) of" in capsys.readouterr().out
    traced = onnx.load(str(out))
    assert len(traced.graph.node) < 600  # simplified (the tiny traced graph has ~900 nodes)
    assert main(["export", "--model", str(model), "--out", str(out)]) == 2  # exists


@pytest.mark.parametrize("extra, message", [
    (["--prune", "1.0"], "--prune: expected a sparsity in [0, 1)"),
    (["--prune", "-0.1"], "--prune: expected a sparsity in [0, 1)"),
    (["--hash-ratio", "0.5"], "--hash-ratio: expected a compression ratio ≥ 1"),
    (["--quantize", "int8"], "expected calibration data (--calib DATA)"),
    (["--structured", "1.5"], "--structured: expected a filter fraction"),
    (["--finetune-steps", "5"], "expected training data (--data DATA)"),
    (["--opset", "5"], "--opset: expected 13..20"),
    (["--opset", "99"], "--opset: expected 13..20"),
    (["--channel-multiple", "0"], "--channel-multiple: expected 1..256"),
    (["--set", "model.width_multiplier=1"], "--set: expected compress.KEY=VALUE"),
    (["--set", "compress.distill_weight=2"], "compress.distill_weight: expected a value in [0.0, 1.0]"),
])
def test_bad_options_one_line_exit_2(tmp_path, tiny_trained, capsys, extra, message):
    model, _ = tiny_trained
    code = main(["export", "--model", str(model), "--out", str(tmp_path / "dir"), *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "dir").exists()


def test_bad_paths_one_line_exit_2(tmp_path, tiny_trained, exported, capsys):
    model, _ = tiny_trained
    (tmp_path / "x.onnx").mkdir()
    cases = [
        (["--out", str(tmp_path / "x.onnx")], "got the folder"),
        (["--out", str(tmp_path / "y.onnx"), "--opset", "99"], "--opset: expected 13..20"),
        (["--out", str(exported[0])], "holding another export"),
    ]
    for extra, message in cases:
        code = main(["export", "--model", str(model), *extra])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, (extra, err)


def test_unrebuildable_checkpoint_exit_2(tmp_path, tiny_trained, capsys):
    payload = torch.load(tiny_trained[0], weights_only=True)
    payload["model"] = {k: v for k, v in payload["model"].items() if "fc6" not in k}
    broken = tmp_path / "broken.pt"
    torch.save(payload, broken)
    code = main(["export", "--model", str(broken), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "fc6" in err
    assert not (tmp_path / "out").exists()


def test_finetune_trains_in_place_and_pruning_holds_its_schedule(tiny_trained):
    """The export's fine-tuning (the fixture's export runs none): gradual pruning fine-tuned
    for 4 steps along the cubic schedule changes the kept weights, raises the sparsity step by
    step and ends at the exact target, the pruned weights still zero after the optimiser."""
    import copy

    from edgeseg.compress.finetune import finetune
    from edgeseg.compress.magnitude import magnitude_prune, prunable_weights, sparsity

    model, data = tiny_trained
    net, profile, _ = load_trained_net(model)
    before = copy.deepcopy(net.state_dict())
    seen, losses = [], []

    def run(after_step, steps, **options):  # the pruner's resumable state, stop_from_step
        result = finetune(net, profile, data, steps=steps, learning_rate=1e-3, **options,
                          after_step=lambda step: (after_step(step), seen.append(sparsity(net))))
        losses.extend(result.losses)
        return result

    # 4 steps: the cubic ramp over the first half (steps 1-2), then the target held.
    achieved, _ = magnitude_prune(net, 0.6, finetune=run, steps=4)
    assert len(losses) == 4 and all(np.isfinite(losses)) and not net.training
    assert abs(achieved - 0.6) < 0.005 and len(seen) == 4
    assert 0.0 < seen[0] < seen[1] <= 0.6 + 1e-9
    assert seen[1] == seen[2] == seen[3]
    for name, weight in prunable_weights(net):
        kept = weight != 0
        assert not torch.equal(weight[kept], before[name][kept]), name  # trained, not only masked
    assert not torch.equal(net.state_dict()["fcn.decoder.score_fr.bias"],
                           before["fcn.decoder.score_fr.bias"])


def test_a_saved_finetuning_state_is_resumed_only_by_the_same_variant_options():
    """A resumed export with another sparsity (same shapes: only the masks differ) must start
    afresh; options that only measure must not stop a resume."""
    from dataclasses import replace

    from edgeseg.config import load_profile

    profile = load_profile("tiny")
    base = ExportOptions(variants=("fp32", "pruned"), prune=0.8, data_dir=Path("data"))
    key = finetune_fingerprint("pruned", "abc", base, profile)
    assert key == finetune_fingerprint("pruned", "abc", replace(base, eval_frames=7,
                                                                latency_sizes=((64, 32),)), profile)
    for changed in (dict(prune=0.5), dict(prune_scope="layer"), dict(structured=0.3),
                    dict(channel_multiple=8), dict(hash_ratio=4.0), dict(hash_layers=("fc6",)),
                    dict(data_dir=Path("other"))):
        assert finetune_fingerprint("pruned", "abc", replace(base, **changed), profile) != key, changed
    assert finetune_fingerprint("pruned", "abd", base, profile) != key
    assert finetune_fingerprint("pruned", "abc", base, load_profile(
        "tiny", ["compress.min_filters=32"])) != key
