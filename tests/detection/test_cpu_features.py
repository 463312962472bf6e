from pathlib import Path

import pytest

from tls_assist.detection.cpu_features import cpu_flags, has_int8_dot_product, parse_cpu_flags

SKYLAKE = "processor\t: 0\nmodel name\t: Intel(R) Xeon(R)\nflags\t\t: fpu sse2 avx2 avx512f avx512bw\n\n" \
          "processor\t: 1\nflags\t\t: fpu sse2 avx2 avx512f avx512bw\n"
SAPPHIRE = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_vnni amx_tile amx_int8 amx_bf16\n"
ALDER = "processor\t: 0\nflags\t\t: avx2 avx_vnni\n"
NEOVERSE = "processor\t: 0\nFeatures\t: fp asimd evtstrm aes asimddp sve\n"
CORTEX_A72 = "processor\t: 0\nFeatures\t: fp asimd evtstrm crc32\n"


@pytest.mark.parametrize("text, flags, int8", [
    (SKYLAKE, {"fpu", "sse2", "avx2", "avx512f", "avx512bw"}, False),
    (SAPPHIRE, {"avx2", "avx512f", "avx512_vnni", "amx_tile", "amx_int8", "amx_bf16"}, True),
    (ALDER, {"avx2", "avx_vnni"}, True),
    (NEOVERSE, {"fp", "asimd", "evtstrm", "aes", "asimddp", "sve"}, True),
    (CORTEX_A72, {"fp", "asimd", "evtstrm", "crc32"}, False),
    ("", set(), False),
])
def test_flags_and_int8_dot_product_from_cpuinfo(text, flags, int8):
    parsed = parse_cpu_flags(text)
    assert parsed == flags
    assert has_int8_dot_product(parsed) is int8


def test_unreadable_flags_keep_the_int8_build(monkeypatch):
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "cpu_flags", lambda: None)
    assert has_int8_dot_product() is True


@pytest.mark.skipif(not Path("/proc/cpuinfo").is_file(), reason="the kernel lists no CPU flags here")
def test_this_machines_flags_come_from_proc_cpuinfo():
    flags = cpu_flags()
    assert flags and flags == parse_cpu_flags(Path("/proc/cpuinfo").read_text())
