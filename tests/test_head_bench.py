"""bench head: FLOP count from the layer shapes (checked by hand), the peak-estimate rule on fake
CPUs, and the CLI's JSON on a tiny run (figures present and positive, never their values)."""
from __future__ import annotations

import pytest

from synbench.bench.head import cpu_peak, head_macs
from synbench.perception.head import ConvHead

from conftest import last_json


def test_macs_by_hand():
    # 78x200 -> 39x100 -> 20x50 -> 10x25 -> 10x25 -> 10x25 (ceil(n / stride))
    by_hand = (39 * 100 * 24 * 3 * 25 + 20 * 50 * 36 * 24 * 25 + 10 * 25 * 48 * 36 * 9
               + 10 * 25 * 64 * 48 * 9 + 10 * 25 * 8 * 64 * 9 + 8 * 250 * 8)
    macs, first = head_macs(ConvHead(input_size=(78, 200)))
    assert macs == by_hand == 40_588_000  # 81.2 MFLOP a frame, the issue's ~81
    assert first == 39 * 100 * 24 * 3 * 25


def _cpuinfo(tmp_path, vendor, family, model, flags, mhz=2000.0):
    p = tmp_path / "cpuinfo"
    p.write_text(f"processor\t: 0\nvendor_id\t: {vendor}\ncpu family\t: {family}\nmodel\t\t: {model}\n"
                 f"model name\t: fake\ncpu MHz\t\t: {mhz}\nflags\t\t: {flags}\n")
    return str(p)


@pytest.mark.parametrize("vendor,family,model,flags,per_cycle,bf16", [
    ("AuthenticAMD", 23, 1, "fma avx2", 16, None),             # Zen 1: 2 x 128-bit FMA pipes
    ("AuthenticAMD", 23, 49, "fma avx2", 32, None),            # Zen 2
    ("GenuineIntel", 6, 143, "fma avx2 avx512f avx512_bf16", 64, 128),
    ("AuthenticAMD", 25, 17, "fma avx2 avx512f avx512_bf16", 32, 64),   # Zen 4 double-pumps 512-bit
    ("AuthenticAMD", 26, 2, "fma avx2 avx512f avx512_bf16", 64, 128),   # Zen 5 EPYC (Turin): 512-bit pipes
    ("AuthenticAMD", 26, 36, "fma avx2 avx512f avx512_bf16", 32, 64),   # Zen 5 client (Strix): 2 x 256-bit
])
def test_peak_rule(tmp_path, monkeypatch, vendor, family, model, flags, per_cycle, bf16):
    import synbench.perception.precision as precision
    monkeypatch.setattr(precision, "_onednn_bf16", lambda: False)
    peak = cpu_peak(4, _cpuinfo(tmp_path, vendor, family, model, flags), cpufreq=str(tmp_path / "none"), cpus=2)
    assert peak["fp32_gflops"] == pytest.approx(2 * 2.0 * per_cycle)
    assert peak["bf16_gflops"] == (None if bf16 is None else pytest.approx(2 * 2.0 * bf16))


def test_cli_json(cli, root):
    r = cli("bench", "head", f"root={root}", "bench.head_batch=2", "bench.head_height=33", "bench.head_width=64",
            "bench.head_repeats=1", "bench.head_policy_batch=2", "threads=1", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert set(out["paths"]) >= {"plain", "channels_last", "auto"}
    for row in out["paths"].values():
        assert row["fwd_fps"] > 0 and row["fwd_bwd_fps"] > 0
    assert out["speedup_auto"]["fwd_bwd"] > 0 and out["policy_step"]["batch"] == 2
    assert out["policy_step"]["auto"]["steps_per_s"] > 0
    auto = out["paths"]["auto"]                     # bf16 autocast where the CPU has it natively, else fp32
    pk = out["peak"]["bf16_gflops" if auto["path"].startswith("bf16") else "fp32_gflops"]
    for kind in ("fwd", "fwd_bwd"):                 # the most a compiled head could give: frames/s at the peak / auto's
        at_peak = pk * 1e3 / out["mflop_per_frame"][kind] / auto[f"{kind}_fps"]
        assert out["compiled_vs_auto_at_peak"][kind] == pytest.approx(at_peak, rel=1e-9)
        assert at_peak * auto[f"{kind}_fraction_of_peak"] == pytest.approx(1.0)
