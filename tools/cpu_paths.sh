#!/usr/bin/env bash
# Run a pytest selection once per CPU code path this machine can execute, so a float32 tolerance that
# only holds for one kernel path shows up here and not on CI's next CPU (issue #32: a 2-core EPYC with
# AVX-512 failed a VisualBackprop batching test that passed on AVX2).
#
# Two libraries pick their kernels by the CPU, each with an override (read once, at import):
#   ATEN_CPU_CAPABILITY=default|avx2|avx512   torch's vectorised ATen kernels, and inductor's codegen ISA
#                                             (torch.compile). NOT clamped: asking for more than the CPU
#                                             has dies with SIGILL, so paths above it are skipped here.
#   ONEDNN_MAX_CPU_ISA=SSE41|AVX|AVX2|AVX512_CORE|AVX512_CORE_BF16|AVX512_CORE_AMX
#                                             oneDNN's convolutions; a cap above the CPU is clamped.
# The sweep: the native pair (both at the CPU's best), then each library lowered one step at a time with
# the other native. Per path it prints what torch and oneDNN report and the kernel a conv ran on.
#
# Usage: tools/cpu_paths.sh [pytest args...]     (no args: the numerical test files below)
#        PY=/path/to/python tools/cpu_paths.sh   (default: .venv/bin/python)
# Exit status: 0 if every runnable path passed, 1 if any failed.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}

# float32/float64 comparisons whose result depends on the kernel path: batched vs single, fast kernels vs
# torch references, compiled vs eager (inductor follows ATEN_CPU_CAPABILITY). Left out, to keep a path
# near 5 minutes on 2 cores: test_cells, test_fast_dense, test_output_scaling (float64 comparisons using
# under 1e-4 of their tolerance here); name them as arguments to sweep them too.
DEFAULT_TESTS=(
  tests/test_visualbackprop.py tests/test_head.py tests/test_policy.py tests/test_solvers.py
  tests/test_precision.py tests/test_ssim.py tests/test_fast_kernel.py tests/test_fast_chem.py
  tests/test_fastpath_agreement.py tests/test_saliency_stage.py tests/test_compile.py
)
if [ $# -eq 0 ]; then set -- "${DEFAULT_TESTS[@]}"; fi

flags=" $(grep -m1 '^flags' /proc/cpuinfo | cut -d: -f2) "
missing() {   # the /proc/cpuinfo flags among "$@" this CPU lacks (empty: it has them all)
  local f out=""
  for f in "$@"; do [[ $flags == *" $f "* ]] || out+="$f "; done
  echo "${out% }"
}

# path name -> the cpuinfo flags it needs (torch: DispatchStub.cpp's checks; oneDNN: its ISA hierarchy)
declare -A NEEDS=(
  [aten:default]="" [aten:avx2]="avx2 fma" [aten:avx512]="avx512f avx512bw avx512vl avx512dq fma"
  [onednn:SSE41]="sse4_1" [onednn:AVX]="avx" [onednn:AVX2]="avx2 fma"
  [onednn:AVX512_CORE]="avx512f avx512bw avx512vl avx512dq"
  [onednn:AVX512_CORE_BF16]="avx512f avx512bw avx512vl avx512dq avx512_vnni avx512_bf16"
  [onednn:AVX512_CORE_AMX]="avx512f avx512bw avx512vl avx512dq avx512_vnni avx512_bf16 amx_tile amx_int8 amx_bf16"
)
ATEN=(default avx2 avx512)
ONEDNN=(SSE41 AVX AVX2 AVX512_CORE AVX512_CORE_BF16 AVX512_CORE_AMX)

runnable() { [ -z "$(missing ${NEEDS[$1]})" ]; }
aten_ok=() onednn_ok=()
for c in "${ATEN[@]}"; do
  if runnable "aten:$c"; then aten_ok+=("$c"); else echo "skip ATEN_CPU_CAPABILITY=$c: CPU lacks $(missing ${NEEDS[aten:$c]})"; fi
done
for i in "${ONEDNN[@]}"; do
  if runnable "onednn:$i"; then onednn_ok+=("$i"); else echo "skip ONEDNN_MAX_CPU_ISA=$i: CPU lacks $(missing ${NEEDS[onednn:$i]})"; fi
done
aten_top=${aten_ok[-1]} onednn_top=${onednn_ok[-1]}

paths=("$aten_top $onednn_top")
for c in "${aten_ok[@]}"; do [ "$c" = "$aten_top" ] || paths+=("$c $onednn_top"); done
for i in "${onednn_ok[@]}"; do [ "$i" = "$onednn_top" ] || paths+=("$aten_top $i"); done

# what a path really runs on: torch's capability and the ISA + implementation oneDNN reports for a conv
probe() {
  ONEDNN_VERBOSE=1 "$PY" - <<'EOF' 2>&1
import torch
with torch.no_grad():
    torch.nn.Conv2d(24, 36, 5, 2, 2)(torch.rand(3, 24, 17, 24))
print("torch", torch.backends.cpu.get_cpu_capability())
EOF
}

status=0 summary=()
for p in "${paths[@]}"; do
  read -r aten onednn <<<"$p"
  export ATEN_CPU_CAPABILITY=$aten ONEDNN_MAX_CPU_ISA=$onednn
  out=$(probe)
  torch_cap=$(sed -n 's/^torch //p' <<<"$out")
  dnnl_isa=$(grep -m1 -o 'isa:[^,]*' <<<"$out" | cut -d: -f2)
  conv=$(grep -m1 'exec,cpu,convolution' <<<"$out" | cut -d, -f7)
  echo
  echo "=== ATEN_CPU_CAPABILITY=$aten ONEDNN_MAX_CPU_ISA=$onednn -> torch ${torch_cap:-?}, oneDNN ${dnnl_isa:-?} (conv: ${conv:-not oneDNN})"
  start=$(date +%s)
  "$PY" -m pytest -p no:randomly -n 0 "$@" >"${TMPDIR:-/tmp}/cpu_paths.$$.log" 2>&1
  rc=$?
  secs=$(( $(date +%s) - start ))
  result=$(grep -E '(passed|failed|error|skipped|deselected|no tests ran).* in [0-9.]+s' "${TMPDIR:-/tmp}/cpu_paths.$$.log" | tail -1 | sed 's/=//g; s/^ *//; s/ *$//')
  if [ $rc -ne 0 ]; then
    status=1
    grep -E '^(FAILED|ERROR) ' "${TMPDIR:-/tmp}/cpu_paths.$$.log"
    [ -z "$result" ] && tail -20 "${TMPDIR:-/tmp}/cpu_paths.$$.log"
  fi
  echo "$result (${secs} s wall)"
  summary+=("$(printf '%-8s %-17s torch %-8s oneDNN %-28s %s' "$aten" "$onednn" "${torch_cap:-?}" "${dnnl_isa:-?}" "rc=$rc ${result:-?} (${secs} s)")")
done
rm -f "${TMPDIR:-/tmp}/cpu_paths.$$.log"

echo
echo "ATen     oneDNN cap        (what they reported)                      result"
printf '%s\n' "${summary[@]}"
exit $status
