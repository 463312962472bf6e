"""What the CPU can do, from the kernel's flag list: the shipped detector's int8 build keeps float's accuracy only
where the CPU has an int8 dot-product instruction.

Without one (AVX2 / AVX-512 CPUs before Cascade Lake, for instance) onnxruntime multiplies uint8 x int8 with
``vpmaddubsw``, whose int16 pair sums saturate with full-range weights: on a 2-core Skylake-class Xeon (AVX-512F,
no VNNI) the int8 build ran slower than the float one (``tls-assist bench`` end to end: 231 vs 181 ms) and lost
small lights (half-size Town02 frames, lights >= 15 px recall 0.758 vs 0.813); on a 2-core AMD EPYC (Zen 3, AVX2)
it ran faster (detection stage 80-91 against 104-127 ms) but lost accuracy (held-out town, all classes F1 0.930
against 0.940), which the same build computed unfused, as a VNNI CPU computes it, does not (0.941). The 7-bit
build (``detection.int8: always``) cannot saturate: 0.938 there.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

#: Flags (as /proc/cpuinfo spells them) of the int8 dot-product instructions onnxruntime's int8 kernels use.
INT8_DOT_FLAGS = frozenset({"avx512_vnni", "avx_vnni", "amx_int8", "asimddp"})


def parse_cpu_flags(cpuinfo: str) -> frozenset[str]:
    """The flags of the first CPU in a /proc/cpuinfo text (``flags`` on x86, ``Features`` on ARM)."""
    line = re.search(r"^(?:flags|Features)\s*:\s*(.+)$", cpuinfo, re.M)
    return frozenset(line.group(1).split()) if line else frozenset()


@functools.cache
def cpu_flags() -> frozenset[str] | None:
    """This machine's CPU flags, or None where the kernel does not list them (not Linux)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    return parse_cpu_flags(text)


def has_int8_dot_product(flags: frozenset[str] | None = None) -> bool:
    """True where the CPU has an int8 dot-product instruction. Where the flags cannot be read it is True: the
    int8 build stays the choice there, as it was before this check."""
    flags = cpu_flags() if flags is None else flags
    return flags is None or bool(flags & INT8_DOT_FLAGS)
