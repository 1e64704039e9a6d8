"""Benchmark of our CRF against pydensecrf (Krähenbühl & Koltun's permutohedral dense CRF).

Both run in the same process on the same fixed, seeded set of synthetic warehouse frames with
FCN-like unaries (``edgeseg.scenes.frames``), with the same unaries, θ and weights
(pydensecrf's kernels are normalised, ours are normalised averages, so weights 3 and 4 mean
the same) and the same number of iterations. Times: pydensecrf ``inference`` (single thread,
as shipped), ours = ``edgeseg.runtime.crf.SeparableCRF.refine_labels`` (numpy/OpenCV, the
runtime path), median of ``repeats`` after a warm-up; the torch layer is timed once per frame
for reference. Figures: see ``edgeseg.benchmarks.crf_agreement``. Writes ``crf_benchmark.json``,
``crf_benchmark.md`` and ``crf_benchmark.png`` (one frame: image, truth, unary, pydensecrf,
ours).

Run: ``python -m edgeseg.benchmarks.crf --out DIR`` (needs the ``dev`` extra: pydensecrf2).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_png, atomic_write_text
from edgeseg.benchmarks.crf_agreement import AgreementAccumulator
from edgeseg.benchmarks.timing import median_seconds
from edgeseg.config.model import CRFConfig
from edgeseg.config.schema import Profile
from edgeseg.reports.report import environment_info, markdown_table, write_json
from edgeseg.runtime.crf import CRFParameters, SeparableCRF
from edgeseg.scenes.frames import NUM_CLASSES, synthetic_frames

# One colour per class (ground, pallet, person, forklift, marker, void) for the PNG.
PALETTE = np.array([[128, 128, 128], [160, 100, 40], [220, 40, 200], [250, 160, 0],
                    [255, 255, 0], [20, 20, 60]], np.uint8)


def pydensecrf_labels(rgb: np.ndarray, unary_logits: np.ndarray, config: CRFConfig,
                      iterations: int) -> tuple[np.ndarray, float, float]:
    """pydensecrf with our θ and weights: (labels uint8 (H, W), inference s, setup + inference s).

    Setup = unary and the two ``addPairwise*`` calls (they build the permutohedral lattice).
    """
    import pydensecrf.densecrf as dcrf

    setup_start = time.perf_counter()
    c, h, w = unary_logits.shape
    z = unary_logits - unary_logits.max(0, keepdims=True)
    neg_log_p = np.log(np.exp(z).sum(0, keepdims=True)) - z  # −log softmax
    crf = dcrf.DenseCRF2D(w, h, c)
    crf.setUnaryEnergy(np.ascontiguousarray(neg_log_p.reshape(c, -1), np.float32))
    crf.addPairwiseGaussian(sxy=config.theta_gamma_px, compat=config.spatial_weight_init)
    crf.addPairwiseBilateral(sxy=config.theta_alpha_px, srgb=config.theta_beta,
                             rgbim=np.ascontiguousarray(rgb), compat=config.bilateral_weight_init)
    start = time.perf_counter()
    q = np.asarray(crf.inference(iterations))
    end = time.perf_counter()
    return q.reshape(c, h, w).argmax(0).astype(np.uint8), end - start, end - setup_start


def _torch_seconds(config: CRFConfig, rgb: np.ndarray, unary: np.ndarray) -> float:
    import torch

    from edgeseg.model.crf import CRFRNN

    layer = CRFRNN(num_classes=unary.shape[0], config=config).eval()
    u = torch.from_numpy(unary)[None]
    image = torch.from_numpy(rgb).permute(2, 0, 1)[None].float()
    with torch.no_grad():
        layer(u, image)
        start = time.perf_counter()
        layer(u, image)
    return time.perf_counter() - start


def run_crf_benchmark(*, out_dir: Path, config: CRFConfig, frames: int = 8, width: int = 960,
                      height: int = 540, repeats: int = 5, seed: int = 0,
                      with_torch: bool = True) -> dict[str, Any]:
    """Run both CRFs on ``frames`` synthetic frames; write the reports; return the data."""
    config = dataclasses.replace(config, enabled=True)
    ours = SeparableCRF(config, CRFParameters.initial(config, NUM_CLASSES))
    acc = AgreementAccumulator(NUM_CLASSES)
    rows, per_frame = [], []
    preview = None
    from tqdm import tqdm

    for frame in tqdm(synthetic_frames(count=frames, width=width, height=height, seed=seed),
                      desc="crf benchmark", unit="frame"):
        reference, ref_s, ref_total_s = pydensecrf_labels(frame.rgb, frame.unary_logits, config,
                                             config.iterations_infer)
        labels, ours_s = median_seconds(lambda f=frame: ours.refine_labels(f.unary_logits, f.rgb),
                                         repeats)
        unary = frame.unary_logits.argmax(0).astype(np.uint8)
        agreement = acc.add(ours=labels, reference=reference, unary=unary, truth=frame.labels)
        torch_s = _torch_seconds(config, frame.rgb, frame.unary_logits) if with_torch else None
        per_frame.append({"name": frame.name, "pydensecrf_ms": ref_s * 1e3,
                          "pydensecrf_with_setup_ms": ref_total_s * 1e3, "ours_ms": ours_s * 1e3,
                          "torch_ms": torch_s * 1e3 if torch_s is not None else None,
                          "speedup": ref_s / ours_s, "changed_pixel_agreement": agreement})
        rows.append([frame.name, ref_s * 1e3, ours_s * 1e3,
                     f"{ref_s / ours_s:.1f}x", f"{agreement:.3f}"])
        if preview is None:
            preview = [frame.rgb, PALETTE[frame.labels], PALETTE[unary], PALETTE[reference],
                       PALETTE[labels]]
    summary = acc.summary()
    timing = {
        "pydensecrf_ms_median": statistics.median(f["pydensecrf_ms"] for f in per_frame),
        "pydensecrf_with_setup_ms_median": statistics.median(f["pydensecrf_with_setup_ms"]
                                                             for f in per_frame),
        "ours_ms_median": statistics.median(f["ours_ms"] for f in per_frame),
        "ours_ms_max": max(f["ours_ms"] for f in per_frame),
        "speedup_median": statistics.median(f["speedup"] for f in per_frame),
    }
    figures_torch = []
    if with_torch:
        timing["torch_layer_ms_median"] = statistics.median(f["torch_ms"] for f in per_frame)
        figures_torch = [["torch layer ms (one run, not the runtime path)",
                          timing["torch_layer_ms_median"]]]
    report = {"benchmark": "crf", "frames": frames, "size": [width, height],
              "iterations": config.iterations_infer, "repeats": repeats, "seed": seed,
              "config": dataclasses.asdict(config), "environment": environment_info(),
              "timing": timing, "agreement": summary, "per_frame": per_frame}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "crf_benchmark.json", report)
    table = markdown_table(["frame", "pydensecrf ms", "ours ms", "speed-up", "agreement (changed px)"],
                           rows)
    figures = markdown_table(["figure", "value"], [
        ["pydensecrf ms, inference (median)", timing["pydensecrf_ms_median"]],
        ["pydensecrf ms, with lattice setup (median)", timing["pydensecrf_with_setup_ms_median"]],
        ["ours ms (median / max)", f"{timing['ours_ms_median']:.1f} / {timing['ours_ms_max']:.1f}"],
        ["speed-up vs pydensecrf inference (median)", f"{timing['speedup_median']:.1f}x"],
        ["agreement on pixels pydensecrf changes", f"{summary['changed_pixel_agreement']:.3f}"],
        ["  worst frame", f"{summary['changed_pixel_agreement_min_frame']:.3f}"],
        ["mIoU unary / pydensecrf / ours", f"{summary['miou_unary']:.3f} / "
         f"{summary['miou_reference']:.3f} / {summary['miou_ours']:.3f}"],
        ["mIoU gain recovered", f"{summary['miou_gain_recovered']:.3f}"],
        ["trimap-band mIoU unary / pydensecrf / ours", f"{summary['band_miou_unary']:.3f} / "
         f"{summary['band_miou_reference']:.3f} / {summary['band_miou_ours']:.3f}"],
        ["trimap-band gain recovered", f"{summary['band_gain_recovered']:.3f}"],
        ["overall pixel agreement", f"{summary['overall_agreement']:.4f}"],
    ] + figures_torch)
    text = (f"# CRF benchmark\n\n{frames} synthetic frames {width}x{height}, {NUM_CLASSES} classes, "
            f"{config.iterations_infer} iterations, θα={config.theta_alpha_px}, "
            f"θβ={config.theta_beta}, θγ={config.theta_gamma_px}, weights "
            f"{config.spatial_weight_init}/{config.bilateral_weight_init}; ours: median of "
            f"{repeats} runs; {report['environment']['cpu']}, "
            f"{report['environment']['cpu_count']} cores.\n\n{figures}\n{table}")
    atomic_write_text(out_dir / "crf_benchmark.md", text)
    if preview is not None:
        from edgeseg.reports.visualize import side_by_side

        atomic_write_png(out_dir / "crf_benchmark.png", side_by_side(
            preview, ["image", "truth", "unary", "pydensecrf", "ours"]))
    print(figures + "\n" + table, end="")
    return report


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m edgeseg.benchmarks.crf --out DIR``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for JSON, Markdown, PNG")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-torch", action="store_true", help="skip timing the torch layer")
    args = parser.parse_args(argv)
    run_crf_benchmark(out_dir=args.out, config=Profile().crf, frames=args.frames, width=args.width,
                      height=args.height, repeats=args.repeats, seed=args.seed,
                      with_torch=not args.no_torch)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
