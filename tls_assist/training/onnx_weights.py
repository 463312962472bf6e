"""Rebuild a trainable Ultralytics checkpoint from an exported YOLO ONNX file, so training can go on from the
shipped model (``tls-assist train --init tls_assist/models/tls_detector.onnx``) when its ``.pt`` is gone.

Ultralytics exports with every Conv + BatchNorm pair fused into one convolution with a bias; the ONNX
initializers keep the fused modules' state-dict names (``model.0.conv.weight``, ``model.0.conv.bias``). Each
pair is unfused exactly: with ``z = W x`` the convolution output, per-channel mean ``m`` and variance ``v`` of
``z`` measured on training images, the BatchNorm gets ``running_mean = m``, ``running_var = v``,
``weight = sqrt(v + eps)`` and ``bias = b + m``, so that ``bn(z) = z + b`` (the fused function, unchanged in
eval mode) while its statistics match the data, so training-mode batch statistics start where the network
already is instead of renormalising every layer at the first step.

Needs torch and Ultralytics (the ``[train]`` extra).
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np

from tls_assist.errors import ModelError


def _onnx_tensors(onnx_path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    import onnx
    from onnx import numpy_helper

    try:
        m = onnx.load(str(onnx_path))
    except Exception as e:  # noqa: BLE001 - any parse failure is the same user problem
        raise ModelError(f"{onnx_path}: not a readable ONNX file ({e})") from None
    tensors = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    meta = {p.key: p.value for p in m.metadata_props}
    return tensors, meta


def _class_names(meta: dict[str, str]) -> dict[int, str]:
    import ast

    if "names" not in meta:
        raise ModelError("the ONNX file has no `names` metadata: it was not exported by Ultralytics")
    try:
        names = ast.literal_eval(meta["names"])
    except (ValueError, SyntaxError):
        names = None
    if isinstance(names, list):  # tls-assist train-classifier writes its classes as a list
        raise ModelError(f"the ONNX file is a crop classifier ({', '.join(map(str, names))}), not a detector: give "
                         "a detector's Ultralytics export or its .pt checkpoint")
    if not isinstance(names, dict):
        raise ModelError(f"the ONNX file's `names` metadata ({meta['names'][:60]!r}) is not a class table: it was "
                         "not exported by Ultralytics")
    return {int(k): str(v) for k, v in names.items()}


def check_detector_weights(path: Path, option: str) -> None:
    """``ModelError`` unless ``path`` can be trained from: an Ultralytics ONNX export of a detector (read to its
    class names) or a .pt checkpoint (a torch zip archive; unpickled only by the training itself). Cheap, so
    ``tls-assist train`` calls it before any work."""
    import zipfile

    path = Path(path)
    if path.suffix == ".onnx":
        try:
            _class_names(_onnx_metadata(path))
        except ModelError as e:
            raise ModelError(f"{option} {path}: {e}") from None
        return
    if path.suffix != ".pt":
        raise ModelError(f"{option} {path}: expected a .pt checkpoint or an Ultralytics .onnx export, got a "
                         f"{path.suffix or 'file without suffix'}")
    try:
        with zipfile.ZipFile(path) as z:
            is_torch = any(n.endswith("data.pkl") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        is_torch = False
    if not is_torch:
        raise ModelError(f"{option} {path}: not a torch checkpoint (a .pt written by Ultralytics or `tls-assist "
                         "train`)")


def _onnx_metadata(onnx_path: Path) -> dict[str, str]:
    import onnx

    try:
        m = onnx.load(str(onnx_path), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - any parse failure is the same user problem
        raise ModelError(f"not a readable ONNX file ({e})") from None
    return {p.key: p.value for p in m.metadata_props}


def _image_batch(paths: Sequence[Path], size: int):
    import torch

    batch = []
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            continue
        img = cv2.resize(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), (size, size), interpolation=cv2.INTER_LINEAR)
        batch.append(img.transpose(2, 0, 1))
    if not batch:
        raise ValueError("no readable calibration image")
    return torch.from_numpy(np.stack(batch)).float() / 255.0


def unfused_model(onnx_path: Path, model_yaml: str):
    """The Ultralytics DetectionModel of ``model_yaml`` carrying the ONNX file's weights (BatchNorms as
    identities plus the fused bias, exact but with unit statistics; see :func:`calibrate_batchnorm`)."""
    import torch
    from ultralytics.nn.modules import Conv
    from ultralytics.nn.tasks import DetectionModel

    tensors, meta = _onnx_tensors(Path(onnx_path))
    names = _class_names(meta)
    model = DetectionModel(model_yaml, nc=len(names), verbose=False)
    model.names = names
    used: set[str] = set()
    with torch.no_grad():
        for prefix, mod in model.named_modules():
            if isinstance(mod, Conv):
                w, b = tensors.get(f"{prefix}.conv.weight"), tensors.get(f"{prefix}.conv.bias")
                if w is None or b is None or tuple(w.shape) != tuple(mod.conv.weight.shape):
                    raise ModelError(f"{onnx_path}: no fused weights of shape {tuple(mod.conv.weight.shape)} for "
                                     f"{prefix}: the file is not an export of {model_yaml} with {len(names)} classes")
                mod.conv.weight.copy_(torch.from_numpy(np.array(w)))
                bn = mod.bn
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
                bn.weight.fill_(1.0)
                bn.bias.copy_(torch.from_numpy(np.array(b)))
                used.update({f"{prefix}.conv.weight", f"{prefix}.conv.bias"})
            elif isinstance(mod, torch.nn.Conv2d) and mod.bias is not None and ".dfl" not in f".{prefix}":
                w, b = tensors.get(f"{prefix}.weight"), tensors.get(f"{prefix}.bias")
                if w is None or b is None or tuple(w.shape) != tuple(mod.weight.shape):
                    raise ModelError(f"{onnx_path}: no weights of shape {tuple(mod.weight.shape)} for {prefix}")
                mod.weight.copy_(torch.from_numpy(np.array(w)))
                mod.bias.copy_(torch.from_numpy(np.array(b)))
                used.update({f"{prefix}.weight", f"{prefix}.bias"})
    missing = [k for k in tensors if k.endswith(".weight") and k not in used and ".dfl." not in k]
    if missing:
        raise ModelError(f"{onnx_path}: weights with no place in {model_yaml}: {missing[:3]}...")
    return model


def calibrate_batchnorm(model, images: Iterable[Path], size: int = 320, batch: int = 16) -> int:
    """Give every BatchNorm the statistics of its convolution's output on ``images`` without changing the
    network's eval-mode function (see the module docstring). Returns the number of images used."""
    import torch
    from ultralytics.nn.modules import Conv

    convs = {name: m for name, m in model.named_modules() if isinstance(m, Conv)}
    sums: dict[str, list] = {n: [0.0, 0.0, 0] for n in convs}

    def hook(name):
        def record(_mod, _inp, out):
            z = out.detach().double()
            s = sums[name]
            s[0] = s[0] + z.sum(dim=(0, 2, 3))
            s[1] = s[1] + (z * z).sum(dim=(0, 2, 3))
            s[2] += z.shape[0] * z.shape[2] * z.shape[3]
        return record

    handles = [m.conv.register_forward_hook(hook(n)) for n, m in convs.items()]
    paths = list(images)
    model.eval()
    try:
        with torch.no_grad():
            for i in range(0, len(paths), batch):
                model(_image_batch(paths[i:i + batch], size))
    finally:
        for h in handles:
            h.remove()
    with torch.no_grad():
        for name, m in convs.items():
            s1, s2, n = sums[name]
            mean = s1 / n
            var = (s2 / n - mean * mean).clamp(min=0.0)
            bn = m.bn
            fused_bias = bn.bias.clone()  # still the fused bias (identity BatchNorm)
            bn.running_mean.copy_(mean.float())
            bn.running_var.copy_(var.float())
            bn.weight.copy_(torch.sqrt(var.float() + bn.eps))
            bn.bias.copy_(fused_bias + mean.float())
    return len(paths)


def save_checkpoint(model, out_pt: Path, imgsz: int, model_yaml: str, **provenance: str) -> Path:
    """Write ``model`` as an Ultralytics checkpoint of a finished run (no optimizer), which ``YOLO(out_pt)`` and
    ``tls-assist train --init`` accept; ``provenance`` (e.g. ``converted_from``) is stored beside it."""
    import torch
    import ultralytics

    model.args = {"imgsz": imgsz, "task": "detect", "model": model_yaml}
    ckpt = {"date": datetime.datetime.now().isoformat(), "version": ultralytics.__version__,
            "model": model.half(), "ema": None, "updates": None, "optimizer": None, "epoch": -1,
            "best_fitness": None, "train_args": dict(model.args), **provenance}
    out_pt = Path(out_pt)
    out_pt.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out_pt)
    return out_pt


def checkpoint_from_onnx(onnx_path: Path, out_pt: Path, calibration_images: Sequence[Path],
                         model_yaml: str = "yolo11n.yaml", imgsz: int = 320) -> dict[str, Any]:
    """Write ``out_pt``, an Ultralytics checkpoint (no optimizer: a finished run) that ``YOLO(out_pt)`` and
    ``tls-assist train --init`` accept; returns what was done (for the run's ``init.json``)."""
    model = unfused_model(Path(onnx_path), model_yaml)
    n = calibrate_batchnorm(model, calibration_images, imgsz)
    save_checkpoint(model, out_pt, imgsz, model_yaml, converted_from=str(onnx_path))
    return {"from_onnx": str(Path(onnx_path).resolve()), "model_yaml": model_yaml,
            "batchnorm_calibration_images": n, "checkpoint": str(out_pt)}
