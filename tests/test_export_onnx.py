"""The whole model, CRF included, as one ONNX graph with dynamic height and width."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import torch

from edgeseg.config.loader import load_profile
from edgeseg.export.onnx_graph import export_onnx, verify_onnx, write_checked
from edgeseg.model import build_model_from_profile
from edgeseg.runtime.model_file import read_pipeline_metadata

FORBIDDEN_OPS = {"Col2Im", "Unfold"}


def test_fcn_plus_crf_exports_and_matches_torch_at_other_sizes(tmp_path: Path) -> None:
    profile = load_profile("net_i", ["model.width_multiplier=0.03125", "crf.iterations_infer=10"])
    torch.manual_seed(0)
    net = build_model_from_profile(profile).eval()
    path = export_onnx(net, profile, tmp_path / "net_i.onnx", example_size=(64, 96)).path
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    ops = {node.op_type for node in model.graph.node}
    assert not ops & FORBIDDEN_OPS and "MatMul" in ops and "Resize" in ops
    assert all(node.domain in ("", "ai.onnx") for node in model.graph.node)  # no custom ops
    g = torch.Generator().manual_seed(1)
    for h, w in ((37, 45), (81, 123)):
        rgb = torch.randn(1, 3, h, w, generator=g) * 50
        depth = torch.randn(1, 1, h, w, generator=g) * 50
        parity = verify_onnx(path, net, rgb, depth)
        assert parity.max_abs_diff < 1e-3, parity
        assert parity.argmax_agreement >= 0.999, parity
    meta = read_pipeline_metadata(path)
    assert meta.profile.crf == profile.crf and meta.class_names == profile.classes.names


def test_two_stream_net_exports(tmp_path: Path) -> None:
    profile = load_profile("net_e", ["model.width_multiplier=0.03125"])
    net = build_model_from_profile(profile).eval()
    path = export_onnx(net, profile, tmp_path / "net_e.onnx", example_size=(64, 64)).path
    parity = verify_onnx(path, net, torch.randn(1, 3, 45, 70) * 50, torch.randn(1, 3, 45, 70) * 50)
    assert parity.max_abs_diff < 1e-3 and parity.argmax_agreement >= 0.999


def test_the_export_check_catches_a_graph_that_differs_from_torch(tmp_path: Path) -> None:
    """A transform that shifts one class's classifier bias by 0.5 must fail the written file's
    check against torch (and leave nothing): a check comparing the graph with itself would not."""
    import numpy as np
    import pytest
    from onnx import numpy_helper

    from edgeseg.errors import ExportCheckError
    from edgeseg.export.parity import NetFrame

    profile = load_profile("tiny", ["model.width_multiplier=0.03125", "model.norm=none", "crf.enabled=false",
                                    "model.input=rgb_h", "model.fusion=early", "encoding.channels=h"])
    torch.manual_seed(0)
    net = build_model_from_profile(profile).eval()
    rng = np.random.default_rng(0)
    frames = [NetFrame("noise", (rng.standard_normal((3, 48, 64)) * 50).astype(np.float32),
                       (rng.standard_normal((1, 48, 64)) * 50).astype(np.float32),
                       np.zeros((48, 64), np.uint8))]

    def shift_bias(model):
        bias = next(i for i in model.graph.initializer if i.name.endswith("score_fr.bias"))
        values = numpy_helper.to_array(bias).copy()
        values[1] += 0.5
        bias.CopyFrom(numpy_helper.from_array(values, bias.name))
        return model

    def shift_all(model):  # every score by 5: the argmax stays, |Δ| / score scale exceeds 1e-2
        from onnx import helper

        last = next(n for n in model.graph.node if "scores" in n.output)
        last.output[list(last.output).index("scores")] = "scores_unshifted"
        model.graph.initializer.append(numpy_helper.from_array(np.array(5.0, np.float32), "shift"))
        model.graph.node.append(helper.make_node("Add", ["scores_unshifted", "shift"], ["scores"]))
        return model

    target = tmp_path / "shifted.onnx"
    with pytest.raises(ExportCheckError, match="expected ONNX Runtime to match torch"):
        export_onnx(net, profile, target, verify=True, frames=frames, transform=shift_bias)
    with pytest.raises(ExportCheckError, match=r"agreement 1\.00000"):
        export_onnx(net, profile, target, verify=True, frames=frames, transform=shift_all)
    assert list(tmp_path.iterdir()) == []


def test_the_parity_report_catches_every_difference_of_a_hand_made_pair() -> None:
    """compare_scores on two frames of different sizes whose answer is worked out by hand:
    |Δ| 2.5 (frame 1), scale 4 (frame 2), 4 of 5 pixels agree, and the softmax of two classes
    is the logistic function of the score difference."""
    import math

    import numpy as np
    import pytest

    from edgeseg.errors import InputError
    from edgeseg.export.parity import ParityReport, compare_scores

    ref = [np.array([[[2.0, 0.0, -1.0]], [[0.0, 1.0, 3.0]]], np.float32),  # (2, 1, 3): 0, 1, 1
           np.array([[[0.0], [4.0]], [[1.0], [0.0]]], np.float32)]  # (2, 2, 1): 1, 0
    ours = [np.array([[[2.0, 0.5, 1.0]], [[0.0, 1.0, 0.5]]], np.float32),  # 0, 1, 0
            np.array([[[0.0], [4.0]], [[1.0], [-1.0]]], np.float32)]  # 1, 0
    report = compare_scores(ours, ref, "hand")

    def p0(s0: float, s1: float) -> float:  # softmax probability of class 0 of two
        return 1.0 / (1.0 + math.exp(s1 - s0))

    assert report.max_abs_diff == 2.5 and report.score_scale == 4.0 and report.max_rel_diff == 0.625
    assert report.argmax_agreement == pytest.approx(4 / 5) and report.frames == 2
    assert report.max_prob_diff == pytest.approx(p0(1.0, 0.5) - p0(-1.0, 3.0), abs=1e-6)
    assert report.as_dict() == {"max_abs_diff": 2.5, "max_rel_diff": 0.625, "score_scale": 4.0,
                                "max_prob_diff": report.max_prob_diff,
                                "argmax_agreement": report.argmax_agreement, "frames": 2,
                                "reference": "hand"}
    # Agreement is symmetric: the disagreeing pixel (0 against 1) counts the same either way.
    assert compare_scores(ref, ours, "hand").argmax_agreement == pytest.approx(4 / 5)
    same = compare_scores(ref[:1], ref[:1], "itself")
    assert (same.max_abs_diff, same.max_prob_diff, same.argmax_agreement) == (0.0, 0.0, 1.0)
    # a scale below 1 counts as 1: near-zero logits are compared absolutely, zero divides nothing
    for scale, rel in ((0.0, 0.75), (0.5, 0.75), (1.5, 0.5)):
        assert ParityReport(0.75, 1.0, 1, "x", score_scale=scale, max_prob_diff=0.0).max_rel_diff == rel
    for short, long in ((ours[:1], ref), (ours, ref[:1]), ([], [])):
        with pytest.raises(InputError, match=f"score maps .*, got {len(short)} and {len(long)}"):
            compare_scores(short, long, "hand")


def _identity_graph() -> onnx.ModelProto:
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "identity", [x], [y])
    return helper.make_model(graph, opset_imports=[helper.make_operatorsetid("", 17)])


def test_the_written_file_check_catches_reports_outside_its_limits_only(tmp_path: Path) -> None:
    """write_checked on hand-made reports: exactly at both limits is written (≤ and ≥), a hair
    beyond either is refused with both limits named, ``max_rel_diff=None`` ignores any drift."""
    import pytest

    from edgeseg.errors import ExportCheckError
    from edgeseg.export.onnx_graph import write_checked
    from edgeseg.export.parity import ParityReport

    model = _identity_graph()
    target = tmp_path / "ok.onnx"
    seen = []

    def check_of(report: ParityReport):
        def check(tmp: Path) -> ParityReport:
            assert tmp.parent == tmp_path and tmp != target  # a temporary name beside the target
            seen.append(onnx.load(str(tmp)).graph.node[0].op_type)
            return report

        return check

    # max_rel_diff = 0.375 / max(1.5, 1) = 0.25, agreement 0.75: both exactly at their limits
    at_limits = ParityReport(0.375, 0.75, 2, "hand", score_scale=1.5, max_prob_diff=0.1)
    assert write_checked(model, target, check=check_of(at_limits), max_rel_diff=0.25,
                         min_agreement=0.75) is at_limits
    assert seen == ["Identity"] and onnx.load(str(target)).graph.node[0].op_type == "Identity"
    drifting = ParityReport(1e3, 1.0, 1, "hand", score_scale=1.0, max_prob_diff=1.0)  # agreement > limit
    assert write_checked(model, tmp_path / "any_drift.onnx", check=check_of(drifting),
                         max_rel_diff=None, min_agreement=0.75) is drifting
    inside = ParityReport(0.1, 1.0, 1, "hand", score_scale=4.0, max_prob_diff=0.0)  # 0.025, 1.0
    assert write_checked(model, tmp_path / "inside.onnx", check=check_of(inside), max_rel_diff=0.25,
                         min_agreement=0.75) is inside
    assert write_checked(model, tmp_path / "unchecked.onnx", check=None) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["any_drift.onnx", "inside.onnx", "ok.onnx",
                                                          "unchecked.onnx"]

    too_far = ParityReport(0.376, 0.75, 2, "hand", score_scale=1.5, max_prob_diff=0.1)
    too_few = ParityReport(0.375, 0.7499, 2, "hand", score_scale=1.5, max_prob_diff=0.1)
    for report in (too_far, too_few):
        with pytest.raises(ExportCheckError, match=r"^bad\.onnx: expected ONNX Runtime to match hand "
                           r"\(\|Δ\| ≤ 0\.25 of the score scale, argmax agreement ≥ 0\.75\), got max "
                           r"\|Δ\| 0\.37\d = 2\.5\de-01 of the scale 1\.5, agreement 0\.7(5000|4990) on 2 "
                           r"frame\(s\); nothing written$"):
            write_checked(model, tmp_path / "bad.onnx", check=check_of(report), max_rel_diff=0.25,
                          min_agreement=0.75)
    with pytest.raises(ExportCheckError, match=r"match hand \(argmax agreement ≥ 0\.75\), got"):
        write_checked(model, tmp_path / "bad.onnx", check=check_of(too_few), max_rel_diff=None,
                      min_agreement=0.75)
    assert not (tmp_path / "bad.onnx").exists()

    # the full check infers shapes: Add of static [2] and [3] passes onnx's basic check only
    from onnx import TensorProto, helper

    x, y = (helper.make_tensor_value_info(n, TensorProto.FLOAT, [d]) for n, d in (("x", 2), ("y", 3)))
    mismatched = helper.make_model(
        helper.make_graph([helper.make_node("Add", ["x", "y"], ["z"])], "add", [x, y],
                          [helper.make_tensor_value_info("z", TensorProto.FLOAT, [2])]),
        opset_imports=[helper.make_operatorsetid("", 17)])
    onnx.checker.check_model(mismatched)
    with pytest.raises(Exception, match="Incompatible dimensions"):
        write_checked(mismatched, tmp_path / "mismatched.onnx", check=None)
    assert not (tmp_path / "mismatched.onnx").exists()


def test_export_options_place_the_crf_and_store_the_train_camera(tmp_path: Path) -> None:
    """A net with a CRF exported three ways, each read back from the file: "graph" keeps the
    CRF (graph and metadata) and stores the profile's camera (warehouse scene: Kinect v2,
    fx = fy = 1081.37 px at 1920x1080, scaled to tiny's 160x90); "none" is the FCN alone
    (ONNX Runtime matches torch's forward_fcn, not the CRF's forward) with the CRF off in the
    stored profile and a given camera kept; "stage" stores the trained CRF, and no camera
    with scale_stage=False. Without a CRF, "stage" is refused and "graph" becomes "none"."""
    import pytest

    from edgeseg.errors import InputError
    from edgeseg.runtime.model_file import TrainCamera

    overrides = ["model.width_multiplier=0.03125", "model.norm=none", "model.input=rgb_h",
                 "model.fusion=early", "encoding.channels=h", "crf.iterations_infer=1"]
    profile = load_profile("tiny", overrides)
    torch.manual_seed(0)
    net = build_model_from_profile(profile).eval()
    with torch.no_grad():  # "trained": not the −I a fresh CRF starts from
        net.crf.compatibility.add_(torch.arange(36.0).reshape(6, 6) / 64)
    g = torch.Generator().manual_seed(2)
    rgb, depth = torch.randn(1, 3, 40, 56, generator=g) * 50, torch.randn(1, 1, 40, 56, generator=g) * 50

    graph_path = export_onnx(net, profile, tmp_path / "graph.onnx").path
    assert [(o.domain, o.version) for o in onnx.load(str(graph_path)).opset_import] == [("", 17)]
    graph = read_pipeline_metadata(graph_path)
    assert graph.crf.placement == "graph" and graph.profile.crf.enabled
    scale = 1081.37 / 12  # 160 / 1920 = 90 / 1080
    camera = graph.train_camera
    assert (camera.width, camera.height) == (160, 90)
    assert camera.fx == pytest.approx(scale) and camera.fy == pytest.approx(scale)
    # The CRF is in the "graph" file: ONNX Runtime matches torch's full forward, not the FCN's.
    full = verify_onnx(graph_path, net, rgb, depth, crf="graph")
    assert full.max_abs_diff < 1e-3 and full.argmax_agreement >= 0.999, full
    assert verify_onnx(graph_path, net, rgb, depth, crf="none").max_abs_diff > 1e-2
    # The options are keyword-only: a stray positional argument is an error, not an option.
    with pytest.raises(TypeError):
        export_onnx(net, profile, tmp_path / "positional.onnx", (64, 96))
    with pytest.raises(TypeError):
        write_checked(onnx.load(str(graph_path)), tmp_path / "positional.onnx", None)

    given = TrainCamera(50.0, 60.0, 64, 48)
    path = export_onnx(net, profile, tmp_path / "none.onnx", crf="none", train_camera=given).path
    none = read_pipeline_metadata(path)
    assert none.crf.placement == "none" and not none.profile.crf.enabled and none.train_camera == given
    fcn = verify_onnx(path, net, rgb, depth, crf="none")
    assert fcn.max_abs_diff < 1e-3 and fcn.argmax_agreement >= 0.999, fcn
    assert verify_onnx(path, net, rgb, depth, crf="graph").max_abs_diff > 1e-2  # the CRF is not in it

    stage = read_pipeline_metadata(export_onnx(net, profile, tmp_path / "stage.onnx", crf="stage",
                                               scale_stage=False).path)
    assert stage.crf.placement == "stage" and stage.profile.crf.enabled and stage.train_camera is None
    expected = np.arange(36.0).reshape(6, 6) / 64 - np.eye(6)
    assert np.allclose(stage.crf.parameters.compatibility, expected)

    plain_profile = load_profile("tiny", overrides + ["crf.enabled=false"])
    plain = build_model_from_profile(plain_profile).eval()
    with pytest.raises(InputError, match="crf 'stage': expected a net with a CRF"):
        export_onnx(plain, plain_profile, tmp_path / "refused.onnx", crf="stage")
    assert read_pipeline_metadata(export_onnx(plain, plain_profile, tmp_path / "plain.onnx").path
                                  ).crf.placement == "none"


def test_the_graph_feed_catches_missing_and_extra_inputs(tmp_path: Path) -> None:
    """Hand-built graphs run by ONNX Runtime: ``scores = rgb`` and ``scores = rgb + depth``
    (depth broadcast over the 3 channels), so onnx_scores must return the frame's own numbers;
    a frame whose depth the graph lacks, or lacks the depth the graph needs, is refused."""
    import pytest
    from onnx import TensorProto, helper

    from edgeseg.errors import InputError
    from edgeseg.export.parity import NetFrame, onnx_scores, ort_session

    def graph(path: Path, with_depth: bool) -> Path:
        shape = ["n", 3, "h", "w"]
        inputs = [helper.make_tensor_value_info("rgb", TensorProto.FLOAT, shape)]
        node = helper.make_node("Identity", ["rgb"], ["scores"])
        if with_depth:
            inputs.append(helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["n", 1, "h", "w"]))
            node = helper.make_node("Add", ["rgb", "depth"], ["scores"])
        out = helper.make_tensor_value_info("scores", TensorProto.FLOAT, shape)
        model = helper.make_model(helper.make_graph([node], "g", inputs, [out]),
                                  opset_imports=[helper.make_operatorsetid("", 17)])
        onnx.save(model, str(path))
        return path

    rng = np.random.default_rng(3)
    rgb = [rng.standard_normal((3, 4, 5)).astype(np.float32) for _ in range(2)]
    depth = [rng.standard_normal((1, 4, 5)).astype(np.float32) for _ in range(2)]
    labels = np.zeros((4, 5), np.uint8)
    rgb_only = [NetFrame(f"f{i}", rgb[i], None, labels) for i in range(2)]
    rgb_h = [NetFrame(f"f{i}", rgb[i], depth[i], labels) for i in range(2)]
    plain = ort_session(graph(tmp_path / "rgb.onnx", False))
    summed = ort_session(graph(tmp_path / "rgbh.onnx", True))

    got = onnx_scores(plain, rgb_only)
    assert len(got) == 2 and all(g.shape == (3, 4, 5) and np.array_equal(g, r) for g, r in zip(got, rgb))
    got = onnx_scores(summed, rgb_h)
    assert all(np.array_equal(g, r + d) for g, r, d in zip(got, rgb, depth))
    with pytest.raises(InputError, match=r"expected graph inputs \['depth', 'rgb'\], got \['rgb'\]"):
        onnx_scores(plain, rgb_h)
    with pytest.raises(InputError, match=r"expected graph inputs \['rgb'\], got \['depth', 'rgb'\]"):
        onnx_scores(summed, rgb_only)
