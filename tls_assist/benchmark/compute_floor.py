"""The least time a detector's network can take on this CPU: its multiply-accumulates (MACs) at one input size over
the best rate at which onnxruntime runs a single convolution here (a roofline's compute roof).

A measured latency alone does not say whether a target is within reach: 60 ms for the panorama on a 2-core CPU is
either a matter of tuning or below what the hardware can do for that network at that input. The floor answers
that. Both halves are measured on the machine, nothing is looked up:

* the MACs come from one profiled onnxruntime run of the model at the input shape, without graph optimisations
  (every Conv, MatMul and Gemm with the shapes it ran at; no ``onnx`` package needed);
* the rate is the best of a few compute-bound 3x3 convolutions of the sizes the YOLO backbone runs on the
  panorama, each timed by its fastest run, built here as small ONNX graphs with random weights, in a session
  with the detector's thread count; in float, or for a QDQ (int8) model through onnxruntime's quantised
  convolution.

The floor counts convolution work only (activations, concatenations, resizing and decoding come on top), at the
best rate a lone convolution reached, so a real run is always slower; the share of the floor in the measured time
is how close the network runs to the machine's limit.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tls_assist.detection.onnx_detector import open_session
from tls_assist.onnx_wire import model as onnx_model, node, tensor, value_info

#: (channels, height, width) of 3x3 convolutions like those of YOLO11n's backbone on a 576x1280 input, from its
#: second stage to its last.
RATE_SHAPES = ((32, 144, 320), (64, 72, 160), (128, 36, 80), (256, 18, 40))
#: Operators whose multiply-accumulates are counted.
COUNTED_OPS = ("Conv", "MatMul", "Gemm")
_QDQ_OPS = ("QuantizeLinear", "DequantizeLinear", "QLinearConv", "ConvInteger")
_CPU = ["CPUExecutionProvider"]


def conv_model(channels: int, height: int, width: int, int8: bool = False, seed: int = 0) -> bytes:
    """A serialised ONNX model (opset 17) of one 3x3 convolution, ``channels`` in and out, padding 1, on a float
    input ``[1, channels, height, width]``; with ``int8``, in QDQ form (uint8 activations, int8 weights), which
    onnxruntime runs as a quantised convolution."""
    rng = np.random.default_rng(seed)
    w = (rng.standard_normal((channels, channels, 3, 3)) * 0.05).astype(np.float32)
    b = np.zeros(channels, np.float32)
    shape = (1, channels, height, width)
    pads = (1, 1, 1, 1)
    if not int8:
        nodes = [node("Conv", ["x", "w", "b"], ["y"], pads)]
        inits = [tensor("w", w), tensor("b", b)]
        out = value_info("y", 1, shape)
    else:
        scale, wscale = np.array(1 / 64, np.float32), np.array(0.05 / 32, np.float32)
        nodes = [node("QuantizeLinear", ["x", "s", "z"], ["xq"]),
                 node("DequantizeLinear", ["xq", "s", "z"], ["xd"]),
                 node("DequantizeLinear", ["wq", "ws", "wz"], ["wd"]),
                 node("Conv", ["xd", "wd", "b"], ["yf"], pads),
                 node("QuantizeLinear", ["yf", "s", "z"], ["y"])]
        inits = [tensor("s", scale), tensor("z", np.array(128, np.uint8)), tensor("ws", wscale),
                 tensor("wz", np.array(0, np.int8)), tensor("b", b),
                 tensor("wq", np.clip(np.round(w / wscale), -127, 127).astype(np.int8))]
        out = value_info("y", 2, shape)
    return onnx_model(nodes, inits, [value_info("x", 1, shape)], [out], name="conv")


# --- the work and the rate ------------------------------------------------------------------------------------


def _shape(entry: dict[str, list[int]]) -> list[int]:
    return list(next(iter(entry.values())))


def macs_of(events: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Multiply-accumulates per counted operator type, from an onnxruntime profile's node events: a Conv's
    output elements times its kernel's size (input channels per group x kernel height x width), a MatMul's or a
    Gemm's output elements times the shared dimension."""
    out = {op: 0 for op in COUNTED_OPS}
    for e in events:
        args = e.get("args") or {}
        op = args.get("op_name")
        if e.get("cat") != "Node" or op not in out or not str(e.get("name", "")).endswith("_kernel_time"):
            continue
        ins, outs = args.get("input_type_shape") or [], args.get("output_type_shape") or []
        if len(ins) < 2 or not outs:
            continue
        result, a = _shape(outs[0]), _shape(ins[0])
        if op == "Conv":
            out[op] += int(np.prod(result)) * int(np.prod(_shape(ins[1])[1:]))
        elif op == "MatMul":  # [..., M, K] x [..., K, N]
            out[op] += int(np.prod(result)) * int(a[-1])
        else:  # Gemm: M x K (or K x M, transposed) times K x N; the product of A's dims is M*K either way
            out[op] += int(np.prod(a)) * int(result[-1])
    return out


def network_macs(model: str | Path, input_shape: Sequence[int]) -> dict[str, Any]:
    """{macs, by_op, int8}: the model's multiply-accumulates on one zero input of ``input_shape`` (NCHW), counted
    from a profiled unoptimised run (the graph as exported: no fusion, no layout change); ``int8`` when the graph
    holds quantisation operators."""
    with tempfile.TemporaryDirectory(prefix="tls_floor_") as tmp:
        session = open_session(Path(model), 1, _CPU, "model", optimise_graph=False, profile_dir=tmp)
        session.run(None, {session.get_inputs()[0].name: np.zeros(tuple(input_shape), np.float32)})
        events = json.loads(Path(session.end_profiling()).read_text(encoding="utf-8"))
    ops = {(e.get("args") or {}).get("op_name") for e in events if e.get("cat") == "Node"}
    by_op = macs_of(events)
    return {"macs": sum(by_op.values()), "by_op": by_op, "int8": any(op in ops for op in _QDQ_OPS)}


def conv_rate(threads: int, int8: bool = False, runs: int = 60, warmup: int = 5) -> dict[str, Any]:
    """{macs_per_s, best_shape}: the best rate of the ``RATE_SHAPES`` convolutions in a session with ``threads``
    intra-op threads (0 = onnxruntime's choice), each from its fastest run: a rate the CPU has shown it reaches
    (a median would move the floor with the machine's other load)."""
    best: tuple[float, tuple[int, int, int]] = (0.0, RATE_SHAPES[0])
    for c, h, w in RATE_SHAPES:
        session = open_session(conv_model(c, h, w, int8), threads, _CPU, "convolution")
        feed = {"x": np.random.default_rng(0).random((1, c, h, w), np.float32)}
        for _ in range(warmup):
            session.run(None, feed)
        times = []
        for _ in range(max(1, runs)):
            start = time.perf_counter()
            session.run(None, feed)
            times.append(time.perf_counter() - start)
        rate = c * c * 9 * h * w / min(times)
        best = max(best, (rate, (c, h, w)))
    return {"macs_per_s": best[0], "best_shape": list(best[1])}


def compute_floor(model: str | Path, input_shape: Sequence[int], threads: int,
                  measured_ms: float | None = None) -> dict[str, Any]:
    """The network's MACs at ``input_shape`` over this CPU's best convolution rate (int8 for a QDQ model), as
    {input_shape, gmacs, by_op_gmacs, precision, threads, rate_gmacs_per_s, rate_shape, floor_ms, measured_ms,
    floor_share, disturbed}; ``floor_share`` is floor / measured (None without a measurement); ``disturbed`` when
    the floor exceeds the measured time, i.e. the machine ran slower while the rate was taken than while the
    network was timed (other load), so the floor is too high."""
    counted = network_macs(model, input_shape)
    rate = conv_rate(threads, counted["int8"])
    floor_ms = 1e3 * counted["macs"] / rate["macs_per_s"] if rate["macs_per_s"] > 0 else None
    return {"input_shape": [int(v) for v in input_shape], "gmacs": round(counted["macs"] / 1e9, 3),
            "by_op_gmacs": {k: round(v / 1e9, 3) for k, v in counted["by_op"].items() if v},
            "precision": "int8" if counted["int8"] else "float32", "threads": threads,
            "rate_gmacs_per_s": round(rate["macs_per_s"] / 1e9, 1), "rate_shape": rate["best_shape"],
            "floor_ms": None if floor_ms is None else round(floor_ms, 1),
            "measured_ms": None if measured_ms is None else round(float(measured_ms), 1),
            "floor_share": None if floor_ms is None or not measured_ms else round(floor_ms / measured_ms, 3),
            "disturbed": bool(floor_ms is not None and measured_ms and floor_ms > measured_ms)}


def describe(floor: dict[str, Any]) -> str:
    """One line: 'the network's 5.79 GMAC at 1x3x576x1280 at this CPU's best float32 convolution rate (92.5
    GMAC/s, threads auto) take at least 62.6 ms (76 % of the 81.9 ms measured)'."""
    shape = "x".join(str(v) for v in floor["input_shape"])
    threads = floor["threads"] or "auto"
    text = (f"the network's {floor['gmacs']:.2f} GMAC at {shape} at this CPU's best {floor['precision']} "
            f"convolution rate ({floor['rate_gmacs_per_s']:.1f} GMAC/s, threads {threads}) take at least "
            f"{floor['floor_ms']:.1f} ms")
    if floor.get("floor_share"):
        text += f" ({100 * floor['floor_share']:.0f} % of the {floor['measured_ms']:.1f} ms measured)"
    if floor.get("disturbed"):
        text += "; more than the time measured: the machine was slower while the rate was taken (other load), rerun"
    return text


def floor_note(floor: dict[str, Any]) -> str:
    """The short form, for a target's note: 'compute floor of the first pass 62.6 ms here (5.79 GMAC at
    576x1280, float32 at 92.5 GMAC/s)'."""
    h, w = floor["input_shape"][-2:]
    note = (f"compute floor of the first pass {floor['floor_ms']:.1f} ms here ({floor['gmacs']:.2f} GMAC at "
            f"{h}x{w}, {floor['precision']} at {floor['rate_gmacs_per_s']:.1f} GMAC/s)")
    return note + ("; taken under other load, too high: rerun" if floor.get("disturbed") else "")


__all__ = ["RATE_SHAPES", "conv_model", "macs_of", "network_macs", "conv_rate", "compute_floor", "describe",
           "floor_note"]
