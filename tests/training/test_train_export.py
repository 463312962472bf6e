"""train.export_onnx from the Python API: a checkpoint back to the runtime's ONNX, outside ``tls-assist train``."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tls_assist.config import DEFAULT_MODEL
from tls_assist.training import onnx_weights

EXPORT = """
import json, sys
from pathlib import Path
from tls_assist.training import onnx_weights, train
tmp, frames = Path(sys.argv[1]), [Path(f) for f in sys.argv[2:]]
info = onnx_weights.checkpoint_from_onnx(Path("{model}"), tmp / "init.pt", frames)
out = train.export_onnx(Path(info["checkpoint"]), tmp / "export" / "tls_detector.onnx", 320, threads=2)
print(json.dumps({{"onnx": str(out)}}))
"""


def test_a_checkpoint_exports_back_to_the_detector_it_came_from(tmp_path, example_frames):
    pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
    pytest.importorskip("ultralytics", reason="the [train] extra (torch, Ultralytics) is not installed")
    import onnxruntime as ort

    # a fresh process with no run set up: export_onnx must find its own offline Ultralytics config
    env = {k: v for k, v in os.environ.items() if not k.startswith("YOLO_")}
    code = EXPORT.format(model=DEFAULT_MODEL)
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path), *map(str, example_frames[:2])],
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    exported = json.loads(done.stdout.strip().splitlines()[-1])["onnx"]
    assert (tmp_path / "export" / "yolo_config").is_dir()  # its settings stayed beside the export

    x = onnx_weights._image_batch(example_frames[:2], 320).numpy()
    outputs = []
    for path in (DEFAULT_MODEL, exported):
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        outputs.append(session.run(None, {session.get_inputs()[0].name: x})[0])
    shipped, again = outputs
    # the checkpoint keeps half-precision weights, so the round trip is close, not bit-exact
    np.testing.assert_allclose(again[:, :4], shipped[:, :4], atol=1.0)  # pixels of the 320 input
    np.testing.assert_allclose(again[:, 4:], shipped[:, 4:], atol=5e-3)
