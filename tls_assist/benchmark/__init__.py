"""``tls-assist bench``: speed of the pipeline on the LMDrive three-view rig, ours against the paper's models.

Modules: ``frames`` (three-view BGRA ticks from the real CARLA frames), ``paper_models`` (YOLO11x + YOLO11l with
random weights, as ONNX), ``run`` (the phases), ``stats``, ``machine``, ``compute_floor`` (the least time the
network can take on this CPU), ``table`` (Markdown) and ``cli``.
"""

from tls_assist.benchmark.cli import main

__all__ = ["main"]
