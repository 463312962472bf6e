"""Latency of the detector stage and the size of a model.

* Latency: median and p95 wall-clock ms of the detection stage's ``detect()`` (letterbox + inference + decode +
  NMS, the second look at lit lamps and the crop classifiers, as the pipeline runs them) per frame after
  warm-up, at the operating thresholds, on a 720x1280 frame (the panorama) and on the dataset's own frame size.
  Backends: onnxruntime on the CPU (always, with each thread setting asked for), onnxruntime CUDA where
  ``CUDAExecutionProvider`` is available, OpenVINO on the CPU where the ``openvino`` package is importable; the
  others are reported as skipped with the reason. Each onnxruntime CPU row of the panorama also carries the
  compute floor of its first pass (``tls_assist.benchmark.compute_floor``): the least time the network's
  multiply-accumulates can take on this CPU, to tell a target out of the hardware's reach from one missed.
* Size: the file size in MB (10^6 bytes) and the parameter count, the number of elements of the graph's
  initializers (weights and biases after export, so BatchNorm is already folded in). It is read with the
  ``onnx`` package when importable, else with the protobuf reader of ``tls_assist.onnx_wire`` (``onnx`` is not a
  runtime dependency); ``None`` if neither can read the file.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from tls_assist import onnx_wire
from tls_assist.benchmark.compute_floor import compute_floor
from tls_assist.benchmark.stats import summary
from tls_assist.detection.onnx_detector import OnnxDetector
from tls_assist.detection.stage import StageOptions, first_pass_input, layer

PANORAMA_HW = (720, 1280)
PANORAMA_NAME = "720x1280"


# --- model size -------------------------------------------------------------------------------------------------


def count_parameters(path: str | Path) -> tuple[int | None, str]:
    """(parameter count or None, how it was read)."""
    try:
        import onnx  # type: ignore[import-not-found]
    except ImportError:
        onnx = None
    if onnx is not None:
        try:
            model = onnx.load(str(path), load_external_data=False)
            n = sum(int(np.prod(t.dims)) if len(t.dims) else 1 for t in model.graph.initializer)
            n += sum(int(np.prod(s.values.dims)) for s in model.graph.sparse_initializer)
            return n, "onnx"
        except Exception:  # fall through to the wire reader
            pass
    try:
        return onnx_wire.count_parameters(path), "protobuf reader"
    except Exception as exc:  # a file onnxruntime can load but we cannot walk: report nothing rather than guess
        return None, f"unreadable ({exc})"


def model_info(path: str | Path) -> dict[str, Any]:
    import onnxruntime as ort

    p = Path(path)
    params, how = count_parameters(p)
    info: dict[str, Any] = {"path": str(p), "file_mb": round(p.stat().st_size / 1e6, 3), "params": params,
                            "params_read_by": how}
    try:
        options = ort.SessionOptions()
        options.log_severity_level = 3
        sess = ort.InferenceSession(str(p), options, providers=["CPUExecutionProvider"])
        meta = sess.get_modelmeta().custom_metadata_map
        info["description"] = meta.get("description", "")
        info["export_imgsz"] = meta.get("imgsz")
        info["ultralytics_version"] = meta.get("version")
        info["input_shape"] = [d if isinstance(d, int) else str(d) for d in sess.get_inputs()[0].shape]
    except Exception as exc:  # model_info is informative only; the detector reports load errors properly
        info["error"] = str(exc)
    return info


def model_size_name(info: Mapping[str, Any]) -> str:
    """'YOLO11n' from Ultralytics' description 'Ultralytics YOLO11n model trained on ...', else the file stem."""
    desc = str(info.get("description") or "")
    words = desc.split()
    if len(words) >= 2 and words[0] == "Ultralytics":
        return words[1]
    return Path(str(info.get("path", "model"))).stem


# --- latency ----------------------------------------------------------------------------------------------------


def time_calls(fn: Callable[[], Any], runs: int, warmup: int) -> dict[str, Any]:
    for _ in range(max(0, warmup)):
        fn()
    times = []
    for _ in range(max(1, runs)):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    stats = summary(times, digits=6)
    return {"median_ms": stats["p50"], "p95_ms": stats["p95"], "mean_ms": stats["mean"], "min_ms": stats["min"],
            "runs": len(times), "warmup": warmup}


def available_backends() -> tuple[list[str], list[str]]:
    """(backends to time, notes on the ones skipped)."""
    import onnxruntime as ort

    backends, notes = ["onnxruntime-cpu"], []
    if "CUDAExecutionProvider" in ort.get_available_providers():
        backends.append("onnxruntime-cuda")
    else:
        notes.append("onnxruntime-cuda skipped: no CUDAExecutionProvider (no GPU / onnxruntime-gpu not installed)")
    try:
        import openvino  # type: ignore[import-not-found]  # noqa: F401

        backends.append("openvino-cpu")
    except ImportError:
        notes.append("openvino-cpu skipped: the openvino package is not installed (pip install tls-assist[openvino])")
    return backends, notes


def make_stages(model: str | Path, thresholds: Mapping[str, float], imgsz: int, nms_iou: float, threads: int,
                backend: str = "onnxruntime-cpu", classifiers: Sequence[str] = (), rows: float = 1.0,
                options: StageOptions = StageOptions(), panorama_model: str | Path | None = None):
    """The detection stages as the pipeline builds them: (single frames, the stitched panorama), over one
    session, or the panorama's over ``panorama_model`` where it runs another build (``detection.int8``); the same
    object when their options and models agree. ``rows`` = ``detection.rows``, ``options`` the layers."""
    from tls_assist.detection import CropClassifier, detection_stage
    from tls_assist.detection.crop_classifier import proposal_thresholds

    engines = {"onnxruntime-cpu": ("onnxruntime", "CPUExecutionProvider"),
               "onnxruntime-cuda": ("onnxruntime", "CUDAExecutionProvider"),
               "openvino-cpu": ("openvino", "CPUExecutionProvider")}
    if backend not in engines:
        raise ValueError(f"unknown backend {backend!r}")
    engine, provider = engines[backend]
    second = [CropClassifier(c) for c in classifiers]

    def session(path: str | Path) -> OnnxDetector:
        det = OnnxDetector(path, proposal_thresholds(thresholds, second), imgsz=imgsz, nms_iou=nms_iou,
                           threads=threads, backend=engine, provider=provider, rows=rows)
        if engine == "onnxruntime" and det.provider != provider:
            raise RuntimeError("onnxruntime fell back to the CPU")
        return det

    det = session(model)
    other = panorama_model is not None and Path(panorama_model).resolve() != Path(model).resolve()
    single = detection_stage(det, second, thresholds, nms_iou, options)
    pano = options.for_panorama()
    if pano == options and not other:
        return single, single
    return single, detection_stage(session(panorama_model) if other else det, second, thresholds, nms_iou, pano)


def panorama_from(image: np.ndarray | None, hw: tuple[int, int] = PANORAMA_HW) -> np.ndarray:
    """A ``hw`` RGB frame: a real frame resized (content matters little, but NMS load does), else a gradient."""
    import cv2

    h, w = hw
    if image is not None:
        return np.ascontiguousarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_LINEAR))
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(x * 255 // w), (y * 255 // h), np.full_like(x, 128)], axis=2).astype(np.uint8)


def measure_latency(model: str | Path, thresholds: Mapping[str, float], imgsz: int, nms_iou: float,
                    inputs: Mapping[str, np.ndarray], threads: Sequence[int] = (0,), runs: int = 30,
                    warmup: int = 5, backends: Sequence[str] | None = None,
                    classifiers: Sequence[str] = (), rows: float = 1.0,
                    options: StageOptions = StageOptions(), panorama_model: str | Path | None = None
                    ) -> dict[str, Any]:
    """Rows {backend, threads, input, median_ms, p95_ms, ...} for each backend x thread setting x input; the
    panorama's over ``panorama_model`` where given (:func:`make_stages`), on onnxruntime's CPU provider only (the
    other backends run the float build)."""
    if backends is None:
        backends, notes = available_backends()
    else:
        notes = []
    timed = []
    load_before = _loadavg()
    for backend in backends:
        for n_threads in (threads if backend != "onnxruntime-cuda" else threads[:1]):
            try:
                # the panorama is seen as the pipeline sees a stitched one (detection.panorama_focus_imgsz)
                det, pano = make_stages(model, thresholds, imgsz, nms_iou, n_threads, backend, classifiers, rows,
                                        options, panorama_model if backend == "onnxruntime-cpu" else None)
            except Exception as exc:  # a backend that cannot load the model is a note, not a failure
                notes.append(f"{backend} (threads {n_threads}) skipped: {exc}")
                break
            for name, image in inputs.items():
                stage = pano if name == PANORAMA_NAME else det
                ran = layer(stage, OnnxDetector).path
                stats = time_calls(lambda: stage.detect(image), runs, warmup)
                timed.append({"backend": backend, "threads": n_threads, "input": name,
                             "input_hw": list(image.shape[:2]), "model": ran.name, **stats})
                shape = first_pass_input(stage, image.shape[:2]) \
                    if backend == "onnxruntime-cpu" and name == PANORAMA_NAME else None
                if shape is not None:
                    try:
                        timed[-1]["compute_floor"] = compute_floor(ran, shape, n_threads, stats["median_ms"])
                    except Exception as exc:  # noqa: BLE001 - the floor is information; the timing stands
                        notes.append(f"compute floor not measured ({n_threads or 'auto'} threads): {exc}")
    load_after = _loadavg()
    if load_before is not None and load_after is not None and max(load_before, load_after) > 1.5 * _cpus():
        notes.append(f"the machine was busy while timing (1-min load average {load_before:.1f} -> {load_after:.1f} on "
                     f"{_cpus()} CPUs): the times are pessimistic")
    return {"rows": timed, "notes": notes, "loadavg_1m": [load_before, load_after], "cpus": _cpus()}


def _loadavg() -> float | None:
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):  # not on this platform
        return None


def _cpus() -> int:
    return os.cpu_count() or 1
