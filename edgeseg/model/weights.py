"""Loading weights safely, and importing a torchvision-format VGG16 (thesis § 4.4.1).

Files are read with ``torch.load(..., weights_only=True)`` (tensors and plain containers only,
no pickle code execution) or as ``.safetensors`` when that package is installed. Every load
that copies into a network checks keys and shapes and raises ``InputError`` listing the
mismatches instead of loading part of a model silently.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import torch
from torch import nn

from edgeseg.errors import InputError
from edgeseg.model.fcn import EarlyFusionFCN, FCN8s, LateFusionFCN
from edgeseg.model.net import SegmentationNet
from edgeseg.model.vgg import CONV_NAMES, TORCHVISION_CONV_INDEX, FullyConvHead, VGG16Features

StateDict = dict[str, torch.Tensor]


def load_state_dict_file(path: str | Path) -> StateDict:
    """Read a state dict (``.pt``/``.pth`` via weights_only torch.load, or ``.safetensors``).

    A checkpoint mapping with a ``"state_dict"`` or ``"model"`` entry is unwrapped; an edgeseg
    checkpoint with a weight average (``"ema"``, ``train.ema_decay``) gives the average, the
    weights its run validated and exported.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a weights file, got missing path {path}")
    if path.suffix == ".safetensors":
        try:
            from safetensors.torch import load_file
        except ImportError:
            raise InputError(f"{path}: expected the safetensors package to read it, got none "
                             "installed; pip install safetensors or save with torch.save") from None
        return dict(load_file(str(path)))
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # pickle errors come in many types
        raise InputError(f"{path}: expected a tensors-only torch file, got {err}") from None
    if isinstance(data, Mapping):
        for key in ("ema", "state_dict", "model"):
            if key in data and isinstance(data[key], Mapping):
                data = data[key]
                break
    if not isinstance(data, Mapping) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise InputError(f"{path}: expected a mapping of names to tensors, got {type(data).__name__}")
    return dict(data)


def _format(items: Iterable[str], limit: int = 12) -> str:
    items = sorted(items)
    head = ", ".join(items[:limit])
    return head + (f", … ({len(items) - limit} more)" if len(items) > limit else "")


def check_state_dict(expected: Mapping[str, torch.Tensor], given: Mapping[str, torch.Tensor],
                     *, what: str, allow_missing: bool = False,
                     allow_unexpected: bool = False) -> None:
    """Raise ``InputError`` listing missing / unexpected keys and shape mismatches."""
    missing = [k for k in expected if k not in given]
    unexpected = [k for k in given if k not in expected]
    shapes = [f"{k}: expected {tuple(expected[k].shape)}, got {tuple(given[k].shape)}"
              for k in expected if k in given and expected[k].shape != given[k].shape]
    problems = []
    if missing and not allow_missing:
        problems.append(f"missing keys [{_format(missing)}]")
    if unexpected and not allow_unexpected:
        problems.append(f"unexpected keys [{_format(unexpected)}]")
    if shapes:
        problems.append(f"shape mismatches [{_format(shapes)}]")
    if problems:
        raise InputError(f"{what}: " + "; ".join(problems))


def load_weights(net: nn.Module, state: Mapping[str, torch.Tensor], *, what: str = "weights") -> None:
    """Copy ``state`` into ``net`` after checking that keys and shapes match exactly."""
    check_state_dict(net.state_dict(), state, what=what)
    net.load_state_dict(dict(state), strict=True)


def _vgg_streams(net: SegmentationNet) -> list[tuple[VGG16Features, FullyConvHead]]:
    fcn = net.fcn
    if isinstance(fcn, FCN8s):
        return [(fcn.features, fcn.head)]
    if isinstance(fcn, EarlyFusionFCN):
        return [(fcn.rgb_features, fcn.rgb_head), (fcn.depth_features, fcn.depth_head)]
    if isinstance(fcn, LateFusionFCN):
        streams = [(fcn.rgb_net.features, fcn.rgb_net.head)]
        if isinstance(fcn.depth_net, FCN8s):
            streams.append((fcn.depth_net.features, fcn.depth_net.head))
        return streams
    raise InputError(f"expected a SegmentationNet with VGG16 streams, got {type(fcn).__name__}")


def vgg16_to_fcn_tensors(vgg: Mapping[str, torch.Tensor], *, fc_channels: int, fc6_kernel: int,
                         width_channels: Mapping[str, int] | None = None) -> StateDict:
    """torchvision VGG16 tensors → our names: ``conv1_1.weight`` …, ``fc6.weight`` (reshaped).

    classifier.0 (4096, 512·7·7) becomes fc6 (4096, 512, 7, 7), classifier.3 becomes fc7
    (4096, 4096, 1, 1); classifier.6 (ImageNet's 1000 classes) is not used. For the reduced
    3x3 x 1024 fc6 the convolutionalised layers are decimated (``decimate_fc``).
    """
    needed = [f"features.{TORCHVISION_CONV_INDEX[n]}.{p}" for n in CONV_NAMES for p in ("weight", "bias")]
    needed += [f"classifier.{i}.{p}" for i in (0, 3) for p in ("weight", "bias")]
    missing = [k for k in needed if k not in vgg]
    if missing:
        raise InputError(f"VGG16 state dict: expected torchvision keys, missing [{_format(missing)}]")
    out: StateDict = {}
    for name in CONV_NAMES:
        index = TORCHVISION_CONV_INDEX[name]
        out[f"{name}.weight"] = vgg[f"features.{index}.weight"]
        out[f"{name}.bias"] = vgg[f"features.{index}.bias"]
    fc6_w, fc7_w = vgg["classifier.0.weight"], vgg["classifier.3.weight"]
    c5 = out["conv5_3.weight"].shape[0]
    side = int(round((fc6_w.shape[1] / c5) ** 0.5))
    if side * side * c5 != fc6_w.shape[1]:
        raise InputError(f"VGG16 classifier.0.weight: expected (N, {c5}·k·k), got {tuple(fc6_w.shape)}")
    full = {"fc6.weight": fc6_w.reshape(fc6_w.shape[0], c5, side, side),
            "fc6.bias": vgg["classifier.0.bias"],
            "fc7.weight": fc7_w.reshape(fc7_w.shape[0], fc7_w.shape[1], 1, 1),
            "fc7.bias": vgg["classifier.3.bias"]}
    if fc6_kernel != side or fc_channels != fc6_w.shape[0]:
        full = decimate_fc(full, fc_channels=fc_channels, fc6_kernel=fc6_kernel)
    out.update(full)
    return out


def decimate_fc(fc: Mapping[str, torch.Tensor], *, fc_channels: int, fc6_kernel: int) -> StateDict:
    """Derive a reduced fc6/fc7 from trained ones by decimation (DeepLab-LargeFOV style).

    fc: ``fc6.weight`` (N, C, k, k), ``fc6.bias``, ``fc7.weight`` (N, N, 1, 1), ``fc7.bias``.
    Keeps every (N / fc_channels)-th filter and every ((k−1)/(fc6_kernel−1))-th tap: a 7x7 x
    4096 fc6 becomes 3x3 x 1024 with taps 0, 3, 6 (the same footprint at dilation 3), fc7's
    rows and columns follow. The result is a starting point for fine-tuning, not an equal net.
    """
    w6 = fc["fc6.weight"]
    n, k = w6.shape[0], w6.shape[-1]
    if n % fc_channels or (fc6_kernel > 1 and (k - 1) % (fc6_kernel - 1)) or fc6_kernel > k:
        raise InputError(f"decimate_fc: expected {fc_channels} to divide {n} filters and a "
                         f"{fc6_kernel}x{fc6_kernel} kernel to decimate {k}x{k}, got neither")
    step = n // fc_channels
    tap = (k - 1) // (fc6_kernel - 1) if fc6_kernel > 1 else 1
    taps = torch.arange(0, k, tap)[:fc6_kernel] if fc6_kernel > 1 else torch.tensor([k // 2])
    rows = torch.arange(0, n, step)
    return {"fc6.weight": w6[rows][:, :, taps][:, :, :, taps].clone(),
            "fc6.bias": fc["fc6.bias"][rows].clone(),
            "fc7.weight": fc["fc7.weight"][rows][:, rows].clone(),
            "fc7.bias": fc["fc7.bias"][rows].clone()}


def reduce_fc6_state(state: Mapping[str, torch.Tensor], *, fc_channels: int = 1024,
                     fc6_kernel: int = 3) -> StateDict:
    """A SegmentationNet state dict with every VGG16 stream's fc6/fc7 decimated
    (``decimate_fc``); what reads fc7 keeps the matching channels: ``score_fr`` input columns
    (plus the height column of RGB-H, both halves for early fusion) and fc7 L2 scales.

    Load the result into a net built with ``fc6: reduced`` (the export stage's reduced model).
    """
    out = dict(state)
    heads = sorted(k[: -len("fc6.weight")] for k in state if k.endswith("head.fc6.weight"))
    if not heads:
        raise InputError("reduce_fc6_state: expected VGG16 heads (keys '…head.fc6.weight'), got none")
    n = state[heads[0] + "fc6.weight"].shape[0]
    for prefix in heads:
        fc = {name: state[prefix + name] for name in ("fc6.weight", "fc6.bias", "fc7.weight", "fc7.bias")}
        for name, value in decimate_fc(fc, fc_channels=fc_channels, fc6_kernel=fc6_kernel).items():
            out[prefix + name] = value
    kept = torch.arange(0, n, n // fc_channels)
    for key, value in state.items():
        if key.endswith("decoder.score_fr.weight"):
            extra = value.shape[1] - n
            if extra == n:  # early fusion: [rgb fc7 | depth fc7]
                columns = torch.cat([kept, n + kept])
            else:  # plain (extra 0) or RGB-H (extra 1: the height column comes last)
                columns = torch.cat([kept, torch.arange(n, n + extra)])
            out[key] = value[:, columns].clone()
        elif ".fc7_norms." in key and value.shape == (n,):
            out[key] = value[kept].clone()
    return out


def load_vgg16_weights(net: SegmentationNet, path: str | Path) -> list[str]:
    """Copy a torchvision-format VGG16 state dict file into every VGG16 stream of ``net``.

    conv1_1 of a stream whose input has other than 3 channels is left as initialised. Returns
    the names of the parameters that were set.
    """
    streams = _vgg_streams(net)
    if any(features.batch_norm for features, _ in streams):
        raise InputError(f"VGG16 weights {path}: expected a net with model.norm 'none' (the "
                         f"torchvision VGG16 has no BatchNorm), got model.norm 'batch'")
    vgg = load_state_dict_file(path)
    loaded = []
    for features, head in streams:
        tensors = vgg16_to_fcn_tensors(vgg, fc_channels=head.out_channels,
                                       fc6_kernel=head.fc6.kernel_size[0])
        targets = {**{f"{n}.{p}": getattr(features, n) for n in CONV_NAMES for p in ("weight", "bias")},
                   "fc6.weight": head.fc6, "fc6.bias": head.fc6, "fc7.weight": head.fc7,
                   "fc7.bias": head.fc7}
        expected = {k: getattr(m, k.rsplit(".", 1)[1]) for k, m in targets.items()}
        if features.conv1_1.in_channels != tensors["conv1_1.weight"].shape[1]:
            expected.pop("conv1_1.weight")
            tensors.pop("conv1_1.weight")
        check_state_dict(expected, {k: tensors[k] for k in expected if k in tensors},
                         what=f"VGG16 weights {path} (net width: check model.width_multiplier)")
        with torch.no_grad():
            for key, param in expected.items():
                param.copy_(tensors[key])
                loaded.append(key)
    return loaded
