"""Make an exported YOLO ONNX model cheap on the CPU: a faster box-decoding head and static int8 weights.

Usage (needs ``onnx``, in the ``dev`` and ``train`` extras)::

    tls-assist quantize tls_assist/models/tls_detector.onnx

1. **DFL on the last axis.** Ultralytics exports the distribution-focal-loss decoding as
   ``Transpose(0,2,1,3) -> Softmax(axis=1) -> Conv 1x1 (weights 0..15)``. onnxruntime runs a softmax over a
   non-last axis through a slow generic path: on a 736x1280 input it cost ~16 of ~95 ms. The same maths as
   ``Transpose(0,1,3,2) -> Softmax(axis=-1) -> MatMul (16 x 1)`` gives identical outputs. The float model is
   rewritten in place (OpenVINO and GPUs run the float model).
2. **Static int8** (QDQ, per-channel int8 weights, uint8 activations, MinMax calibration) with onnxruntime's
   quantizer, calibrated on CARLA frames of the *training* towns at the panorama's scale. The Detect head's box
   decoding (anchors, DFL, sigmoid, concatenation) and each branch's last convolution stay in float: they are
   cheap and carry the box coordinates and scores, where 8 bits cost accuracy.
3. **7-bit weights for CPUs without int8 dot products** (``--reduce-range``, onnxruntime's ``reduce_range``):
   there the uint8 x int8 kernels add products in pairs into int16 (``vpmaddubsw``), and a pair of 255 x 127
   saturates; with weights within -64..64 no sum can, so the build computes there what it computes on a CPU
   with VNNI. On the held-out town on an AVX2 CPU without VNNI: all classes F1 0.930 with full-range weights,
   0.938 with 7-bit ones, 0.940 in float; on a CPU with VNNI (computed with the graph unfused, ``tls-assist eval
   --no-graph-optimisation``) the full-range build gives 0.941.

The result is written next to the float model as ``<stem>_int8.onnx`` (``<stem>_int8_7bit.onnx`` with
``--reduce-range``); the pipeline picks the first for onnxruntime on a CPU with an int8 dot-product instruction,
the second where there is none and ``detection.int8`` is ``always`` (``detection.light_model: shipped``,
``detection/cpu_features.py``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from tls_assist.errors import ModelError

#: Head nodes kept in float (see the module docstring): everything of the Detect module outside its two conv
#: branches, plus each branch's final 1x1 convolution.
_HEAD_PREFIX = "/model.23/"
_BRANCH_LAST_CONV = re.compile(r"/cv[23]\.\d+/cv[23]\.\d+\.2/")


def _onnx():
    try:
        import onnx
    except ImportError:
        raise ModelError("tls-assist quantize needs the onnx package: pip install 'tls-assist[dev]' "
                         "(or pip install onnx)") from None
    return onnx


def _attr(node, name: str):
    return next((a for a in node.attribute if a.name == name), None)


def rewrite_dfl_softmax(model) -> bool:
    """Move every DFL softmax of ``model`` (an ``onnx.ModelProto``) to the last axis; returns whether one was
    found. Idempotent: an already rewritten model has no ``Softmax(axis=1)`` feeding a 1x1 ``Conv``."""
    onnx = _onnx()
    from onnx import helper, numpy_helper

    graph = model.graph
    producers = {out: n for n in graph.node for out in n.output}
    consumers: dict[str, list] = {}
    for n in graph.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    initializers = {i.name: i for i in graph.initializer}
    changed = False
    for softmax in [n for n in graph.node if n.op_type == "Softmax"]:
        axis = _attr(softmax, "axis")
        transpose = producers.get(softmax.input[0])
        users = consumers.get(softmax.output[0], [])
        if axis is None or axis.i != 1 or transpose is None or transpose.op_type != "Transpose" or len(users) != 1:
            continue
        conv = users[0]
        perm = _attr(transpose, "perm")
        if conv.op_type != "Conv" or perm is None or list(perm.ints) != [0, 2, 1, 3] or conv.input[1] not in initializers:
            continue
        weights = numpy_helper.to_array(initializers[conv.input[1]])
        if weights.shape[0] != 1 or weights.shape[2:] != (1, 1) or len(conv.input) > 2:
            continue  # not the DFL's projection onto the bin centres
        perm.ints[:] = [0, 1, 3, 2]
        axis.i = -1
        bins_name = f"{conv.name or 'dfl'}_bins"
        graph.initializer.append(numpy_helper.from_array(weights.reshape(-1, 1).astype(np.float32), bins_name))
        index = list(graph.node).index(conv)
        matmul = helper.make_node("MatMul", [conv.input[0], bins_name], list(conv.output),
                                  name=(conv.name or "dfl") + "_as_matmul")
        graph.node.remove(conv)
        graph.node.insert(index, matmul)
        if not any(conv.input[1] in n.input for n in graph.node):
            graph.initializer.remove(initializers[conv.input[1]])
        changed = True
    if changed:
        # the exported shape annotations describe the old layout: drop them and infer afresh
        del graph.value_info[:]
        for out in graph.output:
            out.type.tensor_type.ClearField("shape")
        model.CopyFrom(onnx.shape_inference.infer_shapes(model))
        onnx.checker.check_model(model)
    return changed


def float_nodes(model) -> list[str]:
    """Names of the nodes :func:`quantize_int8` leaves in float."""
    return [n.name for n in model.graph.node
            if (n.name.startswith(_HEAD_PREFIX) and "/cv2" not in n.name and "/cv3" not in n.name)
            or _BRANCH_LAST_CONV.search(n.name)]


def calibration_frames(folder: Path, exclude: Sequence[str], limit: int) -> list[Path]:
    """Every n-th image of ``folder`` whose name contains none of ``exclude`` (the held-out towns), sorted, so
    the same files are drawn on every machine."""
    files = [p for p in sorted(folder.iterdir()) if p.suffix.lower() in (".jpg", ".jpeg", ".png")
             and not any(tag in p.name for tag in exclude)]
    if not files:
        raise ModelError(f"no calibration images in {folder} (after leaving out {', '.join(exclude) or 'nothing'})")
    step = max(1, len(files) // max(1, limit))
    return files[::step][:limit]


def _letterboxed(frames: Sequence[Path], imgsz: int, panorama_hw: tuple[int, int]) -> Iterator[np.ndarray]:
    import cv2

    from tls_assist.detection.yolo_decode import plan_letterbox

    for path in frames:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise ModelError(f"calibration image {path} cannot be decoded")
        # the detector sees panoramas: scale each frame to the panorama's size so activations range as in use
        image = cv2.resize(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), (panorama_hw[1], panorama_hw[0]))
        plan = plan_letterbox(image.shape[:2], imgsz, None)
        yield plan.fill(image).copy()


def quantize_int8(float_model: Path, out: Path, frames: Sequence[Path], imgsz: int = 1280,
                  panorama_hw: tuple[int, int] = (720, 1280), reduce_range: bool = False) -> dict:
    """Write the static int8 model of ``float_model`` to ``out``; returns what was done (for recipe.json).
    ``reduce_range``: weights in the 7-bit range (see the module docstring)."""
    onnx = _onnx()
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.batches = _letterboxed(frames, imgsz, panorama_hw)

        def get_next(self):
            batch = next(self.batches, None)
            return None if batch is None else {"images": batch}

    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        # symbolic shape inference cannot follow the dynamic anchor grid of the head; ONNX's own suffices
        quant_pre_process(str(float_model), str(prepared), skip_symbolic_shape=True)
        keep_float = float_nodes(onnx.load(str(prepared)))
        out.parent.mkdir(parents=True, exist_ok=True)
        quantize_static(str(prepared), str(out), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8,
                        calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=keep_float,
                        reduce_range=reduce_range)
    _copy_metadata(float_model, out)
    return {"path": str(out), "size_mb": round(out.stat().st_size / 1e6, 2), "format": "QDQ",
            "weights": "int8 per-channel" + (", 7-bit range" if reduce_range else ""), "activations": "uint8",
            "calibration": "MinMax",
            "calibration_frames": len(frames), "calibration_input": f"{panorama_hw[0]}x{panorama_hw[1]} -> imgsz {imgsz}",
            "float_nodes": len(keep_float), "seconds": round(time.time() - t0, 1)}


def _copy_metadata(src: Path, dst: Path) -> None:
    """The quantizer drops the model's metadata (class names, stride); the detector needs them."""
    onnx = _onnx()
    source, target = onnx.load(str(src)), onnx.load(str(dst))
    del target.metadata_props[:]
    for prop in source.metadata_props:
        target.metadata_props.add(key=prop.key, value=prop.value)
    onnx.save(target, str(dst))


def int8_path(float_model: Path, reduce_range: bool = False) -> Path:
    return float_model.with_name(f"{float_model.stem}_int8{'_7bit' if reduce_range else ''}.onnx")


def optimize(float_model: Path, frames: Sequence[Path], imgsz: int = 1280, out: Path | None = None,
             reduce_range: bool = False) -> dict:
    """Rewrite the DFL of ``float_model`` in place and write its int8 twin; returns a summary."""
    onnx = _onnx()
    model = onnx.load(str(float_model))
    rewritten = rewrite_dfl_softmax(model)
    if rewritten:
        onnx.save(model, str(float_model))
    summary = {"dfl_softmax_last_axis": True, "rewritten_now": rewritten}
    summary["int8"] = quantize_int8(float_model, out or int8_path(float_model, reduce_range), frames, imgsz,
                                    reduce_range=reduce_range)
    return summary


def build_parser() -> argparse.ArgumentParser:
    from tls_assist.training.dataset import VAL_TOWNS, default_data_root

    ap = argparse.ArgumentParser(prog="tls-assist quantize", description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path, help="float ONNX model exported by Ultralytics (rewritten in place)")
    ap.add_argument("--out", type=Path, default=None, help="int8 model (default: <model stem>_int8.onnx beside it)")
    ap.add_argument("--calib", type=Path, default=None,
                    help="folder of calibration frames (default: carla_od/images of the data packs)")
    ap.add_argument("--exclude", nargs="*", default=list(VAL_TOWNS),
                    help="file-name parts to leave out of calibration (default: the held-out towns)")
    ap.add_argument("--frames", type=int, default=75, help="calibration frames")
    ap.add_argument("--imgsz", type=int, default=1280, help="detector input size the model will run at")
    ap.add_argument("--reduce-range", action="store_true",
                    help="7-bit weights, for CPUs without int8 dot products (whose int16 sums they cannot saturate); "
                         "default out: <model stem>_int8_7bit.onnx")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary here")
    ap.set_defaults(default_calib=lambda: Path(default_data_root()) / "carla_od" / "images")
    return ap


def check_detector_model(path: Path) -> None:
    """``ModelError`` unless ``path`` is an ONNX detector this command can quantize: readable, one input
    ``images`` (an Ultralytics export; a crop classifier's input is ``crops``)."""
    onnx = _onnx()
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - any parse failure is the same user problem
        raise ModelError(f"model file {path} is not a readable ONNX model ({e})") from None
    initializers = {i.name for i in model.graph.initializer}
    inputs = [i.name for i in model.graph.input if i.name not in initializers]
    if inputs != ["images"]:
        what = "a crop classifier (tls-assist train-classifier)" if inputs == ["crops"] else "no YOLO detector export"
        raise ModelError(f"model file {path} takes {inputs or 'no input'}, not one `images` input: it is {what}; "
                         "give the detector's float ONNX export, e.g. tls_assist/models/tls_detector.onnx")


def check_arguments(a: argparse.Namespace) -> None:
    """The command line's mistakes, before the model is rewritten or anything calibrated."""
    from tls_assist.cli.outputs import refuse_overwriting
    from tls_assist.errors import ConfigError, InputError

    if a.frames < 1:
        raise ConfigError(f"--frames {a.frames}: expected at least 1 calibration frame (default 75)")
    if a.imgsz < 32 or a.imgsz % 32:
        raise ConfigError(f"--imgsz {a.imgsz}: expected a positive multiple of 32 (the detector's stride), "
                          "e.g. 1280")
    out = a.out or int8_path(a.model, a.reduce_range)
    refuse_overwriting({"--out": out, "--json": a.json}, [("the float model", a.model)])
    refuse_overwriting({"--json": a.json}, [("the int8 model --out writes", out)])
    for option, path in (("--out", out), ("--json", a.json)):
        if path is not None and path.is_dir():
            raise InputError(f"{option} {path} is a folder; give a file name")
    check_detector_model(a.model)


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(list(argv) if argv is not None else None)
    if not a.model.is_file():
        raise ModelError(f"model file {a.model} not found")
    check_arguments(a)
    calib = a.calib or a.default_calib()
    if not calib.is_dir():
        raise ModelError(f"calibration folder {calib} not found; pass --calib DIR (CARLA frames)")
    frames = calibration_frames(calib, a.exclude, a.frames)
    summary = optimize(a.model, frames, a.imgsz, a.out, reduce_range=a.reduce_range)
    text = json.dumps(summary, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
