"""The torch-free CRF (edgeseg.runtime.crf): parity with the torch layer, the CI-sized check
against pydensecrf, and that the runtime still never imports torch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from edgeseg.benchmarks.crf_agreement import AgreementAccumulator
from edgeseg.config.model import CRFConfig
from edgeseg.errors import ConfigError, InputError
from edgeseg.model.crf import CRFRNN
from edgeseg.runtime.crf import CRFParameters, SeparableCRF
from edgeseg.scenes.frames import synthetic_frames


def _relative(x: np.ndarray) -> np.ndarray:
    return x - x[-1:]  # logits are defined up to a per-pixel constant


@pytest.mark.parametrize("size,downsample,use_height", [((90, 160), 4, False), ((37, 53), 3, True),
                                                        ((20, 24), 1, False)])
def test_runtime_matches_torch_layer(size: tuple[int, int], downsample: int, use_height: bool) -> None:
    h, w = size
    frame = synthetic_frames(count=1, width=w, height=h, seed=7)[0]
    cfg = CRFConfig(theta_alpha_px=80 * w / 960, theta_gamma_px=max(0.3, 3 * w / 960),
                    downsample=downsample, use_height=use_height)
    layer = CRFRNN(num_classes=6, config=cfg).eval()
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():  # trained-looking parameters, not the Potts initialisation
        layer.spatial_weight.add_(torch.rand(6, generator=g))
        layer.bilateral_weight.sub_(torch.rand(6, generator=g))
        layer.compatibility.add_(0.3 * torch.randn(6, 6, generator=g))
    height = np.linspace(0, 200, h * w, dtype=np.float32).reshape(h, w)
    with torch.no_grad():
        expected = layer(torch.from_numpy(frame.unary_logits)[None],
                         torch.from_numpy(frame.rgb).permute(2, 0, 1)[None].float(),
                         torch.from_numpy(height)[None, None] if use_height else None)[0].numpy()
    state = {k: v.detach().numpy() for k, v in layer.state_dict().items()}
    runtime = SeparableCRF(cfg, CRFParameters.from_state(state, prefix=""))
    args = (frame.unary_logits, frame.rgb, height if use_height else None)
    logits = runtime.refine_logits(*args)
    np.testing.assert_allclose(_relative(logits), _relative(expected), atol=2e-3)
    labels = runtime.refine_labels(*args)
    assert labels.dtype == np.uint8 and labels.shape == (h, w)
    assert (labels == expected.argmax(0)).mean() > 0.999


def test_runtime_bad_inputs() -> None:
    cfg = CRFConfig(downsample=2, use_height=True)
    crf = SeparableCRF(cfg, CRFParameters.initial(cfg, 3))
    unary, rgb = np.zeros((3, 10, 12), np.float32), np.zeros((10, 12, 3), np.uint8)
    with pytest.raises(InputError, match=r"rgb: expected \(10, 12, 3\) to match unary"):
        crf.refine_labels(unary, rgb[:9])
    with pytest.raises(InputError, match=r"unary: expected float32 \(3, H, W\)"):
        crf.refine_labels(unary[:2], rgb)
    with pytest.raises(InputError, match=r"height: crf.use_height expects \(10, 12\)"):
        crf.refine_labels(unary, rgb)
    with pytest.raises(ConfigError, match="runtime implements 'separable'"):
        SeparableCRF(CRFConfig(bilateral="exact"), CRFParameters.initial(cfg, 3))


def test_agreement_with_pydensecrf_on_small_frames() -> None:
    """CI-sized version of the benchmark: 3 frames at 320x180 (θ scaled by 1/3), grid 1/4.

    Measured: 0.91 of the pixels pydensecrf changes get its label; mIU gain recovered 0.99,
    trimap-band gain 0.90. The full-size figures come from ``python -m edgeseg.benchmarks.crf``.
    """
    pytest.importorskip("pydensecrf")
    from edgeseg.benchmarks.crf import pydensecrf_labels

    scale = 320 / 960
    cfg = CRFConfig(theta_alpha_px=80 * scale, theta_gamma_px=3 * scale, downsample=4)
    ours = SeparableCRF(cfg, CRFParameters.initial(cfg, 6))
    acc = AgreementAccumulator(6, band_px=20 * scale)
    for frame in synthetic_frames(count=3, width=320, height=180, seed=50):
        reference = pydensecrf_labels(frame.rgb, frame.unary_logits, cfg, 10)[0]
        acc.add(ours=ours.refine_labels(frame.unary_logits, frame.rgb), reference=reference,
                unary=frame.unary_logits.argmax(0).astype(np.uint8), truth=frame.labels)
    summary = acc.summary()
    assert summary["changed_pixels"] > 1000
    assert summary["changed_pixel_agreement"] >= 0.85
    assert summary["miou_reference"] > summary["miou_unary"] + 0.01
    assert summary["miou_gain_recovered"] >= 0.8
    assert summary["band_gain_recovered"] >= 0.8


def test_runtime_crf_does_not_import_torch() -> None:
    code = ("import sys, edgeseg.runtime, edgeseg.runtime.crf; "
            "bad = [m for m in ('torch', 'open3d', 'onnx') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
