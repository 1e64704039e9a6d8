"""Accuracy against latency of the compressed variants, the mission's words (`make bench`,
marked ``perf``: not in the default run, not in CI).

One module fixture renders a synthetic dataset, exports the default model's variants
(structured pruning + INT8, 80 % magnitude pruning, INT8) with distillation and fine-tuning
until the validation loss stops falling, and measures every graph in one interleaved pass
(ONNX Runtime and OpenVINO, 1 thread, 320x180). The tests assert the goals of issue 23 as
ratios measured in that run: each "faster" variant is faster than its parent, structured
pruning's time follows its MACs, each variant's mIU loss is within its budget, the Pareto
flags and the accuracy guard agree with the numbers. The table (manifest.md) and the Pareto
plot (pareto.png) stay in ``$EDGESEG_BENCH_OUT`` (default bench_out/compression).

Budget and size: EDGESEG_BENCH_STEPS (fine-tuning budget per variant, default 600),
EDGESEG_BENCH_FRAMES (frames rendered, default 200), EDGESEG_BENCH_REPEATS (latency rounds,
default 21). A short budget measures the machinery, not the goals: the accuracy tests then fail.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytestmark = pytest.mark.perf

CHECKPOINT = Path(__file__).resolve().parent.parent / "edgeseg" / "pretrained" / "edge_rgbh_crf.pt"
SIZE = "320x180"
# Issue 23's goals for the default model: mIU points lost against the FP32 parent.
MIU_BUDGET_POINTS = {"int8": 0.5, "structured": 1.5, "structured+int8": 1.5, "pruned": 3.0}
MIN_SPEEDUP = {"structured+int8": 1.5}
MIN_TIME_PER_MAC = 0.8


def _env_int(name: str, default: int) -> int:
    return int(os.environ.get(name, default))


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> tuple[Path, dict]:
    from edgeseg.export.variants import ExportOptions, export_folder
    from edgeseg.synth.dataset_writer import SynthJob, generate_dataset
    from edgeseg.synth.scene_config import load_scene

    out = Path(os.environ.get("EDGESEG_BENCH_OUT", "bench_out/compression"))
    data = tmp_path_factory.mktemp("bench") / "data"
    generate_dataset(SynthJob(out_dir=data, frames=_env_int("EDGESEG_BENCH_FRAMES", 200), seed=0,
                              scene=load_scene("warehouse"), width=320, height=180), progress=False)
    steps = _env_int("EDGESEG_BENCH_STEPS", 600)
    options = ExportOptions(
        variants=("fp32", "structured", "pruned", "int8"), structured=0.3, prune=0.8,
        calib_dir=data, calib_frames=32, finetune_steps=steps, data_dir=data, eval_split="test",
        eval_frames=40, latency_sizes=((320, 180),), threads=1,
        # 21 rounds: with 9, the pass straight after the fine-tuning measured the same graphs
        # 10-30 % slower than a quiet re-timing and OpenVINO's time/MAC 0.77 against 0.80
        # (docs/export.md, "with the new exporter"); the rounds cost about 2 s.
        repeats=_env_int("EDGESEG_BENCH_REPEATS", 21), openvino=True, progress=True,
        # The bench's recipe whatever checkpoint is bundled: the 2026-12-20 one predated the
        # patience of 8 (it carried 3, which stopped the last structured round after 200 of
        # 668 steps on a noisy 20-frame validation loss: docs/export.md, "Stopping") and
        # edge_fast's min_filters of 32 ("Thin layers"); the 2026-12-25 one carries both.
        compress_overrides=("compress.patience=8", "compress.min_filters=32"),
        extra_export_options={"crf": "stage"},
        command=f"make bench (tests/test_perf_compression.py, EDGESEG_BENCH_STEPS={steps})")
    manifest = export_folder(CHECKPOINT, out, options, overwrite=True, log=print)
    return out, manifest


def rows(manifest: dict) -> dict[str, dict]:
    return {row["variant"]: row for row in manifest["variants"]}


def ms(row: dict, engine: str = "ort") -> float:
    return row["latency_ms"][engine][SIZE]


def test_table_and_pareto_plot_written(bench):
    out, _ = bench
    assert (out / "manifest.md").is_file() and (out / "pareto.png").stat().st_size > 0


@pytest.mark.parametrize(("fast", "parent"), [("structured", "fp32"), ("int8", "fp32"),
                                              ("structured+int8", "int8"),
                                              ("structured+int8", "structured")])
def test_faster_variants_are_faster_than_their_parents(bench, fast, parent):
    by_name = rows(bench[1])
    for engine in ("ort", "openvino"):
        assert ms(by_name[fast], engine) < ms(by_name[parent], engine), (engine, fast, parent)


def test_structured_int8_speedup_goal(bench):
    by_name = rows(bench[1])
    for name, goal in MIN_SPEEDUP.items():
        speedup = ms(by_name["fp32"]) / ms(by_name[name])
        assert speedup >= goal, f"{name}: {speedup:.2f}x faster than fp32 (goal {goal}x)"


@pytest.mark.parametrize("engine", ["ort", "openvino"])
@pytest.mark.parametrize("variant", ["structured", "structured+int8"])
def test_structured_time_follows_its_macs(bench, variant, engine):
    """structured against fp32, structured+int8 against int8: time ratio >= 0.8 x MAC ratio."""
    entry = bench[1]["time_vs_macs"][variant]
    follows = entry["follows"][engine][SIZE]
    assert follows >= MIN_TIME_PER_MAC, (f"{variant} on {engine}: speed-up "
                                         f"{entry['speedup'][engine][SIZE]:.2f} against "
                                         f"{entry['reference']} for a MAC ratio {entry['mac_ratio']:.2f}")


@pytest.mark.parametrize("variant", sorted(MIU_BUDGET_POINTS))
def test_variant_mIU_within_its_budget(bench, variant):
    by_name = rows(bench[1])
    lost = 100.0 * (by_name["fp32"]["metrics"]["mIU"] - by_name[variant]["metrics"]["mIU"])
    assert lost <= MIU_BUDGET_POINTS[variant], f"{variant}: −{lost:.2f} mIU points"


def test_pareto_flags_agree_with_the_measured_points(bench):
    points = {r["variant"]: (ms(r), r["metrics"]["mIU"]) for r in bench[1]["variants"]}
    for name, (t, miu) in points.items():
        dominated = any(t2 <= t and m2 >= miu and (t2 < t or m2 > miu)
                        for other, (t2, m2) in points.items() if other != name)
        assert rows(bench[1])[name]["pareto"]["ort"][SIZE] is (not dominated), name


def test_guard_flags_exactly_the_variants_losing_person_or_pallet(bench):
    by_name = rows(bench[1])
    for name, row in by_name.items():
        if row["parent"] is None:
            continue
        parent = by_name[row["parent"]]["metrics"]["IU"]
        child = row["metrics"]["IU"]
        over = [c for c in ("person", "pallet") if 100 * (parent[c] - child[c]) > 2.0]
        flagged = [w.split()[0] for w in row["accuracy_guard"]["warnings"]]
        assert flagged == over, name
