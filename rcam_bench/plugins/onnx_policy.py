"""ONNX policies as controllers, through onnxruntime.

The convention (docs/toolchains.md has the user's account): the model has
one input, a float32 tensor of shape (n, k) with a dynamic first
dimension, and one output of shape (n, 5): the increments dA, dT, dR,
TH1, TH2 over trim [rad], for the whole batch in one call. Its metadata
(``metadata_props``) may say

- ``rcam_bench.inputs``: the k features, comma-separated, from the
  contract's measurements and references, the trim inputs ``dA_trim`` ...
  ``TH2_trim`` and ``t`` (time [s]); default the 15 measurements then the
  10 references, in the contract's order;
- ``rcam_bench.input_offset`` / ``rcam_bench.input_scale``: JSON lists of
  k numbers; the model sees (x - offset) / scale;
- ``rcam_bench.output_offset`` / ``rcam_bench.output_scale``: JSON lists
  of 5 numbers; the increments are y * scale + offset;
- ``rcam_bench.output``: the output that holds the increments, where the
  model has several (an actor-critic's value head, say);
- ``rcam_bench.sample_time`` [s] (default 0.02), ``rcam_bench.name``.

A policy is a function of the features at the sample: a recurrent
policy's state must travel as features (none of the contract's do).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rcam_bench.controller import DEFAULT_SAMPLE_TIME, INCREMENTS, MEASUREMENTS, REFERENCES, TRIM_INPUTS
from rcam_bench.errors import PluginLoadError
from rcam_bench.plugins.extras import first_line, require

KEY = "rcam_bench."
DEFAULT_FEATURES = MEASUREMENTS + REFERENCES
FEATURES = MEASUREMENTS + REFERENCES + TRIM_INPUTS + ("t",)
"""Every feature a policy may name."""


class ONNXPolicy:
    """An ONNX model as a batch controller (see the module docstring).

    Raises
    ------
    PluginLoadError: the model's inputs, outputs or metadata do not fit the
        convention (the message says what was expected).
    """

    def __init__(self, path, **params):
        ort = require("onnxruntime", "onnx", "an ONNX policy")
        self.path = Path(path)
        where = f"ONNX model {str(path)!r}"
        if params:
            raise PluginLoadError(f"{where} takes no --param (received {', '.join(params)}); its parameters live in "
                                  "the model")
        options = ort.SessionOptions()
        # One thread: the sandbox counts threads, and a policy's arithmetic then
        # cannot depend on how a thread pool splits the batch.
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise PluginLoadError(f"{where} cannot be loaded: {first_line(exc)}") from None
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        if len(inputs) != 1:
            raise PluginLoadError(f"{where} has {len(inputs)} inputs ({', '.join(i.name for i in inputs)}); expected "
                                  "one float32 tensor of shape (n, k)")
        meta = self._session.get_modelmeta()
        props = dict(meta.custom_metadata_map)
        outputs = self._output(where, outputs, props.get(KEY + "output"))
        self.features = self._features(where, props)
        k = len(self.features)
        if KEY + "inputs" not in props:
            expected = (f"(n, {k}): the contract's {len(MEASUREMENTS)} measurements and {len(REFERENCES)} references, "
                        "the default when the metadata rcam_bench.inputs does not name the features")
        elif k <= 8:
            expected = f"(n, {k}): one row per aircraft, the features {', '.join(self.features)}"
        else:
            expected = f"(n, {k}): one row per aircraft, one column per feature of rcam_bench.inputs"
        self._check_shape(where, "input", inputs[0], k, expected)
        if inputs[0].type != "tensor(float)":
            raise PluginLoadError(f"{where}: its input {inputs[0].name!r} is a {inputs[0].type}; expected "
                                  "tensor(float) (float32)")
        self._check_shape(where, "output", outputs[0], 5, "(n, 5): the increments dA, dT, dR, TH1, TH2 [rad]")
        if outputs[0].type not in ("tensor(float)", "tensor(double)"):
            raise PluginLoadError(f"{where}: its output {outputs[0].name!r} is a {outputs[0].type}; expected "
                                  "tensor(float) or tensor(double)")
        self._in, self._out = inputs[0].name, outputs[0].name
        self._in_offset = self._vector(where, props, "input_offset", k, 0.0)
        self._in_scale = self._vector(where, props, "input_scale", k, 1.0, nonzero=True)
        self._out_offset = self._vector(where, props, "output_offset", 5, 0.0)
        self._out_scale = self._vector(where, props, "output_scale", 5, 1.0)
        self.sample_time = _number(where, props, "sample_time", DEFAULT_SAMPLE_TIME)
        self.name = props.get(KEY + "name") or meta.graph_name or self.path.stem
        self.version = props.get(KEY + "version") or (str(meta.version) if 0 < meta.version < 2**63 - 1 else None)
        self.__doc__ = meta.description or f"ONNX policy {self.path.name}"
        self._rows = np.array([FEATURES.index(f) for f in self.features], dtype=int)
        self._trim = np.zeros((len(INCREMENTS), 0))
        # A trial call: the output must have 5 columns for any batch.
        try:
            y = self._run(np.zeros((k, 2), dtype=np.float32))
        except Exception as exc:
            raise PluginLoadError(f"{where}: a trial call on 2 aircraft failed: {first_line(exc)}") from None
        if y.shape != (2, 5):
            raise PluginLoadError(f"{where}: on 2 aircraft it returned shape {y.shape}; expected (2, 5): the "
                                  "increments dA, dT, dR, TH1, TH2 per aircraft")

    @staticmethod
    def _output(where, outputs, named):
        """The increments' output: the only one, or the one the metadata
        rcam_bench.output names (an actor-critic export has a value head too)."""
        names = [o.name for o in outputs]
        if named is not None:
            if named not in names:
                raise PluginLoadError(f"{where}: metadata rcam_bench.output names {named!r}, which is not one of its "
                                      f"outputs ({', '.join(names)})")
            return [outputs[names.index(named)]]
        if len(outputs) != 1:
            raise PluginLoadError(f"{where} has {len(outputs)} outputs ({', '.join(names)}); expected one tensor of "
                                  "shape (n, 5), the increments dA, dT, dR, TH1, TH2, or the metadata "
                                  "rcam_bench.output naming it")
        return outputs

    @staticmethod
    def _features(where, props) -> tuple[str, ...]:
        text = props.get(KEY + "inputs")
        if text is None:
            return DEFAULT_FEATURES
        try:
            names = json.loads(text) if text.lstrip().startswith("[") else [p.strip() for p in text.split(",")]
        except (ValueError, RecursionError):  # not JSON, an integer too long to read, nesting past the parser
            names = None
        if not isinstance(names, list) or not names or not all(isinstance(x, str) and x for x in names):
            raise PluginLoadError(f"{where}: metadata rcam_bench.inputs is {text[:80]!r}; expected feature names, "
                                  "comma-separated (e.g. \"q,VA,e_vert\")")
        unknown = [x for x in names if x not in FEATURES]
        if unknown:
            import difflib

            close = difflib.get_close_matches(unknown[0], FEATURES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PluginLoadError(f"{where}: metadata rcam_bench.inputs names {unknown[0]!r}{hint}, which is none of "
                                  "the contract's measurements, references, trim inputs (dA_trim ...) or t")
        if len(set(names)) != len(names):
            dup = next(x for x in names if names.count(x) > 1)
            raise PluginLoadError(f"{where}: metadata rcam_bench.inputs names {dup!r} twice")
        return tuple(names)

    @staticmethod
    def _check_shape(where, role, arg, k, expected) -> None:
        shape = list(arg.shape)
        if len(shape) != 2:
            raise PluginLoadError(f"{where}: its {role} {arg.name!r} has shape {shape}; expected {expected}")
        if isinstance(shape[0], int) and shape[0] > 0:
            raise PluginLoadError(f"{where}: its {role} {arg.name!r} has a fixed batch dimension of {shape[0]}; "
                                  "export it with a dynamic first dimension (the whole batch goes through in one call)")
        if isinstance(shape[1], int) and shape[1] != k:
            raise PluginLoadError(f"{where}: its {role} {arg.name!r} has shape {shape}; expected {expected}")

    @staticmethod
    def _vector(where, props, name, k, default, nonzero=False) -> np.ndarray:
        text = props.get(KEY + name)
        if text is None:
            return np.full(k, default)
        try:
            value = np.asarray(json.loads(text), dtype=float)
        except (json.JSONDecodeError, TypeError, ValueError, RecursionError):
            value = None
        if value is None or value.shape != (k,) or not np.all(np.isfinite(value)) or (nonzero and np.any(value == 0)):
            raise PluginLoadError(f"{where}: metadata {KEY}{name} is {text[:80]!r}; expected a JSON list of {k} finite "
                                  "numbers" + (", none zero" if nonzero else ""))
        return value

    def _run(self, x: np.ndarray) -> np.ndarray:
        """The model on features x (k, n): its output (n, 5) as float64."""
        return np.asarray(self._session.run([self._out], {self._in: np.ascontiguousarray(x.T, dtype=np.float32)})[0],
                          dtype=np.float64)

    def reset(self, n, info):
        self._trim = np.asarray(info.trim_controls, dtype=float)

    def step(self, t, measurements, references):
        n = measurements.n
        every = np.concatenate([measurements.array, references.array, self._trim, np.full((1, n), float(t))])
        x = (every[self._rows] - self._in_offset[:, None]) / self._in_scale[:, None]
        y = self._run(x)
        if y.shape != (n, 5):
            raise RuntimeError(f"the ONNX model returned shape {y.shape} for {n} aircraft; expected ({n}, 5)")
        return (y * self._out_scale + self._out_offset).T


def _number(where, props, name, default) -> float:
    text = props.get(KEY + name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value) or value <= 0:
        raise PluginLoadError(f"{where}: metadata {KEY}{name} is {text[:80]!r}; expected a positive number of seconds")
    return value


def load(path, params: dict):
    """An :class:`ONNXPolicy` for ``path`` (the loader's entry)."""
    return ONNXPolicy(path, **params)


def export_affine(path, weights, bias=None, features=DEFAULT_FEATURES, input_offset=None, input_scale=None,
                  name: str = "affine-policy", version: str | None = None, sample_time: float | None = None):
    """Write the policy u = W (x - offset) / scale + bias as an ONNX model
    that follows the convention (needs the ``onnx`` package, extra ``onnx``).

    Parameters
    ----------
    weights: W, shape (5, k): rows dA, dT, dR, TH1, TH2; columns ``features``.
    bias: shape (5,) [rad]; default zeros.
    features: the k feature names (:data:`FEATURES`).
    input_offset, input_scale: shape (k,), written as metadata (applied by
        rcam-bench before the model, in float64).

    Returns the path written.
    """
    onnx = require("onnx", "onnx", "writing an ONNX policy")
    from onnx import TensorProto, helper, numpy_helper

    W = np.asarray(weights, dtype=np.float32)
    k = len(features)
    if W.shape != (len(INCREMENTS), k):
        raise ValueError(f"weights: expected shape (5, {k}) for {k} features, received {W.shape}")
    b = np.zeros(len(INCREMENTS), np.float32) if bias is None else np.asarray(bias, dtype=np.float32)
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["x", "W", "b"], ["u"], transB=1)], name,
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", k])],
        [helper.make_tensor_value_info("u", TensorProto.FLOAT, ["n", len(INCREMENTS)])],
        [numpy_helper.from_array(W, "W"), numpy_helper.from_array(b, "b")])
    model = helper.make_model(graph, producer_name="rcam-bench", opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    props = {KEY + "inputs": ",".join(features), KEY + "name": name}
    if input_offset is not None:
        props[KEY + "input_offset"] = json.dumps([float(v) for v in input_offset])
    if input_scale is not None:
        props[KEY + "input_scale"] = json.dumps([float(v) for v in input_scale])
    if version is not None:
        props[KEY + "version"] = str(version)
    if sample_time is not None:
        props[KEY + "sample_time"] = repr(float(sample_time))
    helper.set_model_props(model, props)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return Path(path)
