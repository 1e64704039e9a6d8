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
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from edgeseg.cli.main import main
from edgeseg.compress.hashing import PRIME, distinct_magnitudes, hash_indices, hash_layers, hash_spec
from edgeseg.compress.magnitude import cubic_schedule
from edgeseg.errors import ExportCheckError
from edgeseg.export.onnx_graph import write_checked
from edgeseg.export.parity import ParityReport
from edgeseg.export.provenance import compression_chain, file_sha256
from edgeseg.export.variants import ExportOptions, export_folder
from edgeseg.runtime.model_file import read_pipeline_metadata
from edgeseg.train.checkpoint import load_trained_net
from edgeseg.train.loop import RunSpec, train_run

from .train_data import make_dataset, tiny_rgbh_profile

SPARSITY, RATIO, HASH_K = 0.8, 0.5, 8.0
SIZES = ((96, 64),)


@pytest.fixture(scope="session")
def tiny_trained(tmp_path_factory) -> tuple[Path, Path]:
    """(checkpoint, dataset): the tiny RGB-H net with original fc6 + CRF, ~40 Adam steps
    (trained on one thread, so its weights do not depend on the machine's core count)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("export_variants")
    data = make_dataset(root / "data", frames=12)
    profile = tiny_rgbh_profile(
        "model.norm=batch", "train.optimizer=adam", "model.width_multiplier=0.0625",
        "model.score_scale_init=[10.0, 2.0, 2.0]", "train.stages=[rgbh, crf]",
        "train.rgbh.iterations=40", "train.rgbh.learning_rate=0.005", "train.crf.iterations=2",
        "train.accumulate_steps=1", "train.batch_size=2", "train.crop_size=[96, 64]",
        "augment.enabled=false", "crf.iterations_infer=2")
    try:
        model = train_run(RunSpec(profile=profile, data_dir=data, out_dir=root / "run",
                                  stages=("rgbh", "crf"), progress=False))
    finally:
        torch.set_num_threads(threads)  # the rest of the session keeps its threads
    return model, data


@pytest.fixture(scope="module")
def exported(tiny_trained, tmp_path_factory) -> tuple[Path, dict]:
    """Every variant of the tiny net in one folder, and its manifest."""
    model, data = tiny_trained
    out = tmp_path_factory.mktemp("variants") / "export"
    options = ExportOptions(variants=("fp32", "fc6-reduced", "pruned", "structured", "hashed", "int8"),
                            prune=SPARSITY, structured=RATIO, hash_ratio=HASH_K, calib_dir=data,
                            calib_frames=6, finetune_steps=2, data_dir=data, eval_frames=3,
                            parity_frames=2, latency_sizes=SIZES, repeats=1, openvino=False,
                            channel_multiple=1,  # the MAC test below counts exact halves
                            compress_overrides=("compress.qat_above_points=-1",),  # QAT always
                            simplify=False)  # onnxslim is half the time; the CLI test covers it
    manifest = export_folder(model, out, options, log=lambda _: None)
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
    # The index hash is the same universal hash the ONNX graph computes.
    spec = hash_spec((4, 3, 2, 2), 2.0, seed=5)
    index, sign = hash_indices(spec)
    i = np.arange(48)
    assert np.array_equal(index, ((spec.a * i + spec.b) % PRIME) % spec.buckets)
    assert set(np.unique(sign)) <= {-1.0, 1.0}


def test_int8_within_guard_and_smaller(exported):
    _, manifest = exported
    by_name = rows(manifest)
    for name, base in (("int8", "fp32"), ("fc6-reduced+int8", "fc6-reduced"),
                       ("structured+int8", "structured")):
        row = by_name[name]
        assert row["parent"] == base
        assert row["accuracy_guard"]["warnings"] == [], row["accuracy_guard"]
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


def test_finetuning_curves_distillation_and_tradeoffs_in_the_manifest(exported, tiny_trained):
    out, manifest = exported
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


def test_int8_quantisation_aware_fine_tuning_replaces_the_static_graph(exported):
    out, manifest = exported
    for name in ("int8", "fc6-reduced+int8", "structured+int8"):
        row = rows(manifest)[name]
        assert row["qat"]["finetune"]["steps_run"] == 2, name
        assert row["parameters"]["qat"] is True
        assert any("quantisation-aware" in note for note in row["notes"]), row["notes"]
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
