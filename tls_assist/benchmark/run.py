"""The benchmark itself: the same three-view BGRA frames through ``Pipeline.step`` for each configuration.

Phases, in this order (so that the peak memory of "ours" is not inflated by the paper's models or by torch):

1. stitching micro-benchmark: the geometric stitch of the three LMDrive views alone (target <= 3 ms), the colour
   conversion, and the whole preprocessing stage from BGRA;
2. ours: the shipped default config (one fused model), warm-up then timed frames; per-stage p50/p95 from
   ``FrameResult.timings_ms``, end to end around ``step``; a breakdown of the detector (letterbox, inference,
   decode);
3. the same with each ``detection.threads`` setting, each extra onnxruntime provider found (CUDA, TensorRT, ...),
   and each variant of overrides asked for (e.g. a smaller ``detection.imgsz`` or a crop of the panorama);
4. paper: two separate detectors (``detection.light_model`` = YOLO11x, ``detection.sign_model`` = YOLO11l) at the
   same input size, optionally also with the two detectors run concurrently.

Everything is measured, nothing asserted; ``targets`` in the result says which targets were met.
"""

from __future__ import annotations

import copy
import dataclasses
import gc
import os
import time
from collections import Counter, defaultdict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import cv2
import numpy as np

from tls_assist.benchmark import machine as machine_info
from tls_assist.benchmark import paper_models
from tls_assist.benchmark.compute_floor import compute_floor
from tls_assist.benchmark.frames import (METHODS, SOURCE_FOV_DEG, VIEWS, ThreeView, check_source_fov, coverage,
                                         example_frames, load_three_views)
from tls_assist.benchmark.stats import summary
from tls_assist.config import DEFAULT_MODEL, SHIPPED, PipelineConfig, load_config
from tls_assist.detection import (FocusDetector, LampLookDetector, OnnxDetector, TwoStageDetector, first_pass_input,
                                  layer)
from tls_assist.detection.focus import WINDOW
from tls_assist.detection.lamp_look import INPUT_SIDE
from tls_assist.detection.yolo_decode import decode_yolo
from tls_assist.errors import ConfigError
from tls_assist.pipeline import Pipeline
from tls_assist.preprocessing import GeometricStitcher, Preprocessor
from tls_assist.types import VIEW_STITCHED

SCHEMA = "tls-assist-bench/1"
#: Stage keys of ``FrameResult.timings_ms`` in pipeline order ("total" is their sum).
STAGES = ("preprocess", "detection", "lights_detection", "signs_detection", "relevance", "validation", "signs",
          "message", "total")
TARGETS = {"pipeline_ms_p50_max": 80.0, "ratio_min": 10.0, "stitch_ms_p50_max": 3.0}

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass
class BenchOptions:
    frames: int = 30  # timed frames per configuration of ours
    warmup: int = 5
    paper: bool = True
    paper_runs: int = 5  # timed frames of the paper configuration (seconds each on a CPU)
    paper_warmup: int = 1
    paper_models_dir: Path = paper_models.DEFAULT_DIR
    build_paper_models: bool = False
    concurrent: bool = False  # also time the paper's two detectors run concurrently
    threads: tuple[int, ...] = (1, 2, 0)  # detection.threads settings to sweep (0 = the backend chooses)
    providers: bool = True  # time each extra local onnxruntime provider found (CUDA, TensorRT, ...)
    provider: str = "CPUExecutionProvider"  # onnxruntime provider of the headline runs (ours and paper)
    variants: list[tuple[str, dict[str, Any]]] = field(default_factory=list)  # (label, overrides) runs of ours
    variant_frames: int | None = None  # timed frames per thread / provider / variant run (default: frames)
    stitch_runs: int = 200
    config_path: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    frames_dir: Path | None = None
    method: str = "reproject"
    source_fov_deg: float = SOURCE_FOV_DEG
    command: str = ""


# --- configurations ------------------------------------------------------------------------------------------


def make_config(options: BenchOptions, extra: Mapping[str, Any] | None = None) -> PipelineConfig:
    """The config of a run: file, then --set overrides, then ``extra``; colour order is always BGRA (the bench
    delivers CARLA's buffers)."""
    overrides = {**options.overrides, **(extra or {}), "preprocessing.colour_order": "bgra"}
    return load_config(options.config_path, overrides)


def _count(option: str, value: Any, least: int, meaning: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ConfigError(f"{option} must be a whole number >= {least} ({meaning}), got {value!r}")


def check_options(options: BenchOptions) -> None:
    """Every setting in its range (ConfigError naming the option and what it accepts), checked before any work so
    that a typo does not cost a finished run."""
    _count("--frames", options.frames, 1, "timed frames of ours")
    _count("--warmup", options.warmup, 0, "untimed warm-up frames; 0 = none")
    _count("--paper-runs", options.paper_runs, 1, "timed frames of the paper configuration")
    _count("--paper-warmup", options.paper_warmup, 0, "its warm-up frames; 0 = none")
    if options.variant_frames is not None:
        _count("--variant-frames", options.variant_frames, 1, "timed frames per thread / provider / variant run; "
               "leave it out for --frames")
    _count("--stitch-runs", options.stitch_runs, 1, "runs of the stitching micro-benchmark")
    if not options.threads:
        raise ConfigError("--threads needs at least one thread count, e.g. --threads 1,2,0 (0 = the backend "
                          "chooses)")
    for t in options.threads:
        _count("--threads", t, 0, "each a detection.threads setting; 0 = the backend chooses")
    if options.method not in METHODS:
        raise ConfigError(f"--three-view must be one of {', '.join(METHODS)}, got {options.method!r}")
    check_source_fov(options.source_fov_deg, "--source-fov")


@dataclass
class Plan:
    """The config of every run of ours, built (and so validated) before any phase starts."""

    base: PipelineConfig
    threads: dict[int, PipelineConfig]
    variants: list[tuple[str, dict[str, Any], PipelineConfig]]


def plan_configs(options: BenchOptions) -> Plan:
    """Each configuration the benchmark will time for ours: the base (file + --set), one per --threads value
    and one per --variant; a bad key or value fails here, naming the option, not after minutes of timing."""
    base = make_config(options)
    threads = {t: make_config(options, {"detection.threads": t}) for t in dict.fromkeys(options.threads)}
    variants = []
    for label, extra in options.variants:
        try:
            variants.append((label, extra, make_config(options, extra)))
        except ConfigError as exc:
            raise ConfigError(f"--variant {label}: {exc}") from None
    return Plan(base, threads, variants)


def paper_overrides(paths: Mapping[str, Path]) -> dict[str, Any]:
    """The paper's detection stage: its two models on the whole frame, nothing after them (no crop classifiers,
    no second look: those are ours)."""
    return {"detection.light_model": str(Path(paths["lights"]).resolve()),
            "detection.sign_model": str(Path(paths["signs"]).resolve()),
            "detection.rows": 1.0, "detection.lamp_look_windows": 0, "detection.panorama_focus_imgsz": 0,
            "detection.sign_classifier": "none", "detection.light_classifier": "none"}


def _config_facts(config: PipelineConfig) -> dict[str, Any]:
    det, pre = config.detection, config.preprocessing
    # the benchmark's frames are the rig's three views: the panorama's build
    light, sign = config.panorama_model_file(det.light_model), config.panorama_model_file(det.sign_model)
    return {"light_model": light, "sign_model": sign, "fused": Path(light).resolve() == Path(sign).resolve(),
            "imgsz": det.imgsz, "threads": det.threads, "backend": det.backend,
            "panorama_hw": [pre.output_height, pre.output_width], "horizon_row": pre.horizon_row,
            "projection": pre.projection, "stitcher": pre.stitcher, "colour_order": pre.colour_order,
            "lights": config.lights.enabled, "signs": config.signs.enabled}


# --- detectors -----------------------------------------------------------------------------------------------


def _unique(detectors: Mapping[str, Any]) -> list[tuple[str, Any]]:
    seen: dict[int, tuple[str, Any]] = {}
    for family, det in detectors.items():
        if id(det) not in seen:
            seen[id(det)] = ("+".join(f for f, d in detectors.items() if d is det), det)
    return list(seen.values())


class _ConcurrentLights:
    """Light detector that also starts the sign detector on the same image in a worker thread."""

    def __init__(self, lights: Any, signs: Any, pool: ThreadPoolExecutor) -> None:
        self.inner, self.signs, self.pool = lights, signs, pool
        self.class_names = lights.class_names
        self.pending: Future | None = None

    def detect(self, image: np.ndarray):
        self.pending = self.pool.submit(self.signs.detect, image)  # onnxruntime releases the GIL while it runs
        return self.inner.detect(image)


class _ConcurrentSigns:
    """Sign detector that returns what ``_ConcurrentLights`` started (or runs itself if nothing is pending)."""

    def __init__(self, lead: _ConcurrentLights) -> None:
        self.lead = lead
        self.inner = lead.signs
        self.class_names = lead.signs.class_names

    def detect(self, image: np.ndarray):
        pending, self.lead.pending = self.lead.pending, None
        return pending.result() if pending is not None else self.inner.detect(image)


def concurrent_detectors(detectors: Mapping[str, Any], pool: ThreadPoolExecutor) -> dict[str, Any]:
    """``{"lights", "signs"}`` (two different detectors) wrapped so that both run at once on each frame. The
    pipeline still calls lights then signs: ``lights_detection`` then holds the time until the light model is
    done (both run), ``signs_detection`` the rest of the wait for the sign model."""
    lead = _ConcurrentLights(detectors["lights"], detectors["signs"], pool)
    return {"lights": lead, "signs": _ConcurrentSigns(lead)}


def _detector_facts(detectors: Mapping[str, Any], image_hw: tuple[int, int] | None) -> list[dict[str, Any]]:
    facts = []
    for families, det in _unique(detectors):
        inner = layer(det, OnnxDetector) or getattr(det, "inner", det)
        item: dict[str, Any] = {"families": families, "type": type(inner).__name__}
        if isinstance(inner, OnnxDetector):
            item.update(model=str(inner.path), model_mb=round(inner.path.stat().st_size / 2**20, 1),
                        classes=list(inner.model_classes),
                        provider=getattr(inner, "provider", None) or inner.session.get_providers()[0],
                        threads=inner.session.get_session_options().intra_op_num_threads)
            two_stage, look = layer(det, TwoStageDetector), layer(det, LampLookDetector)
            if two_stage is not None:
                item["classifiers"] = [str(c.path) for c in two_stage.classifiers]
            if look is not None:
                item["lamp_look"] = {"windows": look.max_windows, "zoom": look.zoom, "rows": look.rows}
            focus = layer(det, FocusDetector)
            if focus is not None:
                item["focus"] = {"imgsz": focus.max_side, "windows": focus.max_windows}
            if image_hw is not None:
                item["input_shape"] = first_pass_input(det, image_hw)
        facts.append(item)
    return facts


# --- phases --------------------------------------------------------------------------------------------------


def _median_ms(fn: Callable[[int], Any], runs: int) -> dict[str, Any]:
    fn(0)
    times = []
    for i in range(runs):
        start = time.perf_counter()
        fn(i)
        times.append((time.perf_counter() - start) * 1e3)
    return summary(times)


def bench_stitching(config: PipelineConfig, views: Sequence[ThreeView], runs: int = 200) -> dict[str, Any]:
    """The preprocessing stage in parts: stitch alone (RGB views in), colour conversion, the whole stage."""
    pre_cfg = config.preprocessing
    start = time.perf_counter()
    stitcher = GeometricStitcher(pre_cfg)
    build_ms = (time.perf_counter() - start) * 1e3
    rgb = [tuple(cv2.cvtColor(v, cv2.COLOR_BGRA2RGB) for v in tv.views) for tv in views]
    out = np.empty((stitcher.height, stitcher.width, 3), np.uint8)
    pick = lambda i: rgb[i % len(rgb)]  # noqa: E731
    preprocessor = Preprocessor(pre_cfg)
    preprocessor.stitcher  # noqa: B018 - build the maps before timing
    other = "planar" if pre_cfg.projection == "cylindrical" else "cylindrical"
    alt = GeometricStitcher(dataclasses.replace(pre_cfg, projection=other))
    return {
        "projection": pre_cfg.projection,
        "panorama_hw": [stitcher.height, stitcher.width],
        "maps_build_ms": round(build_ms, 1),
        "stitch_ms": _median_ms(lambda i: stitcher.stitch(*pick(i)), runs),
        "stitch_reused_buffer_ms": _median_ms(lambda i: stitcher.stitch(*pick(i), out=out), runs),
        "colour_conversion_ms": _median_ms(
            lambda i: [cv2.cvtColor(v, cv2.COLOR_BGRA2RGB) for v in views[i % len(views)].views], runs),
        "prepare_from_bgra_ms": _median_ms(lambda i: preprocessor.prepare(*views[i % len(views)].views), runs),
        "other_projection": other,
        "stitch_other_projection_ms": _median_ms(lambda i: alt.stitch(*pick(i)), runs),
        "runs": runs,
    }


def run_pipeline(pipeline: Pipeline, views: Sequence[ThreeView], frames: int, warmup: int, log: Log = _quiet,
                 label: str = "") -> dict[str, Any]:
    """Warm-up, then ``frames`` timed ``step(front, left, right)`` calls cycling over ``views``."""
    if pipeline.config.preprocessing.multi_view and pipeline.config.preprocessing.stitcher == "geometric":
        pipeline.preprocessor.stitcher  # noqa: B018 - the one-off maps are paid before driving starts
    for i in range(warmup):
        pipeline.step(*views[i % len(views)].views)
    pipeline.reset()
    gc.collect()
    e2e: list[float] = []
    stages: dict[str, list[float]] = defaultdict(list)
    seen_views: Counter = Counter()
    errors: list[str] = []
    detections = 0
    last = None
    wall = time.perf_counter()
    for i in range(frames):
        tv = views[i % len(views)]
        start = time.perf_counter()
        result = pipeline.step(*tv.views, source=tv.source)
        e2e.append((time.perf_counter() - start) * 1e3)
        for key, value in result.timings_ms.items():
            stages[key].append(value)
        seen_views[result.view] += 1
        detections += len(result.detections)
        if result.error:
            errors.append(result.error)
        last = result
        if log is not _quiet and frames <= 10:
            log(f"  {label} frame {i + 1}/{frames}: {e2e[-1]:.1f} ms")
    wall = time.perf_counter() - wall
    order = [s for s in STAGES if s in stages] + sorted(set(stages) - set(STAGES))
    image_hw = tuple(last.image_size) if last is not None and last.image_size else None
    return {
        "frames": frames, "warmup": warmup,
        "pipeline_ms": summary(e2e),
        "fps": round(frames / wall, 2) if wall > 0 else None,
        "stages_ms": {s: summary(stages[s]) for s in order},
        "views": dict(seen_views), "errors": errors[:3], "error_count": len(errors),
        "detections_per_frame": round(detections / frames, 2) if frames else 0.0,
        "image_hw": list(image_hw) if image_hw else None,
        "detectors": _detector_facts(pipeline.detectors_for(last.view if last is not None else VIEW_STITCHED),
                                     image_hw),
        "_image": last.image if last is not None else None,
        "_view": last.view if last is not None else VIEW_STITCHED,
    }


def detector_breakdown(detectors: Mapping[str, Any], image: np.ndarray, runs: int = 10) -> list[dict[str, Any]]:
    """Median ms of the parts of each ONNX detector on one prepared image: letterbox (resize + normalise into
    the reused input buffer), inference (session.run), decode (boxes, thresholds, NMS)."""
    out = []
    for families, wrapper in _unique(detectors):
        det = layer(wrapper, OnnxDetector)
        if det is None:
            continue
        focus = layer(wrapper, FocusDetector)
        first = focus.shrunk(image) if focus is not None else image  # what the first pass sees
        seen = det.seen(first)  # the frame's own view (a small frame's enlarged view is not broken down)
        hw = seen.shape[:2]
        plan = det.plan(hw)
        feed = {det.input_name: plan.fill(seen)}
        output = det.session.run(None, feed)[0]
        out.append({
            "families": families, "input_shape": list(plan.buffer.shape),
            "letterbox_ms": _median_ms(lambda _: plan.fill(seen), runs),
            "inference_ms": _median_ms(lambda _: det.session.run(None, feed), runs),
            "decode_ms": _median_ms(lambda _: decode_yolo(output, plan, hw, det.thresholds, det.nms_iou), runs),
            "raw_candidates": int(output.shape[-1]),
        })
        if det.backend == "onnxruntime" and det.provider == "CPUExecutionProvider":
            try:
                out[-1]["compute_floor"] = compute_floor(det.path, plan.buffer.shape,
                                                         det.session.get_session_options().intra_op_num_threads,
                                                         out[-1]["inference_ms"]["p50"])
            except Exception as exc:  # noqa: BLE001 - the floor is information; the timings stand
                out[-1]["compute_floor_error"] = str(exc)[:300]
        if focus is not None and first is not image:  # coarse-to-fine: its full-resolution windows
            corners = focus.windows(image, focus.shrunk_pass(image))
            out[-1]["focus_windows"] = len(corners)
            out[-1]["focus_windows_ms"] = _median_ms(lambda _: det.detect_windows(image, corners, WINDOW, WINDOW),
                                                     runs)
        found = (focus if focus is not None else det).detect(image)
        look = layer(wrapper, LampLookDetector)
        if look is not None:
            corners = look.windows(image, found)
            out[-1]["lamp_look_windows"] = len(corners)
            out[-1]["lamp_look_ms"] = _median_ms(lambda _: look.inner.detect_windows(
                image, look.windows(image, found), look.window, INPUT_SIDE), runs)
            found = look.detect(image)
        two_stage = layer(wrapper, TwoStageDetector)
        if two_stage is not None:
            crops = [(c, [d.box for d in found if d.cls in c.family]) for c in two_stage.classifiers]
            out[-1]["classified_boxes"] = sum(len(b) for _, b in crops)
            out[-1]["classify_ms"] = _median_ms(lambda _: [c.probabilities(image, b) for c, b in crops], runs)
    return out


def _pub(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def _phase(label: str, config: PipelineConfig, views: Sequence[ThreeView], frames: int, warmup: int, log: Log,
           detectors: Mapping[str, Any] | None = None, wrap: Callable[[dict], dict] | None = None,
           provider: str | None = None, breakdown: bool = False) -> dict[str, Any]:
    gc.collect()
    machine_info.reset_peak_rss()
    if provider and provider != config.detection.provider:
        config = copy.deepcopy(config)
        config.detection.provider = provider
    pipeline = Pipeline(config, detectors=detectors)
    if wrap is not None:
        same = pipeline.panorama_detectors is pipeline.detectors
        pipeline.detectors = wrap(pipeline.detectors)
        pipeline.panorama_detectors = pipeline.detectors if same else wrap(pipeline.panorama_detectors)
    log(f"{label}: {warmup} warm-up + {frames} timed frames")
    meter = machine_info.CpuMeter()
    result = run_pipeline(pipeline, views, frames, warmup, log, label)
    result["cpu"] = meter.stop()
    result["peak_rss_mb"] = machine_info.peak_rss_mb()
    result["label"] = label
    result["config"] = _config_facts(config)
    if breakdown and result["_image"] is not None:
        result["detector_breakdown"] = detector_breakdown(pipeline.detectors_for(result["_view"]), result["_image"])
    log(f"{label}: median {result['pipeline_ms']['p50']:.1f} ms, p95 {result['pipeline_ms']['p95']:.1f} ms"
        f" (other processes used {_pct(result['cpu']['other_cpu_share'])} of the CPU meanwhile)")
    del pipeline
    return _pub(result)


def _other_build(options: BenchOptions, base: PipelineConfig, ours: dict[str, Any], views: Sequence[ThreeView],
                 frames: int, warmup: int, log: Log, provider: str) -> dict[str, Any] | None:
    """What quantization buys here: when ours ran an int8 build of the shipped model (on the stitched panorama
    the benchmark times, ``detection.int8: auto`` runs int8 on every CPU: the 7-bit build where the CPU has no
    int8 dot products), the same pipeline in float; when ours ran float (``auto`` for single frames on such a CPU,
    with ``preprocessing.multi_view`` off), the 7-bit int8 build (``always``). None for other models and
    backends."""
    det = base.detection
    if SHIPPED not in (det.light_model, det.sign_model):
        return None
    shipped = base.panorama_model_file(SHIPPED)
    forced = dataclasses.replace(base, detection=dataclasses.replace(det, int8="always")).panorama_model_file(SHIPPED)
    if shipped != str(DEFAULT_MODEL):
        other, int8_model = "never", shipped
    elif det.int8 == "auto" and forced != str(DEFAULT_MODEL):  # float by `auto`'s choice: what `always` would buy
        other, int8_model = "always", forced
    else:  # OpenVINO, a GPU, or int8 turned off by the user
        return None
    r = _phase(f"ours, detection.int8={other}", make_config(options, {"detection.int8": other}), views, frames,
               warmup, log, provider=provider)
    int8, flt = (ours, r) if other == "never" else (r, ours)
    return {"int8": _short(int8), "float": _short(flt), "shipped": "int8" if other == "never" else "float",
            "int8_model": Path(int8_model).name,
            "speedup": round(flt["pipeline_ms"]["p50"] / int8["pipeline_ms"]["p50"], 3)}


def _pct(share: float | None) -> str:
    return "?" if share is None else f"{share:.0%}"


def _short(r: dict[str, Any]) -> dict[str, Any]:
    det = r["stages_ms"]
    detection = sum((det[k]["p50"] or 0.0) for k in ("detection", "lights_detection", "signs_detection") if k in det)
    inputs = [d.get("input_shape") for d in r["detectors"]]
    return {"pipeline_ms_p50": r["pipeline_ms"]["p50"], "pipeline_ms_p95": r["pipeline_ms"]["p95"], "fps": r["fps"],
            "preprocess_ms_p50": det.get("preprocess", {}).get("p50"), "detection_ms_p50": round(detection, 3),
            "detector_input": inputs[0] if len(set(map(str, inputs))) == 1 else inputs,
            "frames": r["frames"], "peak_rss_mb": r["peak_rss_mb"],
            "detections_per_frame": r["detections_per_frame"], "other_cpu_share": r["cpu"]["other_cpu_share"],
            "detectors": r["detectors"]}


# --- the whole benchmark ------------------------------------------------------------------------------------


def run_benchmark(options: BenchOptions, log: Log = _quiet,
                  ours_detectors: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """All phases; returns the JSON-ready result (see the README of this folder for the schema).

    ``ours_detectors`` injects ready detectors for "ours" (tests use a stand-in; the thread sweep and provider
    runs are skipped for injected detectors, which have no sessions of their own).
    """
    check_options(options)
    plan = plan_configs(options)  # every run's config checked before the first phase
    machine = machine_info.describe()
    whole = machine_info.CpuMeter()
    head = options.provider
    if head not in machine["backends"]["onnxruntime"]["providers"]:
        raise ConfigError(f"onnxruntime provider {head!r} is not available here; available: "
                          f"{', '.join(machine['backends']['onnxruntime']['providers'])}")
    base = plan.base
    sources = example_frames(options.frames_dir)
    views = load_three_views(sources, base.preprocessing.rig, options.method, options.source_fov_deg)
    result: dict[str, Any] = {
        "schema": SCHEMA, "command": options.command,
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine,
        "inputs": {
            "frames": [p.name for p in sources], "folder": str(sources[0].parent), "source_hw": list(cv2.imread(
                str(sources[0])).shape[:2]),
            "method": options.method, "source_fov_deg": options.source_fov_deg,
            "real_content_share": coverage(base.preprocessing.rig, source_fov_deg=options.source_fov_deg,
                                           method=options.method) if options.method != "crop" else None,
            "views_hwc": {n: list(v.shape) for n, v in zip(VIEWS, views[0].views)},
            "colour_order": "bgra",
            "note": "synthetic three-view ticks made from real single-camera CARLA frames (no real LMDrive "
                    "three-view captures here); see tls_assist/benchmark/frames.py",
        },
        "settings": {"frames": options.frames, "warmup": options.warmup, "paper_runs": options.paper_runs,
                     "paper_warmup": options.paper_warmup, "threads_sweep": list(options.threads),
                     "overrides": {k: v for k, v in options.overrides.items()}, "config_file": options.config_path},
        "targets": dict(TARGETS),
    }

    # 1. stitching
    if base.preprocessing.stitcher == "geometric":
        log(f"stitching micro-benchmark ({options.stitch_runs} runs)")
        result["stitching"] = bench_stitching(base, views, options.stitch_runs)
    else:
        result["stitching"] = None

    # 2. ours
    ours = _phase("ours", base, views, options.frames, options.warmup, log, detectors=ours_detectors,
                  breakdown=True, provider=head)
    result["ours"] = ours
    result["process_peak_rss_mb_after_ours"] = machine_info.process_peak_rss_mb()

    # 3. threads, providers, variants (own sessions only)
    vframes = options.variant_frames if options.variant_frames is not None else options.frames
    vwarm = options.warmup
    threads_rows = []
    if ours_detectors is None:
        for t in options.threads:
            if t == base.detection.threads:
                threads_rows.append({"threads": t, **_short(ours), "same_run_as": "ours"})
                continue
            r = _phase(f"ours threads={t}", plan.threads[t], views, vframes, vwarm, log, provider=head)
            threads_rows.append({"threads": t, **_short(r)})
    result["threads"] = threads_rows

    providers = [{"backend": "onnxruntime", "provider": head, "status": "timed", **_short(ours),
                  "same_run_as": "ours"}]
    ort_info = machine["backends"]["onnxruntime"]
    for p in ort_info["providers"]:
        if p == head:
            continue
        if p not in machine_info.LOCAL_PROVIDERS:
            providers.append({"backend": "onnxruntime", "provider": p, "status": "skipped: not a local backend"})
            continue
        if ours_detectors is not None or not options.providers:
            providers.append({"backend": "onnxruntime", "provider": p, "status": "skipped"})
            continue
        try:
            r = _phase(f"ours {p}", base, views, vframes, vwarm, log, provider=p)
            providers.append({"backend": "onnxruntime", "provider": p, "status": "timed", **_short(r)})
        except Exception as exc:  # noqa: BLE001 - a provider that fails to start is reported, not fatal
            providers.append({"backend": "onnxruntime", "provider": p, "status": f"failed: {exc}"[:300]})
    ov = machine["backends"]["openvino"]
    if not ov["available"]:
        providers.append({"backend": "openvino", "status": f"absent: {ov['reason']}"})
    elif ours_detectors is not None or not options.providers:
        providers.append({"backend": "openvino", "status": "skipped"})
    else:
        for precision in ("default", "f32"):
            try:
                config = make_config(options, {"detection.backend": "openvino", "detection.precision": precision})
                r = _phase(f"ours openvino {precision}", config, views, vframes, vwarm, log)
                providers.append({"backend": f"openvino {ov['version'].split('-')[0]}",
                                  "provider": f"CPU, precision {precision}", "status": "timed", **_short(r)})
            except Exception as exc:  # noqa: BLE001
                providers.append({"backend": "openvino", "provider": precision, "status": f"failed: {exc}"[:300]})
    if not machine["gpus"]:
        providers.append({"backend": "onnxruntime CUDA / TensorRT", "status": "absent: no GPU on this machine"})
    result["backends"] = providers

    variants = []
    for label, extra, config in plan.variants:
        if ours_detectors is not None:
            break
        r = _phase(f"ours {label}", config, views, vframes, vwarm, log, provider=head)
        variants.append({"variant": label, "overrides": extra, **_short(r)})
    result["variants"] = variants
    result["quantization"] = _other_build(options, base, ours, views, vframes, vwarm, log, head) \
        if ours_detectors is None else None

    # 4. paper
    paper = None
    result["paper"] = result["concurrent"] = None
    paths = paper_models.find_paper_models(options.paper_models_dir) if options.paper else None
    if options.paper and paths is None and options.build_paper_models:
        log(f"building the paper's models in {options.paper_models_dir} (in-process, ultralytics)")
        paths = paper_models.build_paper_models(options.paper_models_dir, imgsz=max(base.detection.imgsz, 640),
                                                log=log)
        result["paper_models_built_in_process"] = True
        gc.collect()
    if not options.paper:
        result["paper_missing"] = "paper configuration skipped (--no-paper)"
    elif paths is None:
        result["paper_missing"] = paper_models.missing_message(options.paper_models_dir)
        log(result["paper_missing"])
    else:
        paper_cfg = make_config(options, paper_overrides(paths))
        paper = _phase("paper", paper_cfg, views, options.paper_runs, options.paper_warmup, log, provider=head)
        result["paper"] = paper
        if options.concurrent:
            threads_each = max(1, (machine["cpu"]["usable_cores"] or 2) // 2)
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="signs")
            try:
                conc_cfg = make_config(options, {**paper_overrides(paths), "detection.threads": threads_each})
                conc = _phase("paper concurrent", conc_cfg, views, options.paper_runs, options.paper_warmup, log,
                              wrap=lambda d: concurrent_detectors(d, pool), provider=head)
            finally:
                pool.shutdown(wait=True)
            result["concurrent"] = {
                "sequential": {"threads_per_session": base.detection.threads, **_short(paper)},
                "concurrent": {"threads_per_session": threads_each, **_short(conc)},
                "speedup": round(paper["pipeline_ms"]["p50"] / conc["pipeline_ms"]["p50"], 3),
                "stages_ms": conc["stages_ms"],
            }

    # headline numbers
    stages = {k: {"p50": v["p50"], "p95": v["p95"]} for k, v in ours["stages_ms"].items()}
    result.update({
        "pipeline_ms_p50": ours["pipeline_ms"]["p50"], "pipeline_ms_p95": ours["pipeline_ms"]["p95"],
        "fps": ours["fps"], "peak_rss_mb": ours["peak_rss_mb"], "stages_ms": stages,
        "stitch_ms_p50": result["stitching"]["stitch_ms"]["p50"] if result["stitching"] else None,
        "paper_ms_p50": paper["pipeline_ms"]["p50"] if paper else None,
        "paper_ms_p95": paper["pipeline_ms"]["p95"] if paper else None,
        "paper_stages_ms": {k: {"p50": v["p50"], "p95": v["p95"]} for k, v in paper["stages_ms"].items()}
        if paper else None,
        "ratio": round(paper["pipeline_ms"]["p50"] / ours["pipeline_ms"]["p50"], 2) if paper else None,
    })
    result["targets_met"] = {
        "pipeline_ms_p50_max": result["pipeline_ms_p50"] <= TARGETS["pipeline_ms_p50_max"],
        "ratio_min": None if result["ratio"] is None else result["ratio"] >= TARGETS["ratio_min"],
        "stitch_ms_p50_max": None if result["stitch_ms_p50"] is None
        else result["stitch_ms_p50"] <= TARGETS["stitch_ms_p50_max"],
    }
    result["cpu_during_run"] = whole.stop()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    result["load_average_at_end"] = [round(v, 2) for v in load] if load else None
    return result


__all__ = ["BenchOptions", "run_benchmark", "check_options", "plan_configs", "make_config", "paper_overrides", "concurrent_detectors",
           "bench_stitching", "run_pipeline", "detector_breakdown"]
