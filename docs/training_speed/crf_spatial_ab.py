"""The CRF's training step (forward + backward) with the spatial Gaussian as two depthwise
convolutions (the code before) and as banded-matrix products (edgeseg.model.crf now), and
the box filter as banded products too, interleaved in one process.

    python docs/training_speed/crf_spatial_ab.py [ROUNDS]

edge_dr's CRF, 4 crops of 256x144, random unaries and colours. Prints the largest output and
gradient differences against the first variant and the median milliseconds per variant.
"""

from __future__ import annotations

import statistics
import sys
import time

import torch
import torch.nn.functional as F

import edgeseg.model.crf as crf_module
from edgeseg.config.loader import load_profile
from edgeseg.model.builders import build_crf


def spatial_by_convolution(self: crf_module.CRFRNN, x: torch.Tensor) -> torch.Tensor:
    """The spatial Gaussian as it was: two depthwise convolutions, with or without a gradient."""
    n, c, h, w = x.shape
    taps = self.spatial_taps
    r = taps.numel() // 2
    y = F.conv2d(x.reshape(n * c, 1, h, w), taps.view(1, 1, 1, -1), padding=(0, r))
    return F.conv2d(y, taps.view(1, 1, -1, 1), padding=(r, 0)).reshape(n, c, h, w)


def box_by_products(x: torch.Tensor, radius: int) -> torch.Tensor:
    """The guided filter's box mean as banded products where a gradient is needed."""
    k = 2 * radius + 1
    x = F.pad(x, (radius,) * 4, mode="replicate")
    if not x.requires_grad:
        return F.avg_pool2d(x, k, stride=1)
    h, w = x.shape[-2] - 2 * radius, x.shape[-1] - 2 * radius

    def band(length: int) -> torch.Tensor:
        i, j = torch.arange(length + 2 * radius)[:, None], torch.arange(length)[None]
        return ((i >= j) & (i <= j + 2 * radius)).to(x.dtype)
    return (band(h).T @ (x @ band(w))) / (k * k)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    torch.set_num_threads(2)
    profile = load_profile("edge_dr")
    crf = build_crf(config=profile.crf, num_classes=6).train()
    generator = torch.Generator().manual_seed(0)
    n, h, w = 4, 144, 256
    unary = torch.randn(n, 6, h, w, generator=generator, requires_grad=True)
    image = torch.rand(n, 3, h, w, generator=generator) * 255
    height = torch.rand(n, 1, h, w, generator=generator) * 255 if profile.crf.use_height else None
    products, box = crf_module.CRFRNN._spatial, crf_module.box_filter
    variants = {"convolutions": (spatial_by_convolution, box),
                "banded products": (products, box),
                "banded products, box too": (products, box_by_products)}
    times: dict[str, list[float]] = {name: [] for name in variants}
    reference = None
    for round_ in range(rounds):
        for name, (spatial, box_filter) in variants.items():
            crf_module.CRFRNN._spatial, crf_module.box_filter = spatial, box_filter
            unary.grad = None
            start = time.perf_counter()
            out = crf(unary, image, height)
            out.backward(torch.ones_like(out))
            times[name].append(time.perf_counter() - start)
            if round_ == 0:
                if reference is None:
                    reference = (out.detach(), unary.grad.clone())
                else:
                    print(f"{name}: max output difference "
                          f"{(out.detach() - reference[0]).abs().max().item():.2e}, max gradient "
                          f"difference {(unary.grad - reference[1]).abs().max().item():.2e}")
    crf_module.CRFRNN._spatial, crf_module.box_filter = products, box
    for name, values in times.items():
        print(f"{name}: {statistics.median(values[2:]) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
