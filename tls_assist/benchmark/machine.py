"""What the benchmark ran on: CPU, cores, memory, OS, library versions, inference backends, GPU, load."""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tls_assist.detection.cpu_features import parse_cpu_flags

#: onnxruntime providers that run the model on this machine (Azure is a remote endpoint, not a local backend).
LOCAL_PROVIDERS = ("CPUExecutionProvider", "CUDAExecutionProvider", "TensorrtExecutionProvider",
                   "OpenVINOExecutionProvider", "DmlExecutionProvider", "CoreMLExecutionProvider",
                   "ROCMExecutionProvider", "MIGraphXExecutionProvider")
_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8",
          "neon", "asimd", "asimddp")


def _read(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def cpu_info() -> dict[str, Any]:
    text = _read("/proc/cpuinfo")
    model = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    flags = parse_cpu_flags(text)
    cores = {(p, c) for p, c in re.findall(r"physical id\s*:\s*(\d+).*?core id\s*:\s*(\d+)", text, re.S)}
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    return {
        "model": model.group(1).strip() if model else (platform.processor() or platform.machine()),
        "arch": platform.machine(),
        "logical_cores": os.cpu_count(),
        "physical_cores": len(cores) or None,
        "usable_cores": usable,
        "flags": [f for f in _FLAGS if f in flags],
    }


def memory_gib() -> float | None:
    m = re.search(r"^MemTotal:\s+(\d+) kB", _read("/proc/meminfo"), re.M)
    return round(int(m.group(1)) / 2**20, 1) if m else None


def gpu_info() -> list[str]:
    """GPU names from nvidia-smi, if there is one."""
    exe = shutil.which("nvidia-smi")
    if not exe:
        return []
    try:
        out = subprocess.run([exe, "--query-gpu=name,memory.total", "--format=csv,noheader"], capture_output=True,
                             text=True, timeout=10, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [line.strip() for line in out.splitlines() if line.strip()]


def backends() -> dict[str, Any]:
    """Inference backends found here: onnxruntime with its providers, and whether openvino is importable."""
    import onnxruntime as ort

    available = list(ort.get_available_providers())
    out: dict[str, Any] = {
        "onnxruntime": {"version": ort.__version__, "providers": available,
                        "local_providers": [p for p in available if p in LOCAL_PROVIDERS]},
    }
    if importlib.util.find_spec("openvino") is not None:
        try:
            import openvino

            out["openvino"] = {"available": True, "version": getattr(openvino, "__version__", "?")}
        except Exception as exc:  # noqa: BLE001 - a broken install is reported, not fatal
            out["openvino"] = {"available": False, "reason": f"installed but not importable: {exc}"}
    else:
        out["openvino"] = {"available": False, "reason": "not installed (pip install -e '.[openvino]')"}
    return out


def describe() -> dict[str, Any]:
    """The machine, as recorded in the benchmark's JSON."""
    import cv2
    import numpy as np

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpu": cpu_info(),
        "memory_gib": memory_gib(),
        "gpus": gpu_info(),
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "backends": backends(),
        "load_average_at_start": [round(v, 2) for v in load] if load else None,
    }


def one_line(machine: dict[str, Any]) -> str:
    cpu = machine["cpu"]
    ort = machine["backends"]["onnxruntime"]
    gpus = ", ".join(machine["gpus"]) or "no GPU"
    flags = "/".join(cpu["flags"]) or "-"
    return (f"{cpu['model']} ({cpu['arch']}, {cpu['usable_cores']} usable of {cpu['logical_cores']} logical cores, "
            f"{flags}), {machine['memory_gib']} GiB RAM, {gpus}; {machine['os']}; Python {machine['python']}, "
            f"onnxruntime {ort['version']}, OpenCV {machine['opencv']}, numpy {machine['numpy']}")


# --- memory ----------------------------------------------------------------------------------------------------


def reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux >= 4.0: ``5 > /proc/self/clear_refs``), so the
    next ``peak_rss_mb`` is the peak of one phase. False where that is not possible (the peak is then the
    process's since start)."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    """Peak resident set size in MiB: VmHWM (resettable) where available, else getrusage's ru_maxrss."""
    m = re.search(r"^VmHWM:\s+(\d+) kB", _read("/proc/self/status"), re.M)
    if m:
        return round(int(m.group(1)) / 1024, 1)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(rss / 2**20 if sys.platform == "darwin" else rss / 1024, 1)


def process_peak_rss_mb() -> float:
    """The process's peak since start (getrusage ru_maxrss; never reset)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(rss / 2**20 if sys.platform == "darwin" else rss / 1024, 1)


# --- other load on the machine -----------------------------------------------------------------------------------


def _busy_seconds() -> float | None:
    """Busy CPU time of the whole machine (all cores, all processes) in seconds, from /proc/stat."""
    line = _read("/proc/stat").split("\n", 1)[0].split()
    if not line or line[0] != "cpu":
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(v) for v in line[1:9])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def _own_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class CpuMeter:
    """How much of the machine's CPU OTHER processes used while a phase ran (timings taken next to a busy
    neighbour are not comparable). ``stop()`` -> {other_cpu_share: 0..1 of all cores, own_cpu_cores: cores this
    process kept busy on average}; None values where /proc/stat is not available."""

    def __init__(self) -> None:
        self.start_wall = time.perf_counter()
        self.start_busy = _busy_seconds()
        self.start_own = _own_seconds()

    def stop(self) -> dict[str, float | None]:
        wall = time.perf_counter() - self.start_wall
        busy = _busy_seconds()
        own = _own_seconds() - self.start_own
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        if busy is None or self.start_busy is None or wall <= 0:
            return {"other_cpu_share": None, "own_cpu_cores": round(own / wall, 2) if wall > 0 else None}
        total = os.cpu_count() or cores
        other = max(0.0, (busy - self.start_busy) - own)
        return {"other_cpu_share": round(min(1.0, other / (wall * total)), 3), "own_cpu_cores": round(own / wall, 2)}
