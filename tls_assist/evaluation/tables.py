"""Markdown rendering of ``tls-assist eval`` results (the structure of :func:`runner.run_eval`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from tls_assist.benchmark.compute_floor import describe
from tls_assist.detection.enlarge import MAX_ENLARGEMENT, SMALL_PX
from tls_assist.evaluation.latency import PANORAMA_NAME
from tls_assist.evaluation.metrics import LIGHT, LIGHT_10_15, LIGHT_GE15, SIGN, SIZE_BUCKETS
from tls_assist.types import LIGHT_STATES, SIGN_CLASSES


def fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(v) if not isinstance(v, str) else v for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _lat(model: Mapping[str, Any], inp: str, backend: str = "onnxruntime-cpu") -> str:
    rows = [r for r in model["latency"]["rows"] if r["backend"] == backend and r["input"] == inp]
    if not rows:
        return "-"
    r = rows[0]
    ran = r.get("model")  # the pipeline's panorama may run another build of the shipped model (detection.int8)
    other = f", `{ran}`" if ran and ran != Path(model["model"]).name else ""
    return f"{r['median_ms']:.1f} ({r['p95_ms']:.1f}){other}"


def by_family(results: Mapping[str, Any]) -> bool:
    """True when the dataset labels families without states or types: its headline figures are the families'."""
    return any(m["metrics"].get("generic_gt") for m in results["models"])


def overall_table(results: Mapping[str, Any]) -> str:
    models = results["models"]
    native = sorted({r["input"] for m in models for r in m["latency"]["rows"] if r["input"] != PANORAMA_NAME})
    families = by_family(results)
    header = ["model", "params (M)", "file (MB)", "imgsz", "P", "R", "F1", "mAP50", "mAP50-95",
              *(["lights (any state) AP50", "signs (any type) AP50"] if families else ["lights mAP50", "signs mAP50"]),
              "light det. R", "sign det. R", "state acc.", "ORT CPU 720x1280 ms, median (p95)"]
    header += [f"ORT CPU {n} ms" for n in native]
    rows = []
    for m in models:
        met = m["metrics"]
        g = met["groups"]
        ld, sd = met.get("light_detection") or {}, met.get("sign_detection") or {}
        a = met.get("families", {}) if families else g.get("all", {})
        per_family = [ld.get("ap50"), sd.get("ap50")] if families else [g.get("lights", {}).get("map50"),
                                                                         g.get("signs", {}).get("map50")]
        params = m["info"].get("params")
        row = [f"{m['name']} (`{m['model']}`)", None if params is None else params / 1e6, m["info"]["file_mb"],
               results["settings"]["imgsz"], a.get("precision"), a.get("recall"), a.get("f1"), a.get("map50"),
               a.get("map50_95"), *per_family, ld.get("recall"), sd.get("recall"),
               (ld.get("confusion") or {}).get("state_accuracy"), _lat(m, PANORAMA_NAME)]
        row += [_lat(m, n) for n in native]
        rows.append(row)
    return table(header, rows)


def class_table(model: Mapping[str, Any]) -> str:
    met = model["metrics"]
    header = ["class", "GT", "pred", "TP", "FP", "P", "R", "F1", "AP50", "AP50-95", "conf", "best F1 (at conf)"]
    rows = []
    for name, r in met["classes"].items():
        best = "-" if r["f1_max"] is None else f"{r['f1_max']:.3f} ({r['conf_at_f1_max']:.2f})"
        rows.append([name, r["gt"], r["pred"], r["tp"], r["fp"], r["precision"], r["recall"], r["f1"], r["ap50"],
                     r["ap50_95"], r["conf"], best])
    for key, view in (("light_detection", LIGHT), ("sign_detection", SIGN)):
        v = met.get(key)
        if v:
            best = "-" if v["f1_max"] is None else f"{v['f1_max']:.3f} ({v['conf_at_f1_max']:.2f})"
            rows.append([f"**{VIEW_LABELS[view]}**", v["gt"], v["pred"], v["tp"], v["fp"], v["precision"],
                         v["recall"], v["f1"], v["ap50"], v["ap50_95"], "per class", best])
    for gname, g in met["groups"].items():
        rows.append([f"**{gname}** ({g['classes_with_gt']} cl. with GT)", g["gt"], g["pred"], g["tp"], g["fp"],
                     g["precision"], g["recall"], g["f1"], g["map50"], g["map50_95"], "", ""])
    return table(header, rows)


#: How the class-agnostic light views read in the tables.
VIEW_LABELS = {LIGHT: f"{LIGHT} (any state)", LIGHT_GE15: f"{LIGHT} (any state) >= 15 px",
               LIGHT_10_15: f"{LIGHT} (any state) 10-15 px", SIGN: f"{SIGN} (any type)"}


def _cell(value: float | None, n: int) -> str:
    return f"{fmt(value, 2)} ({n})" if n else "- (0)"


def bucket_table(model: Mapping[str, Any]) -> str:
    buckets = model["metrics"]["size_buckets"]
    names = [b for b, _, _ in SIZE_BUCKETS]
    header = ["view"] + [f"R {b}" for b in names] + [f"P {b}" for b in names]
    order = [LIGHT, *LIGHT_STATES, SIGN, "signs", *SIGN_CLASSES]
    rows = []
    for view in [v for v in order if v in buckets] + [v for v in buckets if v not in order]:
        b = buckets[view]
        label = VIEW_LABELS.get(view, view)
        if all(b[k]["gt"] == 0 and b[k]["pred"] == 0 for k in names):
            continue
        rows.append([label] + [_cell(b[k]["recall"], b[k]["gt"]) for k in names]
                    + [_cell(b[k]["precision"], b[k]["pred"]) for k in names])
    return table(header, rows)


def confusion_table(model: Mapping[str, Any]) -> str:
    ld = model["metrics"].get("light_detection")
    if not ld:
        return "(the model has no light classes)"
    conf = ld["confusion"]
    rows = [[f"GT {r}" if r != "(none)" else "no light (FP)"] + [conf["matrix"][r][c] for c in conf["cols"]]
            for r in conf["rows"]]
    out = table(["GT \\ predicted"] + conf["cols"], rows)
    by_h = conf["matched_by_height"]
    acc = ", ".join(f"{b}: {fmt(v['state_accuracy'])} ({v['matched']})" for b, v in by_h.items())
    unstated = conf.get("without_state") or {}
    apart = (f"\n\n{unstated['gt']} GT lights name no state (generic labels): {unstated['found']} of them found, "
             "left out of the matrix" if unstated.get("gt") else "")
    return (f"{out}\n\nState accuracy of matched lights: {fmt(conf['state_accuracy'])} "
            f"({conf['correct']}/{conf['matched']}); by GT height: {acc}{apart}")


def origin_table(model: Mapping[str, Any]) -> str:
    """P / R / F1 per origin of the ground truth (CARLA's own objects, pasted icons, GTSRB crops, real heads)."""
    rows = []
    for origin, per in model["metrics"].get("by_origin", {}).items():
        for view, r in per.items():
            rows.append([origin, VIEW_LABELS.get(view, view), r["gt"], r["tp"], r["fp"], r["precision"], r["recall"], r["f1"]])
    return table(["origin", "class", "GT", "TP", "FP", "P", "R", "F1"], rows)


def targets_table(model: Mapping[str, Any]) -> str:
    rows = []
    for t in model["targets"]:
        status = {True: "PASS", False: "FAIL", None: "n/a"}[t["pass"]]
        interval = t.get("interval_95")
        rows.append([t["name"], t["value"], f"{interval[0]:.3f}-{interval[1]:.3f}" if interval else "-",
                     f"{t['op']} {t['target']:g}", status, t["margin"], t["n"], t["note"]])
    return table(["target", "value", "95 % interval", "required", "result", "margin", "n", "note"], rows)


def latency_table(model: Mapping[str, Any]) -> str:
    rows = [[r["backend"], str(r["threads"] or "auto"), r["input"], f"`{r['model']}`" if r.get("model") else "-",
             f"{r['median_ms']:.1f}", f"{r['p95_ms']:.1f}", r["runs"],
             f"{r['compute_floor']['floor_ms']:.1f}" if r.get("compute_floor") else "-"]
            for r in model["latency"]["rows"]]
    out = table(["backend", "threads", "input", "model", "median ms", "p95 ms", "runs", "compute floor ms"], rows) \
        if rows else "(not measured)"
    notes = list(model["latency"].get("notes") or [])
    notes += [f"compute floor ({r['backend']}, threads {r['threads'] or 'auto'}, {r['input']}): "
              f"{describe(r['compute_floor'])}" for r in model["latency"]["rows"] if r.get("compute_floor")]
    return out + ("".join(f"\n\n* {n}" for n in notes) if notes else "")


def render(results: Mapping[str, Any]) -> str:
    ds = results["dataset"]
    s = results["settings"]
    parts = [
        f"## Detector evaluation: {ds['root']} split `{ds['split']}` ({ds['images']} images, {ds['boxes']} boxes)",
        f"imgsz {s['imgsz']}, NMS IoU {s['nms_iou']}, AP: {s['ap_method']} 101-point, IoU 0.50:0.95; "
        f"P/R/F1 at IoU 0.5 at the operating thresholds; mAP over classes with GT; groups pool counts.",
        *(f"* {n}" for n in ds.get("notes", [])),
        "* second stage: " + (", ".join(f"`{Path(c).name}`" for c in s.get("classifiers", [])) or "none (detector only)"),
        f"* the detector sees the top {s.get('rows', 1.0)} of each frame",
        "* coarse pass for large objects: " + (f"the frame shrunk {s['coarse_factor']}x more"
                                               if s.get("coarse_factor", 0) > 1 else "off"),
        "* large frames: " + (f"longer than {s['focus_imgsz']} px seen shrunk to it, small proposals at full "
                              "resolution (coarse-to-fine)" if s.get("focus_imgsz") else "seen at full resolution"),
        "* the latency rows' panorama: " + (f"seen shrunk to {s['panorama_focus_imgsz']} px, small proposals at full "
                                            "resolution, as the pipeline sees a stitched one"
                                            if s.get("panorama_focus_imgsz") else "seen at full resolution"),
        "* small frames: " + (f"also seen enlarged toward a longest side of {s['min_imgsz']} px (at most "
                              f"{MAX_ENLARGEMENT:g}x), for objects under {SMALL_PX:.0f} px" if s.get("min_imgsz")
                              else "seen as they are"),
        "* small lights in frames seen at their own scale (and in the enlarged view): " + (
            f"up to {s['small_light_windows']} windows around small light proposals seen enlarged "
            f"{MAX_ENLARGEMENT:g}x, their lights under {SMALL_PX:.0f} px added" if s.get("small_light_windows")
            else "seen as they are"),
        "* second look at lit lamps: " + (f"up to {s['lamp_look_windows']} windows per frame, enlarged "
                                          f"{s['lamp_look_zoom']}x, top {s['lamp_look_rows']} of the frame"
                                          if s.get("lamp_look_windows") else "off"),
        "* underexposed frames: " + (f"brightened when their 99th-percentile luminance is under {s['dark_below']:g}, "
                                     "as the pipeline's preprocessing does" if s.get("dark_below") else "seen as they are"),
        *([] if s.get("optimise_graph", True) else [
            "* onnxruntime's graph optimisations off: an int8 model computes as on a CPU with int8 dot products "
            "(VNNI, AMX), up to rounding; latency not measured"]),
        "### Models (Table I)",
        *(["P / R / F1 / mAP of the families (light, sign: any state or type), as the dataset's labels name "
           "no state or type"] if by_family(results) else []),
        overall_table(results),
    ]
    for m in results["models"]:
        parts += [f"### {m['name']}: `{m['model']}`"]
        parts += [f"* {n}" for n in m.get("class_notes", [])]
        if m.get("brightened"):
            parts += [f"* {m['brightened']} underexposed frame(s) brightened"]
        parts += ["#### Per class", class_table(m),
                  "#### By object height (px of the evaluated image): recall by GT height, precision by "
                  "prediction height, value (count)", bucket_table(m),
                  "#### Light state confusion (class-agnostic matches, IoU 0.5, operating point)",
                  confusion_table(m)]
        if m["metrics"].get("by_origin"):
            parts += ["#### By origin of the ground truth (false alarms on background count for every origin)",
                      origin_table(m)]
        parts += ["#### Latency (the detection stage: letterbox, inference, decode + NMS, second look, classifiers)",
                  latency_table(m),
                  "#### Targets", targets_table(m)]
        if m.get("contact_sheets"):
            parts += ["#### Contact sheets of the errors (operating point, largest first)",
                      "\n".join(f"* {key.replace('_', ' ')}: {e['count']} in `{e['file']}`"
                                + (f" ({e['confusions']} on an object of another class)" if "confusions" in e else "")
                                for key, e in m["contact_sheets"]["sheets"].items())]
    return "\n\n".join(parts) + "\n"
