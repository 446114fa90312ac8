"""trailnav.cpu: the CPU model and the instruction-set extensions a benchmark records."""

from trailnav import cpu

AVX2_EPYC = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse sse2 avx f16c fma avx2 bmi2 sha_ni vaes
"""
SAPPHIRE_RAPIDS = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz
flags\t\t: fpu avx avx2 avx512f avx512bw avx512_vnni avx512_bf16 avx_vnni amx_bf16 amx_tile amx_int8
"""


def test_an_avx2_only_cpu(tmp_path):
    f = tmp_path / "cpuinfo"
    f.write_text(AVX2_EPYC)
    assert cpu.cpu_model(str(f)) == "AMD EPYC 7B13"
    assert cpu.cpu_flags(str(f)) == ["avx2"]
    assert cpu.isa_summary(cpu.cpu_flags(str(f))) == "AVX2 only"


def test_an_amx_cpu_lists_every_extension_lowest_first(tmp_path):
    f = tmp_path / "cpuinfo"
    f.write_text(SAPPHIRE_RAPIDS)
    assert cpu.cpu_flags(str(f)) == ["avx2", "avx512f", "avx_vnni", "avx512_vnni", "avx512_bf16", "amx_tile",
                                     "amx_bf16", "amx_int8"]
    assert cpu.isa_summary(cpu.cpu_flags(str(f))) == ("AVX2, AVX-512, AVX-VNNI, AVX-512 VNNI, AVX-512 BF16, AMX, "
                                                      "AMX-BF16, AMX-INT8")
    m = cpu.machine(str(f))
    assert m["cpu"].startswith("Intel(R) Xeon(R) Platinum") and m["isa"].endswith("AMX-INT8") and m["cores"] >= 1


def test_no_cpuinfo_is_a_fallback_not_an_error(tmp_path):
    missing = str(tmp_path / "absent")
    assert cpu.cpu_model(missing)  # the platform module's answer
    assert cpu.cpu_flags(missing) == [] and cpu.isa_summary([]) == "no AVX2 (or flags unknown)"


def test_this_machines_flags_are_read():
    with open("/proc/cpuinfo") as f:
        text = f.read()
    assert ("avx2" in text.split()) == ("avx2" in cpu.cpu_flags())
