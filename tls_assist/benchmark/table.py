"""The benchmark result as Markdown (what ``tls-assist bench`` prints)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tls_assist.benchmark import compute_floor
from tls_assist.benchmark.machine import one_line

_STAGE_NAMES = {
    "preprocess": "preprocess (BGRA->RGB + stitching)",
    "detection": "detection (fused model)",
    "lights_detection": "lights detection",
    "signs_detection": "signs detection",
    "relevance": "relevance",
    "validation": "validation",
    "signs": "signs (filter + priority)",
    "message": "message",
    "total": "sum of stages",
}


def _f(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}" if abs(value) >= 0.1 or value == 0 else f"{value:.3f}"
    return str(value)


def _shape(shape: Any) -> str:
    if isinstance(shape, list) and shape and isinstance(shape[0], list):
        return " + ".join(_shape(s) for s in shape)
    return "x".join(map(str, shape)) if shape else "-"


def _models(run: dict[str, Any]) -> str:
    parts = []
    for d in run["detectors"]:
        name = Path(d.get("model", d["type"])).name
        parts.append(f"{d['families']}: {name}" + (f" ({d['model_mb']:.0f} MB)" if "model_mb" in d else ""))
    return "; ".join(parts)


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.0%}"


def _row(cells: list[Any]) -> str:
    return "| " + " | ".join(map(str, cells)) + " |"


def markdown(result: dict[str, Any]) -> str:
    out: list[str] = ["# tls-assist bench", ""]
    inp = result["inputs"]
    out.append(f"Machine: {one_line(result['machine'])}. Load average at start "
               f"{result['machine']['load_average_at_start']}, at end {result.get('load_average_at_end')}.")
    share = inp.get("real_content_share")
    share_txt = (f"; real source content front {share['front']:.0%}, left {share['left']:.0%}, right "
                 f"{share['right']:.0%}, the rest padding" if share else "")
    views = ", ".join(f"{n} {v[1]}x{v[0]}" for n, v in inp["views_hwc"].items())
    out.append(f"Input: {len(inp['frames'])} real CARLA frames ({inp['folder']}, {inp['source_hw'][1]}x"
               f"{inp['source_hw'][0]}) turned into synthetic LMDrive three-view ticks by `{inp['method']}` "
               f"({views}, BGRA, source FOV assumed {inp['source_fov_deg']:g} deg{share_txt}).")
    if result.get("command"):
        out.append(f"Command: `{result['command']}`")
    shares = [r["cpu"]["other_cpu_share"] for r in (result.get("ours"), result.get("paper"))
              if r and r.get("cpu", {}).get("other_cpu_share") is not None]
    if shares and max(shares) > 0.03:
        out.append(f"\n**Warning: other processes used up to {max(shares):.0%} of this machine's CPU while ours / "
                   "paper were timed (column 'CPU used by other processes'); the figures may be slowed by them. "
                   "Rerun on an idle machine for clean figures.**")
    out.append("")

    ours, paper = result["ours"], result.get("paper")
    out += ["## End to end (`Pipeline.step(front, left, right)` on BGRA views, after warm-up)", "",
            _row(["configuration", "models", "detector input", "frames (warm-up)", "median ms", "p95 ms", "fps",
                  "peak RSS MiB", "CPU used by other processes"]),
            _row(["---"] * 9)]
    settings = result.get("settings", {})
    changed = ", ".join(f"{k}={v}" for k, v in settings.get("overrides", {}).items())
    if settings.get("config_file"):
        changed = ", ".join(filter(None, [f"--config {settings['config_file']}", changed]))
    ours_name = f"ours (defaults + {changed})" if changed else "ours (shipped defaults)"
    for name, run in ((ours_name, ours), ("paper (YOLO11x lights + YOLO11l signs, random weights)", paper)):
        if run is None:
            continue
        shapes = [d.get("input_shape") for d in run["detectors"]]
        out.append(_row([name, _models(run), _shape(shapes[0]) if shapes else "-",
                         f"{run['frames']} ({run['warmup']})", _f(run["pipeline_ms"]["p50"]),
                         _f(run["pipeline_ms"]["p95"]), _f(run["fps"], 2), _f(run["peak_rss_mb"], 0),
                         _share(run.get("cpu", {}).get("other_cpu_share"))]))
    out.append("")
    tm = result["targets_met"]
    verdict = lambda ok: "-" if ok is None else ("met" if ok else "NOT met")  # noqa: E731
    out.append(f"- ours median {_f(result['pipeline_ms_p50'])} ms (target <= "
               f"{result['targets']['pipeline_ms_p50_max']:g} ms: {verdict(tm['pipeline_ms_p50_max'])})")
    if result.get("ratio") is not None:
        out.append(f"- ratio paper / ours (medians): **{result['ratio']:.1f}x** (target >= "
                   f"{result['targets']['ratio_min']:g}: {verdict(tm['ratio_min'])}); paper median of "
                   f"{paper['frames']} frames")
    else:
        out.append(f"- paper row missing: {result.get('paper_missing', '')}")
    if ours.get("error_count"):
        out.append(f"- ours: {ours['error_count']} frames had errors, e.g. {ours['errors'][0]}")
    out.append(f"- views seen: ours {ours['views']}" + (f", paper {paper['views']}" if paper else "")
               + f"; detections per frame: ours {ours['detections_per_frame']}"
               + (f", paper {paper['detections_per_frame']} (random weights)" if paper else ""))
    out.append("")

    out += ["## Per stage (ms, from `FrameResult.timings_ms`)", "",
            _row(["stage", "ours p50", "ours p95", "paper p50", "paper p95"]), _row(["---"] * 5)]
    keys = list(ours["stages_ms"]) + [k for k in (paper or {}).get("stages_ms", {}) if k not in ours["stages_ms"]]
    keys = [k for k in keys if k != "total"] + ["total"]
    for k in keys:
        o = ours["stages_ms"].get(k, {})
        p = (paper or {}).get("stages_ms", {}).get(k, {})
        out.append(_row([_STAGE_NAMES.get(k, k), _f(o.get("p50"), 2), _f(o.get("p95"), 2), _f(p.get("p50"), 2),
                         _f(p.get("p95"), 2)]))
    out.append(_row(["**end to end** (around `step`)", _f(ours["pipeline_ms"]["p50"], 2),
                     _f(ours["pipeline_ms"]["p95"], 2), _f((paper or {}).get("pipeline_ms", {}).get("p50"), 2),
                     _f((paper or {}).get("pipeline_ms", {}).get("p95"), 2)]))
    out.append("")

    st = result.get("stitching")
    if st:
        h, w = st["panorama_hw"]
        out += [f"## Stitching micro-benchmark (median of {st['runs']} runs, {st['projection']}, {w}x{h} panorama)",
                "", _row(["what", "median ms", "p95 ms"]), _row(["---"] * 3),
                _row([f"stitch three RGB views (target <= {result['targets']['stitch_ms_p50_max']:g} ms: "
                      f"{verdict(tm['stitch_ms_p50_max'])})", _f(st["stitch_ms"]["p50"], 2),
                      _f(st["stitch_ms"]["p95"], 2)]),
                _row(["stitch into a reused buffer", _f(st["stitch_reused_buffer_ms"]["p50"], 2),
                      _f(st["stitch_reused_buffer_ms"]["p95"], 2)]),
                _row(["BGRA->RGB of the three views", _f(st["colour_conversion_ms"]["p50"], 2),
                      _f(st["colour_conversion_ms"]["p95"], 2)]),
                _row(["whole preprocessing from BGRA (conversion, blank checks, stitch)",
                      _f(st["prepare_from_bgra_ms"]["p50"], 2), _f(st["prepare_from_bgra_ms"]["p95"], 2)]),
                _row([f"stitch, {st['other_projection']} projection instead (for comparison)",
                      _f(st["stitch_other_projection_ms"]["p50"], 2), _f(st["stitch_other_projection_ms"]["p95"], 2)]),
                _row(["warp maps, built once per rig", _f(st["maps_build_ms"], 0), "-"]), ""]

    if ours.get("detector_breakdown"):
        out += ["## Detector breakdown (ours, median ms)", "",
                _row(["model", "input", "letterbox (resize + normalise)", "inference", "decode + NMS",
                      "full-resolution windows (coarse-to-fine)", "second look (windows)",
                      "crop classifiers (crops)"]),
                _row(["---"] * 8)]

        def counted(b: dict, ms: str, n: str) -> str:
            return f"{_f(b[ms]['p50'], 2)} ({b[n]})" if ms in b else "-"

        for b in ours["detector_breakdown"]:
            out.append(_row([b["families"], _shape(b["input_shape"]), _f(b["letterbox_ms"]["p50"], 2),
                             _f(b["inference_ms"]["p50"], 2), _f(b["decode_ms"]["p50"], 2),
                             counted(b, "focus_windows_ms", "focus_windows"),
                             counted(b, "lamp_look_ms", "lamp_look_windows"),
                             counted(b, "classify_ms", "classified_boxes")]))
        out.append("")
        for b in ours["detector_breakdown"]:
            if b.get("compute_floor"):
                out += [f"Compute floor ({b['families']}): {compute_floor.describe(b['compute_floor'])}.", ""]
            elif b.get("compute_floor_error"):
                out += [f"Compute floor ({b['families']}): not measured ({b['compute_floor_error']}).", ""]

    out += ["## Inference backends (ours)", "",
            _row(["backend", "provider", "status", "median ms", "p95 ms", "detections / frame", "other CPU"]),
            _row(["---"] * 7)]
    for b in result["backends"]:
        out.append(_row([b["backend"], b.get("provider", "-"), b["status"], _f(b.get("pipeline_ms_p50")),
                         _f(b.get("pipeline_ms_p95")), _f(b.get("detections_per_frame"), 2),
                         _share(b.get("other_cpu_share"))]))
    out.append("")

    if result["threads"]:
        out += ["## Thread settings (ours, `detection.threads`; 0 = onnxruntime chooses)", "",
                "With fewer threads than cores, 'other CPU' includes other processes using the cores left free.",
                "",
                _row(["threads", "frames", "median ms", "p95 ms", "fps", "detection p50 ms", "other CPU"]),
                _row(["---"] * 7)]
        for t in result["threads"]:
            out.append(_row([t["threads"], t["frames"], _f(t["pipeline_ms_p50"]), _f(t["pipeline_ms_p95"]),
                             _f(t["fps"], 2), _f(t["detection_ms_p50"]), _share(t.get("other_cpu_share"))]))
        out.append("")

    if result["variants"]:
        out += ["## Variants of ours (config overrides; the shipped defaults are unchanged)", "",
                _row(["overrides", "detector input", "median ms", "p95 ms", "preprocess p50", "detection p50",
                      "fps", "detections / frame", "other CPU"]), _row(["---"] * 9)]
        for v in result["variants"]:
            out.append(_row([f"`{v['variant']}`", _shape(v["detector_input"]), _f(v["pipeline_ms_p50"]),
                             _f(v["pipeline_ms_p95"]), _f(v["preprocess_ms_p50"], 2), _f(v["detection_ms_p50"]),
                             _f(v["fps"], 2), _f(v["detections_per_frame"], 2), _share(v.get("other_cpu_share"))]))
        out.append("")

    quant = result.get("quantization")
    if quant:
        shipped = quant.get("shipped", "int8")
        out += _pair_table(f"The int8 build (`{quant.get('int8_model', 'tls_detector_int8.onnx')}`) against the "
                           f"float build (same run; ours ran {shipped})", "model",
                           ("detections / frame", lambda q: _f(q["detections_per_frame"], 2)),
                           [(name, quant[name]) for name in ("int8", "float")],
                           f"speedup of int8 over float (medians): {quant['speedup']:.2f}x")

    conc = result.get("concurrent")
    if conc:
        out += _pair_table("Light and sign detection concurrently (paper configuration)", "mode",
                           ("threads per session", lambda c: c["threads_per_session"]),
                           [(mode, conc[mode]) for mode in ("sequential", "concurrent")],
                           f"speedup of concurrent over sequential (medians): {conc['speedup']:.2f}x")
    return "\n".join(out)


def _pair_table(title: str, label: str, extra: tuple[str, Any], entries: list[tuple[str, dict]],
                speedup: str) -> list[str]:
    """Two runs of one benchmark compared: name, one column of their own, the timings, the speed-up line."""
    header, cell = extra
    lines = [f"## {title}", "", _row([label, header, "median ms", "p95 ms", "detection p50 ms", "other CPU"]),
             _row(["---"] * 6)]
    for name, r in entries:
        lines.append(_row([name, cell(r), _f(r["pipeline_ms_p50"]), _f(r["pipeline_ms_p95"]),
                           _f(r["detection_ms_p50"]), _share(r.get("other_cpu_share"))]))
    return lines + ["", speedup, ""]
