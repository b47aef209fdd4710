"""resolve_perf: the auto rule from CPU flags, explicit choices, layouts, autocast and the fp32 cast
before the cell."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import synbench.perception.precision as precision
from synbench.errors import UserError
from synbench.perception.head import ConvHead, frames_to_tensor
from synbench.perception.precision import cpu_bf16, cpu_flags, resolve_perf


@pytest.fixture
def cpuinfo(tmp_path, monkeypatch):
    """Write a fake /proc/cpuinfo with the given flags; oneDNN's own probe is switched off."""
    monkeypatch.setattr(precision, "_onednn_bf16", lambda: False)

    def make(flags: str):
        p = tmp_path / "cpuinfo"
        p.write_text(f"processor\t: 0\nmodel name\t: test\nflags\t\t: {flags}\n\nprocessor\t: 1\nflags\t\t: fpu\n")
        return p
    return make


def test_flags_read_from_first_cpu(cpuinfo):
    assert cpu_flags(cpuinfo("fpu avx2 fma")) == {"fpu", "avx2", "fma"}
    assert cpu_flags("/nonexistent/cpuinfo") == set()


@pytest.mark.parametrize("flags,native", [("avx2 fma", False), ("avx512f avx512_bf16", True),
                                          ("avx512f amx_bf16 amx_tile", True), ("avx512f avx512bw", False)])
def test_auto_uses_bf16_only_with_native_support(cpuinfo, flags, native):
    path = cpuinfo(flags)
    assert cpu_bf16(path)[0] is native
    perf = resolve_perf("auto", "auto", "cpu", cpuinfo=path)
    assert perf.dtype == (torch.bfloat16 if native else None)
    assert perf.channels_last
    assert ("bf16 autocast" in perf.describe()) is native


def test_explicit_choices(cpuinfo):
    path = cpuinfo("avx512_bf16")
    assert resolve_perf("fp32", "auto", "cpu", cpuinfo=path).dtype is None
    bf = resolve_perf("bf16", "contiguous", "cpu", cpuinfo=cpuinfo("avx2"))
    assert bf.dtype == torch.bfloat16 and not bf.channels_last
    assert "emulated" in bf.describe()  # the user is told it will be slow here
    assert resolve_perf("fp32", "channels_last", "cpu").channels_last


@pytest.mark.parametrize("key,args", [("precision", ("fp16", "auto")), ("memory_format", ("auto", "nhwc"))])
def test_bad_values_name_the_key(key, args):
    with pytest.raises(UserError, match=f"{key}="):
        resolve_perf(*args, "cpu")


def test_prepare_layouts_and_keeps_fp32_weights():
    perf = resolve_perf("fp32", "channels_last", "cpu")
    head = perf.prepare(ConvHead(input_size=(33, 64)))
    conv = head.convs[0]
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    assert all(p.dtype == torch.float32 for p in head.parameters())
    x = torch.rand(2, 3, 33, 64)
    assert perf.prepare_input(x).is_contiguous(memory_format=torch.channels_last)
    # frames decoded from uint8 HWC are already NHWC: no copy
    t = frames_to_tensor(np.zeros((2, 33, 64, 3), np.uint8))
    assert perf.prepare_input(t).data_ptr() == t.data_ptr()
    plain = resolve_perf("fp32", "contiguous", "cpu")
    assert plain.prepare_input(t).is_contiguous()


def test_autocast_runs_head_in_bf16_and_features_are_fp32():
    torch.manual_seed(0)
    head = ConvHead(input_size=(33, 64))
    x = torch.rand(2, 3, 33, 64)
    bf = resolve_perf("bf16", "contiguous", "cpu")
    seen = []
    h = head.convs[0].register_forward_hook(lambda m, i, o: seen.append(o.dtype))
    with bf.autocast():
        y = head(bf.prepare_input(x))
    h.remove()
    assert seen == [torch.bfloat16]
    assert bf.features(y).dtype == torch.float32
    with resolve_perf("fp32", "contiguous", "cpu").autocast():
        assert head(x).dtype == torch.float32


def test_cell_state_stays_fp32_after_bf16_head():
    """The contract for train/simulate: head under autocast, features cast, cell outside autocast."""
    torch.manual_seed(0)
    head, cell = ConvHead(input_size=(33, 64)), torch.nn.LSTM(64, 19, batch_first=True)
    perf = resolve_perf("bf16", "channels_last", "cpu")
    head = perf.prepare(head)
    with perf.autocast():
        u = head(perf.prepare_input(torch.rand(4, 3, 33, 64)))
    y, (hx, cx) = cell(perf.features(u).view(2, 2, 64))
    assert y.dtype == hx.dtype == cx.dtype == torch.float32
