"""OpenVINO as the inference engine behind ``OnnxDetector``: the same ONNX file, letterbox and decoding, only the
``session.run`` differs. The model is compiled once per input shape (the first frame of a size pays it, which
``Pipeline.warm_up`` does before driving). On a CPU with AMX, OpenVINO infers in bf16 by default; ``f32``
forces full precision, as a CPU without AMX / AVX512-BF16 runs anyway.
"""

from __future__ import annotations

import os
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np

from tls_assist.errors import ModelError

PRECISIONS = ("default", "f32", "bf16")


class OpenVinoSession:
    """``run(None, {name: array}) -> [output]`` on OpenVINO's CPU device, like an onnxruntime session."""

    def __init__(self, model_path: str, precision: str = "default", threads: int = 0) -> None:
        os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")  # it would otherwise post to an analytics host
        try:
            import openvino as ov
        except ImportError:
            raise ModelError("detection.backend is 'openvino' but OpenVINO is not installed; "
                             "pip install 'tls-assist[openvino]' or use detection.backend=onnxruntime") from None
        self.core = ov.Core()
        try:
            self.model = self.core.read_model(str(model_path))
        except Exception as exc:  # openvino raises RuntimeError subclasses for unreadable files
            raise ModelError(f"OpenVINO cannot read model {model_path}: {exc}") from None
        self.config: dict[str, Any] = {"PERFORMANCE_HINT": "LATENCY"}
        if threads > 0:
            self.config["INFERENCE_NUM_THREADS"] = int(threads)
        if precision != "default":
            self.config["INFERENCE_PRECISION_HINT"] = precision
        self.precision = precision
        self._requests: dict[tuple[int, ...], Any] = {}

    def get_providers(self) -> list[str]:
        """Like onnxruntime's: what runs the model, for reports."""
        return [f"OpenVINO CPU (precision {self.precision})"]

    def get_session_options(self) -> SimpleNamespace:
        """Like onnxruntime's, for reports: the thread setting (0 = OpenVINO chooses)."""
        return SimpleNamespace(intra_op_num_threads=int(self.config.get("INFERENCE_NUM_THREADS", 0)))

    def _request(self, shape: tuple[int, ...]):
        request = self._requests.get(shape)
        if request is None:
            model = self.model.clone()
            model.reshape(list(shape))
            request = self._requests[shape] = self.core.compile_model(model, "CPU", self.config).create_infer_request()
        return request

    def run(self, output_names: Any, feed: Mapping[str, np.ndarray]) -> list[np.ndarray]:
        (array,) = feed.values()
        request = self._request(tuple(array.shape))
        request.infer({0: array}, share_inputs=True)
        return [request.get_output_tensor(0).data]
