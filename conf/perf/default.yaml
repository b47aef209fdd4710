# Compiled perception path (synbench.perception.compiled, docs/decisions.md D30).
compile: ${oc.env:SYNBENCH_COMPILE,auto}   # auto (compile a stage whose head sees >= auto_min_frames frames) | true (compile; a failure is an error) | false (eager); env SYNBENCH_COMPILE sets the default
auto_min_frames: 20000   # auto: break-even frames; a warm-cache compile (~2.5 s, 2-core CPU) against the ~0.3 ms/frame it saves is ~8k frames; the first, cold compile per machine and head shape (~22 s) is paid once
cache_dir: null          # inductor's FX graph / AOTAutograd cache folder (null: $TORCHINDUCTOR_CACHE_DIR, else $XDG_CACHE_HOME/synbench/inductor)
keep_heap: true          # while training, keep freed memory in the process's heap (glibc: no mmap for big blocks, no trimming): each step reuses the last one's pages instead of faulting fresh ones in (10-18 % of a step, docs/design.md §7), for ~35 % more resident memory. false: glibc's defaults
