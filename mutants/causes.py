"""The deliberate breaks of issue 25: for each cause of uncaught bugs it named, one break of
the behaviour and the test that must catch it. One process: each break is applied in memory
(the module's source with one substitution, executed into the module; or a wrapped global),
the test runs through ``pytest.main``, the break is undone. Nothing on disk changes, so this
runs beside nothing else and leaves the tree as it was. (An in-memory break does not reach a
name re-exported by a package ``__init__``, e.g. ``edgeseg.compress.sparsity_of``: such breaks
belong on disk, which is what ``mutants/run.py`` does.)

    python mutants/causes.py [--old-model RUN/model.pt --old-data DATA]

Prints one line per break: CAUGHT (the test failed) or MISSED, then runs the tests unbroken.
``--old-model``: a checkpoint of the previous fixture's recipe (40 steps, class-balanced), for
the degenerate-fixture check.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SEGMENTER = "tests/test_runtime_segmenter.py::"
PROFILE = "tests/test_profile_cli.py::"
COMPRESS = "tests/test_compress_graphs.py::"


def source_break(module: str, old: str, new: str) -> Callable[[], Callable[[], None]]:
    """A break replacing ``old`` by ``new`` once in ``module``'s source; returns its undo."""

    def apply() -> Callable[[], None]:
        mod = importlib.import_module(module)
        text = inspect.getsource(mod)
        if text.count(old) != 1:
            raise SystemExit(f"causes: expected {old!r} once in {module}, got {text.count(old)}")
        exec(compile(text.replace(old, new), mod.__file__, "exec"), mod.__dict__)
        return lambda: exec(compile(text, mod.__file__, "exec"), mod.__dict__)

    return apply


def global_break(module: str, name: str, wrap: Callable[[object], object]
                 ) -> Callable[[], Callable[[], None]]:
    """A break replacing the global ``name`` of ``module`` by ``wrap(original)``."""

    def apply() -> Callable[[], None]:
        mod = importlib.import_module(module)
        original = getattr(mod, name)
        setattr(mod, name, wrap(original))
        return lambda: setattr(mod, name, original)

    return apply


def _nearest_only(upsample):
    return lambda labels, size, **_: upsample(labels, size)


def _bf16_always(engine):
    return lambda path, threads, precision="auto": engine(path, threads, "bf16")


BREAKS = [
    ("self-referential parity: the export check compares ONNX scores with themselves",
     source_break("edgeseg.export.onnx_graph",
                  "onnx_scores(ort_session(tmp), list(frames)), reference, \"torch\")",
                  "onnx_scores(ort_session(tmp), list(frames)), "
                  "onnx_scores(ort_session(tmp), list(frames)), \"torch\")"),
     ["tests/test_export_onnx.py::test_the_export_check_catches_a_graph_that_differs_from_torch"]),
    ("wrongly packed pruned file: keep-bits packed big-endian",
     source_break("edgeseg.compress.magnitude", 'np.packbits(keep, bitorder="little")',
                  'np.packbits(keep, bitorder="big")'),
     [COMPRESS + "test_store_sparse_rebuilds_the_dense_tensor_exactly"]),
    ("hashed graph with wrong fc6/fc7 kernels: index hash uses the sign constant c",
     source_break("edgeseg.compress.hashing", 'node("Mul", ["i", "a"], f"{p}_ai")',
                  'node("Mul", ["i", "c"], f"{p}_ai")'),
     [COMPRESS + "test_hashed_graph_computes_the_hashed_kernel_in_onnx_runtime"]),
    ("hashing formula: the index hash's bucket count off by one",
     source_break("edgeseg.compress.hashing",
                  "index = ((spec.a * i + spec.b) % PRIME) % spec.buckets",
                  "index = ((spec.a * i + spec.b) % PRIME) % max(1, spec.buckets - 1)"),
     [COMPRESS + "test_hashed_conv_starts_at_the_least_squares_buckets_and_convolves_with_them"]),
    ("objects: ground frame with forward and left swapped",
     source_break("edgeseg.runtime.objects", "np.stack([forward, left, up])",
                  "np.stack([left, forward, up])"),
     [SEGMENTER + "test_objects_in_a_scene_built_in_the_ground_frame"]),
    ("objects: ground frame with left mirrored",
     source_break("edgeseg.runtime.objects", "left = np.cross(up, forward)",
                  "left = np.cross(forward, up)"),
     [SEGMENTER + "test_objects_in_a_scene_built_in_the_ground_frame"]),
    ("profile: thesis speed-up inverted",
     source_break("edgeseg.benchmarks.runtime_profile", '"speedup_total": THESIS_TOTAL_MS / total,',
                  '"speedup_total": total / THESIS_TOTAL_MS,'),
     [PROFILE + "test_profile_reports_stages_against_the_thesis"]),
    ("profile: the thesis constant itself wrong (the old test used it for its expectation)",
     source_break("edgeseg.benchmarks.runtime_profile", "THESIS_TOTAL_MS = 1170.0",
                  "THESIS_TOTAL_MS = 1000.0"),
     [PROFILE + "test_profile_reports_stages_against_the_thesis"]),
    ("profile: warm-up frames timed",
     source_break("edgeseg.benchmarks.runtime_profile",
                  "        if i >= warmup:\n            timings.append(result.timings_ms)\n            if",
                  "        if True:\n            timings.append(result.timings_ms)\n            if"),
     [PROFILE + "test_profile_reports_stages_against_the_thesis"]),
    ("profile: model size reported as the input size",
     source_break("edgeseg.benchmarks.runtime_profile",
                  '"model_size": [result.model_size[1], result.model_size[0]],',
                  '"model_size": [sample.size[1], sample.size[0]],'),
     [PROFILE + "test_profile_reports_stages_against_the_thesis"]),
    ("INT8 accuracy guard never warning",
     source_break("edgeseg.compress.int8", "return GuardResult(change, warnings)",
                  "return GuardResult(change, ())"),
     [COMPRESS + "test_accuracy_guard_warns_for_person_and_pallet_drops_over_two_points"]),
    ("every accuracy row marked Pareto",
     source_break("edgeseg.benchmarks.runtime_accuracy", "return [not any(", "return [True or not any("),
     [PROFILE + "test_pareto_flags_on_a_hand_made_front"]),
    ("Segmenter upsampling nearest instead of colour-guided",
     global_break("edgeseg.runtime.segmenter", "upsample_labels", _nearest_only),
     [SEGMENTER + "test_segmenter_upsamples_along_colour_edges_inside_model_cells"]),
    ("OpenVINO engine: bf16 for the in-graph CRF model (NaN scores)",
     # engines' name, not segmenter's: measured_engine imports it from there at each call.
     global_break("edgeseg.runtime.engines", "OpenVinoEngine", _bf16_always),
     [SEGMENTER + "test_openvino_auto_precision_runs_the_bundled_in_graph_crf_model"]),
]


def run_tests(tests: list[str]) -> int:
    """pytest.main on ``tests`` with the test modules imported afresh (they bind names of the
    modules under test at import)."""
    for name in [m for m in sys.modules if m == "tests" or m.startswith("tests.")]:
        del sys.modules[name]
    return int(pytest.main(["-x", "-q", "--no-header", "-p", "no:cacheprovider", *tests]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old-model", type=Path, help="a checkpoint of the old fixture recipe")
    parser.add_argument("--old-data", type=Path, help="its dataset")
    args = parser.parse_args(argv)
    results = []
    if args.old_model is not None:
        sys.path.insert(0, str(ROOT))
        from tests.test_export_variants import assert_learned

        try:
            assert_learned(args.old_model, args.old_data)
            results.append(("degenerate variants fixture (old recipe)", "MISSED", "assert_learned"))
        except AssertionError as err:
            results.append(("degenerate variants fixture (old recipe)", f"CAUGHT ({err})",
                            "tests/test_export_variants.py::tiny_trained (assert_learned)"))
    for cause, apply, tests in BREAKS:
        undo = apply()
        try:
            code = run_tests(tests)
        finally:
            undo()
        results.append((cause, "CAUGHT" if code == 1 else f"MISSED (pytest exit {code})",
                        " ".join(tests)))
    unbroken = run_tests(sorted({t for _, _, tests in BREAKS for t in tests}))
    print("\n" + "\n".join(f"{verdict}: {cause} → {tests}" for cause, verdict, tests in results))
    print(f"unbroken: pytest exit {unbroken} (0 = all of these tests pass)")
    return 0 if unbroken == 0 and all(v.startswith("CAUGHT") for _, v, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
