"""Structured pruning of the detector (``tls-assist train --init W --prune R``). Needs the ``[train]`` extra
(torch, Ultralytics, torch-pruning); skipped without it."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
pytest.importorskip("ultralytics", reason="the [train] extra (torch, Ultralytics) is not installed")
pytest.importorskip("torch_pruning", reason="the [train] extra (torch-pruning) is not installed")

from tls_assist.config import DEFAULT_MODEL  # noqa: E402
from tls_assist.training import onnx_weights  # noqa: E402
from tls_assist.training import prune as pr  # noqa: E402


@pytest.fixture(scope="module")
def shipped():
    torch.set_num_threads(2)
    model = onnx_weights.unfused_model(DEFAULT_MODEL, "yolo11n.yaml").float().eval()
    return model


def _fresh(shipped):
    import copy

    return copy.deepcopy(shipped)


def _outputs(model, x):
    model.eval()
    with torch.no_grad():
        return model(x)[0].numpy()


def test_split_free_blocks_compute_the_same(shipped, example_frames):
    x = onnx_weights._image_batch(example_frames[:2], 320)
    model = pr.split_free(_fresh(shipped))
    assert pr.is_pruned(model) and not pr.is_pruned(shipped)
    assert sum(isinstance(m, pr.SplitFreeC2f) for m in model.model) == 8  # YOLO11n's C3k2 layers
    np.testing.assert_allclose(_outputs(model, x), _outputs(shipped, x), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("ratio", [0.25, 0.5])
def test_pruned_network_is_narrower_and_keeps_its_interface(shipped, ratio, tmp_path):
    from ultralytics.nn.modules import Detect

    model = _fresh(shipped)
    record = pr.prune(model, ratio, example_size=320)
    (macs0, macs1), (params0, params1) = record["gmacs"], record["params_m"]
    assert macs1 < macs0 * (1 - ratio) and params1 < params0 * (1 - ratio)
    before = {n: m.out_channels for n, m in pr.split_free(_fresh(shipped)).named_modules()
              if isinstance(m, torch.nn.Conv2d)}
    narrowed = {n: m.out_channels for n, m in model.named_modules()
                if isinstance(m, torch.nn.Conv2d) and m.out_channels != before[n]}
    assert len(narrowed) > 40 and all(c % pr.ROUND_TO == 0 for c in narrowed.values())  # whole NCHWc blocks
    assert not any(".model.10." in f".{n}" for n in narrowed)  # the attention block keeps its heads
    detect = next(m for m in model.modules() if isinstance(m, Detect))
    # same outputs layout: 4 box + 9 class rows over the same anchors
    x = torch.zeros(1, 3, 320, 640)
    assert _outputs(model, x).shape == _outputs(shipped, x).shape == (1, 13, 40 * 80 + 20 * 40 + 10 * 20)
    # and it exports as the pipeline expects: a dynamic-shape ONNX graph onnxruntime runs at the panorama size
    import onnxruntime as ort

    detect.export, detect.format = True, "onnx"
    path = tmp_path / "pruned.onnx"
    torch.onnx.export(model, torch.zeros(1, 3, 320, 320), str(path), opset_version=17, input_names=["images"],
                      output_names=["output0"], dynamic_axes={"images": {0: "b", 2: "h", 3: "w"}}, dynamo=False)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    out = session.run(None, {"images": np.zeros((1, 3, 576, 1280), np.float32)})[0]
    assert out.shape == (1, 13, 72 * 160 + 36 * 80 + 18 * 40)


@pytest.mark.parametrize("ratio", [0.0, 1.0, -0.1, 1.5])
def test_ratio_outside_the_open_interval_is_refused(shipped, ratio):
    with pytest.raises(ValueError, match="pruning ratio"):
        pr.prune(_fresh(shipped), ratio)


def test_trainer_trains_a_pruned_module_as_it_is(shipped):
    from tls_assist.training.train import _trainer

    model = _fresh(shipped)
    pr.prune(model, 0.5)
    trainer = _trainer().__new__(_trainer())  # get_model needs no trainer state for a pruned module
    assert trainer.get_model(weights=model.half()) is model and next(model.parameters()).dtype == torch.float32


def test_pruned_checkpoint_loads_back_as_the_pruned_network(shipped, tmp_path):
    from ultralytics.nn.tasks import load_checkpoint

    from tls_assist.training.train import PRESETS, _pruned_checkpoint

    init = onnx_weights.save_checkpoint(_fresh(shipped), tmp_path / "init.pt", 320, "yolo11n.yaml")
    rec: dict = {}
    out = _pruned_checkpoint(init, 0.5, tmp_path, PRESETS["cpu"], rec)
    model, ckpt = load_checkpoint(str(out))
    assert out == tmp_path / "pruned_init.pt" and ckpt["pruned_from"] == str(init)
    assert pr.is_pruned(model) and rec["pruned"]["ratio"] == 0.5
    assert round(sum(p.numel() for p in model.parameters()) / 1e6, 3) == rec["pruned"]["params_m"][1]
