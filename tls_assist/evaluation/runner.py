"""Run one model over an evaluation set and collect metrics, latency, size and targets (the Python API behind
``tls-assist eval``)."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from tls_assist.benchmark.compute_floor import floor_note
from tls_assist.detection.stage import StageOptions
from tls_assist.evaluation import latency as lat
from tls_assist.evaluation.contact_sheet import write_contact_sheets
from tls_assist.evaluation.dataset import EvalDataset, map_classes
from tls_assist.evaluation.metrics import ImageData, check_targets, evaluate, json_ready
from tls_assist.types import ALL_CLASSES, family

#: Ultralytics' validation settings: every box down to confidence 0.001, at most 300 per image.
EVAL_MIN_CONF = 0.001
MAX_DET = 300


@dataclass
class EvalSettings:
    thresholds: dict[str, float]  # operating confidence per class
    imgsz: int = 1280
    nms_iou: float = 0.5
    threads: list[int] = field(default_factory=lambda: [0])
    min_conf: float = EVAL_MIN_CONF
    max_det: int = MAX_DET
    ap_method: str = "coco"
    latency_runs: int = 30
    latency_warmup: int = 5
    limit: int | None = None
    progress: bool = False
    contact_sheets: str | None = None  # folder for the error contact sheets of each model (None = none)
    classifiers: list[str] = field(default_factory=list)  # crop classifiers of the second stage (none = off)
    rows: float = 1.0  # top fraction of each frame the detector sees (detection.rows)
    stage: StageOptions = StageOptions()  # the layers around the detector session (all off by default)
    dark_below: float = 0.0  # underexposed frames brightened as preprocessing does (preprocessing.dark_below; 0 = off)
    optimise_graph: bool = True  # onnxruntime's graph optimisations (off: int8 as a CPU with int8 dot products does it)
    # the build the latency rows' panorama runs in place of the row's model, as the pipeline's stitched panorama
    # does for the shipped default (detection.int8); None = the row's own model
    panorama_model: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"thresholds": self.thresholds, "imgsz": self.imgsz, **self.stage.to_json(), "nms_iou": self.nms_iou,
                "threads": self.threads, "min_conf": self.min_conf, "max_det": self.max_det,
                "ap_method": self.ap_method, "latency_runs": self.latency_runs,
                "latency_warmup": self.latency_warmup, "limit": self.limit,
                "contact_sheets": self.contact_sheets, "classifiers": self.classifiers,
                "rows": self.rows, "dark_below": self.dark_below, "optimise_graph": self.optimise_graph,
                "panorama_model": self.panorama_model}


def predict(detector: Any, dataset: EvalDataset, to_model: np.ndarray, max_det: int = MAX_DET,
            limit: int | None = None, progress: bool = False, dark_below: float = 0.0
            ) -> tuple[list[ImageData], np.ndarray | None, list, int]:
    """Detections and GT of every image, classes as indices into ``detector.model_classes``; underexposed
    images brightened first, as the pipeline's preprocessing does (``dark_below``).
    Returns (images, first RGB image, list of (h, w), how many images were brightened)."""
    from tqdm import tqdm

    from tls_assist.preprocessing.exposure import brighten_if_dark

    index = {c: i for i, c in enumerate(detector.model_classes)}
    samples = dataset.samples[:limit] if limit else dataset.samples
    out, sizes, first, brightened = [], [], None, 0
    for sample in tqdm(samples, unit="img", file=sys.stderr, disable=not progress, dynamic_ncols=True):
        image, gt = sample.load()
        image, why = brighten_if_dark(image, dark_below)
        brightened += bool(why)
        if first is None:
            first = image
        sizes.append(image.shape[:2])
        dets = detector.detect(image)[:max_det]
        g_cls = to_model[sample.cls] if len(sample.cls) else np.zeros(0, np.int64)
        keep = g_cls >= 0
        origins = None if sample.origins is None else [o for o, k in zip(sample.origins, keep) if k]
        out.append(ImageData.make(gt[keep], g_cls[keep], [d.box for d in dets], [d.conf for d in dets],
                                  [index[d.cls] for d in dets], origins, sample.image_path.name))
    return out, first, sizes, brightened


def evaluate_model(model: str | Path, dataset: EvalDataset, settings: EvalSettings) -> dict[str, Any]:
    """Everything ``tls-assist eval`` reports for one model (JSON-ready)."""
    from tls_assist.detection import CropClassifier, OnnxDetector, detection_stage

    info = lat.model_info(model)
    # one low-confidence run gives AP and (filtered at the operating thresholds) P/R/F1, see metrics
    low = {c: min(settings.min_conf, float(settings.thresholds.get(c, 0.25))) for c in ALL_CLASSES}
    session = OnnxDetector(model, low, imgsz=settings.imgsz, nms_iou=settings.nms_iou, threads=settings.threads[0],
                           rows=settings.rows, optimise_graph=settings.optimise_graph)
    classes = list(session.model_classes)
    operating = {c: float(settings.thresholds.get(c, 0.25)) for c in classes}
    classifiers = [CropClassifier(c) for c in settings.classifiers]
    # the second look decides what is covered at the operating thresholds, not at `low`
    detector = detection_stage(session, classifiers, low, settings.nms_iou, settings.stage, operating)
    cmap = map_classes(dataset, classes)
    images, first, sizes, brightened = predict(detector, dataset, cmap.to_model, settings.max_det, settings.limit,
                                               settings.progress, settings.dark_below)
    report = evaluate(images, cmap.eval_classes, operating, settings.ap_method)
    sheets = None
    if settings.contact_sheets:
        samples = dataset.samples[:settings.limit] if settings.limit else dataset.samples
        groups = {f: {c for c in cmap.eval_classes if family(c) == f} for f in ("lights", "signs")}
        sheets = write_contact_sheets(Path(settings.contact_sheets), Path(model).stem, samples, images,
                                      cmap.eval_classes, [operating.get(c, np.inf) for c in cmap.eval_classes],
                                      groups, by_family=bool(cmap.generic))

    latency: dict[str, Any] = {"rows": [], "notes": []}
    if settings.latency_runs > 0:
        inputs = {lat.PANORAMA_NAME: lat.panorama_from(first)}
        if sizes:
            hw = max(set(map(tuple, sizes)), key=sizes.count)
            if tuple(hw) != lat.PANORAMA_HW:
                inputs[f"{hw[0]}x{hw[1]}"] = first if first is not None and first.shape[:2] == hw else \
                    lat.panorama_from(first, hw)
        latency = lat.measure_latency(model, operating, settings.imgsz, settings.nms_iou, inputs, settings.threads,
                                      settings.latency_runs, settings.latency_warmup,
                                      classifiers=settings.classifiers, rows=settings.rows, options=settings.stage,
                                      panorama_model=settings.panorama_model)
    panorama = [r for r in latency["rows"] if r["backend"] == "onnxruntime-cpu" and r["input"] == lat.PANORAMA_NAME]
    pano_ms = panorama[0]["median_ms"] if panorama else None
    floor = panorama[0].get("compute_floor") if panorama else None
    targets = check_targets(report, pano_ms, floor_note(floor) if floor else "")
    return {
        "model": str(model),
        "name": lat.model_size_name(info),
        "info": info,
        "classes": classes,
        "class_notes": cmap.notes(),
        "frame_sizes": sorted({f"{h}x{w}" for h, w in sizes}),
        "brightened": brightened,
        "metrics": json_ready(report),
        "latency": latency,
        "panorama_median_ms": pano_ms,
        "targets": targets,
        "contact_sheets": sheets,
    }


def operating_thresholds(light_conf: Mapping[str, float], sign_conf: Mapping[str, float],
                         override: float | None = None) -> dict[str, float]:
    out = {**{k: float(v) for k, v in light_conf.items()}, **{k: float(v) for k, v in sign_conf.items()}}
    if override is not None:
        out = {k: float(override) for k in out}
    return out


def run_eval(models: Sequence[str | Path], dataset: EvalDataset, settings: EvalSettings) -> dict[str, Any]:
    return {
        "dataset": dataset.describe(),
        "settings": settings.to_json(),
        "models": [evaluate_model(m, dataset, settings) for m in models],
    }
