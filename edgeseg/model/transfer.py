"""Weight transfer between networks (thesis § 4.4.1 "Extensive Weight Transfer", § 4.5).

- ``transfer_classifier_weights``: "full weight transfer" from a model trained on other classes:
  every class-independent tensor copied, the class-indexed rows (classifiers, L2 scales,
  upsampling filters, CRF weights and compatibility) copied through a class map YAML;
  target classes without a source keep their random initialisation.
- ``transplant_rgb_to_rgbh``: stage 2 of the thesis's training: an RGB net's weights into the
  RGB-H net; the new height input column of each classifier initialised small.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import torch
import yaml

from edgeseg.errors import ConfigError, InputError
from edgeseg.model.net import SegmentationNet
from edgeseg.model.weights import _format

DEFAULT_CLASS_MAP = "voc_class_map.yaml"
# Tensors indexed by class: (name suffix, which dims are class dims).
CLASS_TENSORS = (
    ("score_fr.weight", (0,)), ("score_fr.bias", (0,)),
    ("score_pool4.weight", (0,)), ("score_pool4.bias", (0,)),
    ("score_pool3.weight", (0,)), ("score_pool3.bias", (0,)),
    ("upscore2.weight", (0, 1)), ("upscore_pool4.weight", (0, 1)), ("upscore8.weight", (0, 1)),
    ("upscore32.weight", (0, 1)),
    ("spatial_weight", (0,)), ("bilateral_weight", (0,)), ("compatibility", (0, 1)),
)
CLASSIFIERS = ("score_fr.weight", "score_pool4.weight", "score_pool3.weight")


@dataclass(frozen=True)
class ClassMap:
    """target class name → source class name, with the source model's class list."""

    source_classes: tuple[str, ...]
    mapping: dict[str, str]


def read_class_map(path: str | Path | None = None) -> ClassMap:
    """Read a class map YAML (``source_classes: [...]``, ``map: {target: source}``).

    None reads the bundled VOC map (person→person, void→background, pallet→diningtable,
    forklift→car).
    """
    if path is None:
        text = resources.files("edgeseg.model").joinpath(DEFAULT_CLASS_MAP).read_text()
        where = DEFAULT_CLASS_MAP
    else:
        if not Path(path).is_file():
            raise ConfigError(f"class map: expected a YAML file, got missing path {path}")
        text, where = Path(path).read_text(), str(path)
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or set(data) != {"source_classes", "map"}:
        raise ConfigError(f"{where}: expected keys ['map', 'source_classes'], got "
                          f"{sorted(data) if isinstance(data, dict) else type(data).__name__}")
    sources = tuple(str(s) for s in data["source_classes"])
    mapping = {str(k): str(v) for k, v in (data["map"] or {}).items()}
    unknown = sorted(v for v in mapping.values() if v not in sources)
    if unknown:
        raise ConfigError(f"{where}: map: expected source classes from source_classes, got {unknown}")
    return ClassMap(sources, mapping)


def _class_dims(key: str) -> tuple[int, ...] | None:
    parts = key.split(".")
    tail = ".".join(parts[-2:])  # module.param: "upscore_pool4.weight" is not "score_pool4.weight"
    for suffix, dims in CLASS_TENSORS:
        if tail == suffix or (len(parts) >= 2 and parts[-2] == "crf" and parts[-1] == suffix):
            return dims
    if ".norms." in key and key.endswith(".scale"):
        return (0,)
    return None


def transfer_classifier_weights(net: SegmentationNet, source: Mapping[str, torch.Tensor], *,
                                class_map: ClassMap, target_classes: Sequence[str]) -> dict[str, str]:
    """"Full weight transfer" into ``net`` (in place); returns {target: source} classes copied.

    source: state dict of the same architecture trained on ``class_map.source_classes``.
    Class-independent tensors must match in name and shape; any mismatch → ``InputError``
    listing the keys.
    """
    unknown = sorted(set(class_map.mapping) - set(target_classes))
    if unknown:
        raise ConfigError(f"class map: expected target classes from {list(target_classes)}, got "
                          f"{unknown}")
    n_src = len(class_map.source_classes)
    pairs = [(target_classes.index(t), class_map.source_classes.index(s))
             for t, s in class_map.mapping.items()]
    target = net.state_dict()
    missing = [k for k in target if k not in source]
    unexpected = [k for k in source if k not in target]
    bad = []
    for key, value in target.items():
        if key not in source:
            continue
        dims = _class_dims(key)
        want = list(value.shape)
        if dims is not None:
            for d in dims:
                want[d] = n_src
        if list(source[key].shape) != want:
            bad.append(f"{key}: expected {tuple(want)}, got {tuple(source[key].shape)}")
    if missing or unexpected or bad:
        raise InputError(f"full weight transfer: source does not match the network: missing "
                         f"[{_format(missing)}]; unexpected [{_format(unexpected)}]; shapes "
                         f"[{_format(bad)}]")
    with torch.no_grad():
        for key, value in target.items():
            src = source[key].to(value.dtype)
            dims = _class_dims(key)
            if dims is None:
                value.copy_(src)
                continue
            for t, s in pairs:
                if dims == (0,):
                    value[t] = src[s]
                else:
                    for t2, s2 in pairs:
                        value[t, t2] = src[s, s2]
    net.load_state_dict(target)
    return dict(class_map.mapping)


def transplant_rgb_to_rgbh(net: SegmentationNet, rgb_state: Mapping[str, torch.Tensor], *,
                           height_init_std: float = 1e-3, seed: int = 0) -> list[str]:
    """Copy an RGB net's weights into an RGB-H ``net``; returns the classifiers that grew.

    Every tensor is copied; the classifiers (score_fr, score_pool4, score_pool3) of the RGB-H
    net have one more input column, the height, set to N(0, height_init_std) so the
    transplanted net starts out as the RGB net.
    """
    if net.model_config.input != "rgb_h":
        raise ConfigError(f"transplant: expected an RGB-H net (model.input 'rgb_h'), got "
                          f"{net.model_config.input!r}")
    target = net.state_dict()
    generator = torch.Generator().manual_seed(seed)
    missing = [k for k in target if k not in rgb_state]
    unexpected = [k for k in rgb_state if k not in target]
    bad, grown = [], []
    for key, value in target.items():
        if key not in rgb_state:
            continue
        src = rgb_state[key]
        if key.endswith(CLASSIFIERS) and src.dim() == 4 and src.shape[1] + 1 == value.shape[1] \
                and src.shape[0] == value.shape[0]:
            grown.append(key)
        elif src.shape != value.shape:
            bad.append(f"{key}: expected {tuple(value.shape)}, got {tuple(src.shape)}")
    if missing or unexpected or bad:
        raise InputError(f"RGB→RGB-H transplant: missing [{_format(missing)}]; unexpected "
                         f"[{_format(unexpected)}]; shapes [{_format(bad)}]")
    with torch.no_grad():
        for key, value in target.items():
            src = rgb_state[key].to(value.dtype)
            if key in grown:
                value[:, :-1] = src
                value[:, -1:] = torch.randn(value[:, -1:].shape, generator=generator) * height_init_std
            else:
                value.copy_(src)
    net.load_state_dict(target)
    return grown
