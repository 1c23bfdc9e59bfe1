"""ONNX policies: a model built with onnx.helper that computes a known affine
controller flies like the Python version; models whose inputs, outputs or
metadata do not fit the convention are refused with one line."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

from flights import increments, path_flight  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from rcam_bench.cli import app  # noqa: E402
from rcam_bench.controller import MEASUREMENTS, REFERENCES, Channels, ControllerInfo  # noqa: E402
from rcam_bench.errors import PluginLoadError  # noqa: E402
from rcam_bench.model.signals import OUTPUTS  # noqa: E402
from rcam_bench.plugins.loader import load_controller  # noqa: E402
from rcam_bench.plugins.onnx_policy import export_affine  # noqa: E402

TWIN = str(Path(__file__).resolve().parents[2] / "controllers" / "affine.py")


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("affine_controller", TWIN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return str(module.export(tmp_path_factory.mktemp("onnx") / "affine.onnx"))


def test_policy_flies_like_the_python_controller(policy):
    rec, _ = path_flight(TWIN)
    twin = rec.increments[:, :, 0]
    ours, runner = increments(policy)
    assert ours.shape == twin.shape == (3501, 5)
    assert np.abs(twin).max() > 1e-3
    np.testing.assert_allclose(ours, twin, rtol=0, atol=1e-6)
    # The twin's 3501 samples replayed as one batch of 3501 "aircraft", in one call.
    replay, _ = load_controller(policy)
    meas = rec.outputs[:, [OUTPUTS.index(m) for m in MEASUREMENTS], 0].T
    replay.reset(len(twin), ControllerInfo(n=len(twin), sample_time=0.02, trim_controls=np.zeros((5, len(twin)))))
    u = replay.step(0.0, Channels(MEASUREMENTS, meas), Channels(REFERENCES, rec.references[:, :, 0].T))
    np.testing.assert_allclose(u.T, twin, rtol=0, atol=1e-6)
    ident = runner.identity
    assert ident.name == "affine" and ident.version == "1" and ident.source == str(Path(policy).resolve())
    isolated, runner = increments(policy, isolate=True)
    assert runner.record()["mode"] == "isolated" and np.array_equal(isolated, ours)


def test_trim_and_time_features_and_output_scaling(tmp_path):
    # u = 2 * (TH1_trim, t, 0, 0, 0) + (0, 0, 0, 0, 0.5) through output_scale and output_offset.
    W = np.zeros((5, 2), np.float32)
    W[0, 0], W[1, 1] = 1.0, 1.0
    path = export_affine(tmp_path / "p.onnx", W, features=("TH1_trim", "t"))
    model = onnx.load(str(path))
    helper.set_model_props(model, {"rcam_bench.inputs": "TH1_trim,t", "rcam_bench.output_scale": "[2,2,2,2,2]",
                                   "rcam_bench.output_offset": "[0,0,0,0,0.5]"})
    onnx.save(model, str(path))
    policy, _ = load_controller(str(path))
    trim = np.zeros((5, 3))
    trim[3] = [0.1, 0.2, 0.3]
    policy.reset(3, ControllerInfo(n=3, sample_time=0.02, trim_controls=trim))
    u = policy.step(1.5, Channels(MEASUREMENTS, np.zeros((15, 3))), Channels(REFERENCES, np.zeros((10, 3))))
    np.testing.assert_allclose(u[0], 2 * trim[3], rtol=1e-7)
    np.testing.assert_allclose(u[1], 3.0)
    np.testing.assert_allclose(u[4], 0.5)


def _model(path, inputs, outputs, props=None, k=3, nodes=None):
    """A model of MatMul(x, W) with given input/output infos."""
    out = outputs[0].type.tensor_type
    cols = out.shape.dim[-1].dim_value or 5
    W = numpy_helper.from_array(np.ones((k, cols), np.float64 if out.elem_type == TensorProto.DOUBLE else np.float32),
                                "W")
    nodes = nodes or [helper.make_node("MatMul", [inputs[0].name, "W"], [outputs[0].name])]
    graph = helper.make_graph(nodes, "bad", inputs, outputs, [W])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if props is not None:
        helper.set_model_props(model, props)
    onnx.save(model, str(path))
    return str(path)


def _info(name, shape, kind=TensorProto.FLOAT):
    return helper.make_tensor_value_info(name, kind, shape)


FEATS = {"rcam_bench.inputs": "q,VA,e_vert"}
BAD = [
    ("no-metadata", [_info("x", ["n", 3])], [_info("u", ["n", 5])], None,
     "its input 'x' has shape ['n', 3]; expected (n, 25)"),
    ("fixed-batch", [_info("x", [1, 3])], [_info("u", [1, 5])], FEATS,
     "its input 'x' has a fixed batch dimension of 1; export it with a dynamic first dimension"),
    ("rank", [_info("x", ["n", 3, 1])], [_info("u", ["n", 5])], FEATS, "has shape ['n', 3, 1]; expected (n, 3)"),
    ("outputs", [_info("x", ["n", 3])], [_info("u", ["n", 4])], FEATS,
     "its output 'u' has shape ['n', 4]; expected (n, 5): the increments"),
    ("dtype", [_info("x", ["n", 3], TensorProto.DOUBLE)], [_info("u", ["n", 5], TensorProto.DOUBLE)], FEATS,
     "its input 'x' is a tensor(double); expected tensor(float)"),
    ("unknown-feature", [_info("x", ["n", 3])], [_info("u", ["n", 5])], {"rcam_bench.inputs": "q,theta,e_vert"},
     "metadata rcam_bench.inputs names 'theta'"),
    ("scale", [_info("x", ["n", 3])], [_info("u", ["n", 5])], dict(FEATS, **{"rcam_bench.input_scale": "[1, 0, 1]"}),
     "metadata rcam_bench.input_scale is '[1, 0, 1]'; expected a JSON list of 3 finite numbers, none zero"),
    ("offset-length", [_info("x", ["n", 3])], [_info("u", ["n", 5])],
     dict(FEATS, **{"rcam_bench.input_offset": "[1, 2]"}), "expected a JSON list of 3 finite numbers"),
    ("sample-time", [_info("x", ["n", 3])], [_info("u", ["n", 5])], dict(FEATS, **{"rcam_bench.sample_time": "-1"}),
     "metadata rcam_bench.sample_time is '-1'; expected a positive number of seconds"),
    # nested past json's recursion (its RecursionError, not a ValueError)
    ("inputs-nested-too-deep", [_info("x", ["n", 3])], [_info("u", ["n", 5])],
     {"rcam_bench.inputs": "[" * 50_000 + "]" * 50_000}, "metadata rcam_bench.inputs is '[[[["),
    ("scale-nested-too-deep", [_info("x", ["n", 3])], [_info("u", ["n", 5])],
     dict(FEATS, **{"rcam_bench.input_scale": "[" * 50_000 + "]" * 50_000}),
     "metadata rcam_bench.input_scale is '[[[["),
    # an integer longer than Python reads (its ValueError, not a JSONDecodeError)
    ("inputs-integer-too-long", [_info("x", ["n", 3])], [_info("u", ["n", 5])],
     {"rcam_bench.inputs": "[" + "1" * 5000 + "]"}, "metadata rcam_bench.inputs is '[1111"),
]


@pytest.mark.parametrize("name, inputs, outputs, props, message", BAD, ids=[b[0] for b in BAD])
def test_models_that_do_not_fit_get_one_line(tmp_path, name, inputs, outputs, props, message):
    path = _model(tmp_path / f"{name}.onnx", inputs, outputs, props,
                  nodes=[helper.make_node("MatMul", ["x", "W"], ["u"])] if name != "rank" else
                  [helper.make_node("Squeeze", ["x"], ["s"]), helper.make_node("MatMul", ["s", "W"], ["u"])])
    with pytest.raises(PluginLoadError) as info:
        load_controller(path)
    assert message in str(info.value) and "\n" not in str(info.value), str(info.value)
    res = CliRunner().invoke(app, ["evaluate", path, "--scenario", "nominal", "--no-report", "--no-rerun",
                                   "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and message in res.output.splitlines()[0], res.output


def test_a_model_that_returns_the_wrong_shape_at_run_time(tmp_path):
    # Declared (n, 5), computes (n, 4): caught by the trial call at load.
    W = numpy_helper.from_array(np.ones((3, 4), np.float32), "W")
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "W"], ["u"])], "liar", [_info("x", ["n", 3])],
                              [_info("u", ["n", 5])], [W])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, FEATS)
    path = tmp_path / "liar.onnx"
    onnx.save(model, str(path))
    with pytest.raises(PluginLoadError, match=r"on 2 aircraft it returned shape \(2, 4\); expected \(2, 5\)"):
        load_controller(str(path))


def test_not_a_model_and_a_missing_extra(tmp_path, policy, monkeypatch):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00\x01 not a model")
    with pytest.raises(PluginLoadError, match="junk.onnx' cannot be loaded"):
        load_controller(str(junk))
    with pytest.raises(PluginLoadError, match="takes no --param"):
        load_controller(policy, {"gain": 2})
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(PluginLoadError, match=r"pip install 'rcam-bench\[onnx\]'"):
        load_controller(policy)


def test_an_actor_critic_export_names_its_action_output_and_the_suffix_has_any_case(tmp_path, policy):
    W = numpy_helper.from_array(np.eye(3, 5, dtype=np.float32), "W")
    V = numpy_helper.from_array(np.ones((3, 1), np.float32), "V")
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "W"], ["u"]), helper.make_node("MatMul", ["x", "V"],
                                                                                              ["value"])],
                              "actor-critic", [_info("x", ["n", 3])], [_info("value", ["n", 1]), _info("u", ["n", 5])],
                              [W, V])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "ac.onnx"
    helper.set_model_props(model, FEATS)
    onnx.save(model, str(path))
    with pytest.raises(PluginLoadError, match=r"has 2 outputs \(value, u\); .*or the metadata rcam_bench.output"):
        load_controller(str(path))
    for named, ok in (("u", True), ("action", False)):
        helper.set_model_props(model, dict(FEATS, **{"rcam_bench.output": named}))
        onnx.save(model, str(path))
        if not ok:
            with pytest.raises(PluginLoadError, match="rcam_bench.output names 'action', which is not one of its "
                                                      r"outputs \(value, u\)"):
                load_controller(str(path))
            continue
        actor, _ = load_controller(str(path))
        actor.reset(2, ControllerInfo(n=2, sample_time=0.02, trim_controls=np.zeros((5, 2))))
        m = np.zeros((15, 2))
        m[MEASUREMENTS.index("q")] = [0.5, -0.25]
        u = actor.step(0.0, Channels(MEASUREMENTS, m), Channels(REFERENCES, np.zeros((10, 2))))
        np.testing.assert_array_equal(u[0], [0.5, -0.25])  # W's identity block: q -> dA
    upper = tmp_path / "POLICY.ONNX"
    upper.write_bytes(Path(policy).read_bytes())
    assert load_controller(str(upper))[1].sha256 == load_controller(policy)[1].sha256
