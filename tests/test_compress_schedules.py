"""The schedules that fit each technique (issue 23): gradual magnitude pruning whose masks
are kept, iterative structured pruning with filter counts rounded to a kernel-friendly
multiple, quantisation-aware fine-tuning's simulated INT8 grid; and what the manifest reports
about them (time against MACs, Pareto flags, data named by the command that makes it).

Expected values are counted by hand (channel counts, kept weights, Pareto fronts of a
handful of points) or follow from the definition (an int8 grid, a dataset.yaml's job).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from edgeseg.compress.magnitude import MagnitudePruner, cubic_schedule, sparsity
from edgeseg.compress.qat import InputObserver, attach_fake_quant, detach_fake_quant, quantised_convs
from edgeseg.compress.structured import IterativeFilterPruner, filter_counts, round_channels
from edgeseg.export.pareto import pareto_flags, reference_of, time_against_macs
from edgeseg.export.sources import checkpoint_name, dataset_command
from edgeseg.model import build_model_from_profile

from .train_data import make_dataset, tiny_rgbh_profile


def tiny_net(*overrides: str) -> nn.Module:
    return build_model_from_profile(tiny_rgbh_profile("model.norm=batch", *overrides), seed=0)


def test_cubic_schedule_reaches_its_target_at_the_ramp_and_holds():
    at = cubic_schedule(0.8, 50, every=5)
    assert at(0) == 0.0
    assert at(7) == pytest.approx(0.8 * (1 - (1 - 5 / 50) ** 3))  # raised at step 5, not 7
    assert at(50) == at(120) == pytest.approx(0.8)


def test_gradual_masks_are_kept_when_the_sparsity_rises():
    net = tiny_net()
    pruner = MagnitudePruner(net)
    pruner.prune_to(0.5)
    pruned_before = {n: ~m for n, m in pruner.masks.items()}
    # An optimiser step moves every weight, the pruned ones too ...
    with torch.no_grad():
        for param in pruner.params.values():
            param.add_(torch.randn_like(param))
    pruner.prune_to(0.7)
    # ... but a weight once pruned stays pruned, and the count is the target's.
    for name, param in pruner.params.items():
        assert not param[pruned_before[name]].any(), name
    total = sum(p.numel() for p in pruner.params.values())
    assert sparsity(net) == pytest.approx(np.floor(0.7 * total) / total, abs=1e-9)
    state = pruner.state()
    fresh = MagnitudePruner(net)
    fresh.load_state(state)
    assert fresh.current == 0.7 and all(torch.equal(fresh.masks[n], m) for n, m in pruner.masks.items())


@pytest.mark.parametrize(("kept", "current", "multiple", "expected"), [
    (11, 16, 8, 8), (12, 16, 8, 16), (13, 16, 8, 16), (44, 64, 8, 48), (43, 64, 8, 40),
    (3, 16, 8, 8), (5, 16, 32, 16), (22, 32, 16, 16), (24, 32, 16, 32), (7, 8, 1, 7)])
def test_round_channels_to_the_nearest_multiple(kept, current, multiple, expected):
    assert round_channels(kept, current, multiple) == expected


def test_iterative_structured_pruning_keeps_the_scheduled_counts():
    net = tiny_net("model.width_multiplier=0.125")
    before = filter_counts(net)
    classes = 6
    pruner = IterativeFilterPruner(net, 0.5, rounds=2, channel_multiple=1, example_size=(64, 96))
    pruner.step()
    after_one = filter_counts(net)
    pruner.step()
    after_two = filter_counts(net)
    for name, c0 in before.items():
        if c0 == classes:  # the classifiers keep the class count
            assert after_two[name] == classes
            continue
        # Torch-Pruning's linear schedule: round k keeps int(C0 · (1 − 0.5 · k / 2)).
        assert after_one[name] == int(c0 * 0.75), name
        assert after_two[name] == int(c0 * 0.5), name
    with pytest.raises(Exception, match="at most 2 rounds"):
        pruner.step()
    scores = net.eval()(torch.zeros(1, 3, 64, 96), torch.zeros(1, 1, 64, 96))
    assert scores.shape == (1, classes, 64, 96)


def test_structured_pruning_rounds_counts_to_the_multiple():
    net = tiny_net("model.width_multiplier=0.125")
    before = filter_counts(net)
    IterativeFilterPruner(net, 0.3, rounds=1, channel_multiple=8, example_size=(64, 96)).step()
    after = filter_counts(net)
    for name, c0 in before.items():
        if c0 == 6:
            continue
        assert after[name] == round_channels(int(c0 * 0.7), c0, 8), name
        assert after[name] % 8 == 0 or after[name] == c0, name


def test_structured_pruning_leaves_layers_at_or_below_min_filters_whole():
    """Width 1/8: 8, 16, 32, 64 … filters. With min_filters 16 the 8- and 16-filter layers keep
    every filter; the wider ones lose their 30 % as without the floor; the net still runs."""
    net = tiny_net("model.width_multiplier=0.125")
    before = filter_counts(net)
    assert sorted(set(before.values()))[:3] == [6, 8, 16]
    IterativeFilterPruner(net, 0.3, rounds=1, channel_multiple=1, min_filters=16,
                          example_size=(64, 96)).step()
    after = filter_counts(net)
    for name, c0 in before.items():
        expected = c0 if c0 <= 16 else int(c0 * 0.7)
        assert after[name] == expected, (name, c0, after[name])
    assert any(c0 > 16 and after[n] < c0 for n, c0 in before.items())
    scores = net.eval()(torch.zeros(1, 3, 64, 96), torch.zeros(1, 1, 64, 96))
    assert scores.shape == (1, 6, 64, 96)
    with pytest.raises(Exception, match="min_filters"):
        IterativeFilterPruner(tiny_net(), 0.3, min_filters=-1, example_size=(64, 96))


def test_qat_rounds_weights_to_the_int8_grid_and_detaches_to_the_fp32_weights():
    net = tiny_net()
    convs = dict(quantised_convs(net, 6))
    original = {n: c.weight.detach().clone() for n, c in convs.items()}
    names = attach_fake_quant(net, 6)
    assert set(names) == set(convs) and names
    for name, conv in convs.items():
        w = conv.weight.detach()
        scale = original[name].abs().flatten(1).amax(1) / 127.0
        steps = w / scale.view(-1, *[1] * (w.dim() - 1))
        assert torch.allclose(steps, steps.round(), atol=1e-3), name
        assert steps.abs().max() <= 127.0 + 1e-3
    # The classifiers (into the class count) stay FP32, as in the INT8 graph.
    assert all(c.out_channels != 6 for c in convs.values())
    net.train()
    net(torch.randn(2, 3, 32, 48), torch.randn(2, 1, 32, 48)).sum().backward()
    conv = next(iter(convs.values()))
    assert conv.parametrizations.weight.original.grad.abs().sum() > 0  # straight through
    detach_fake_quant(net)
    for name, conv in dict(quantised_convs(net, 6)).items():
        assert type(conv) is nn.Conv2d and torch.equal(conv.weight.detach(), original[name])
        assert not hasattr(conv, "input_observer")


def test_input_observer_covers_zero_and_fake_quantises_to_256_levels():
    observer = InputObserver()
    x = torch.linspace(0.5, 3.0, 101)
    y = observer(x)
    assert float(observer.low) == 0.0 and float(observer.high) == 3.0
    scale = 3.0 / 255
    assert torch.allclose(y / scale, (y / scale).round(), atol=1e-4)
    assert float((y - x).abs().max()) <= scale / 2 + 1e-6


def test_time_against_macs_and_pareto_flags_by_hand():
    def row(name, macs, ms, miu):
        return {"variant": name, "macs": macs, "metrics": {"mIU": miu},
                "latency_ms": {"ort": {"8x8": ms}, "openvino": {"8x8": "not installed"}}}

    rows = [row("fp32", 100, 40.0, 0.80), row("structured", 50, 25.0, 0.78),
            row("int8", 100, 30.0, 0.80), row("structured+int8", 50, 20.0, 0.77),
            row("pruned", 100, 41.0, 0.70)]
    table = time_against_macs(rows, ["8x8"])
    assert reference_of("structured+int8") == "int8" and reference_of("fp32") is None
    assert table["structured"]["mac_ratio"] == 2.0
    assert table["structured"]["speedup"]["ort"]["8x8"] == pytest.approx(1.6)
    assert table["structured"]["follows"]["ort"]["8x8"] == pytest.approx(0.8)
    assert table["structured+int8"]["speedup"]["ort"]["8x8"] == pytest.approx(1.5)
    assert "openvino" not in table["structured"]["speedup"]
    # int8 (30 ms, 0.80) dominates fp32 (40 ms, 0.80) and pruned; the others trade off.
    assert pareto_flags(rows, "ort", "8x8") == {"fp32": False, "structured": True, "int8": True,
                                                "structured+int8": True, "pruned": False}


def test_data_and_networks_are_named_by_the_commands_that_build_them(tmp_path):
    data = make_dataset(tmp_path / "somewhere_on_this_machine", frames=3)
    assert dataset_command(data) == ("edgeseg synth --frames 3 --seed 3 --resolution 96x64 "
                                     "--split train=0.6,val=0.2,test=0.2")
    (tmp_path / "plain").mkdir()
    assert dataset_command(tmp_path / "plain") == "dataset folder 'plain' (not generated by edgeseg synth)"
    import edgeseg.pretrained

    bundled = Path(edgeseg.pretrained.__file__).parent / "edge_rgbh_crf.pt"
    assert checkpoint_name(bundled, "edge") == "edgeseg/pretrained/edge_rgbh_crf.pt (bundled)"
    name = checkpoint_name(tmp_path / "runs/x/model.pt", "thesis_cpu", {"stage": "crf"}, "ab" * 32)
    assert name == "the checkpoint of `edgeseg train --profile thesis_cpu`, stage crf, sha256 abababababab"
    assert str(tmp_path) not in name
