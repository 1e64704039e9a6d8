import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.errors import InputError
from edgeseg.export import METADATA_KEY, attach_pipeline_metadata
from edgeseg.runtime import read_pipeline_metadata

onnx = pytest.importorskip("onnx")


def _identity_model():
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, "h", "w"])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, "h", "w"])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def test_onnx_file_carries_the_whole_pipeline(tmp_path):
    profile = load_profile("tiny", ["encoding.height_range_m=[0, 3]"])
    model = attach_pipeline_metadata(_identity_model(), profile)
    attach_pipeline_metadata(model, profile)  # idempotent: one entry, not two
    assert [p.key for p in model.metadata_props].count(METADATA_KEY) == 1
    onnx.checker.check_model(model, full_check=True)
    path = tmp_path / "m.onnx"
    onnx.save(model, path)
    meta = read_pipeline_metadata(path)
    assert meta.profile == profile
    assert meta.class_names == profile.classes.names
    assert meta.profile.encoding.height_range_m == (0.0, 3.0)


def test_onnx_without_metadata_is_an_input_error(tmp_path):
    path = tmp_path / "plain.onnx"
    onnx.save(_identity_model(), path)
    with pytest.raises(InputError, match="expected edgeseg pipeline metadata"):
        read_pipeline_metadata(path)
    (tmp_path / "junk.onnx").write_bytes(np.arange(10, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="expected a valid ONNX model"):
        read_pipeline_metadata(tmp_path / "junk.onnx")
