#!/usr/bin/env bash
# Packs what benches/gpu_bench.sh needs on the device machine into the git-ignored dist/bench:
# starvla-bench built for CUDA with cuBLASLt (scripts/gpu-build.sh, from the committed tree unless
# GPU_BUILD_FROM=worktree), the PyTorch reference and the run script. Then:
#   device run, carry ["dist/bench"]: bash dist/bench/gpu_bench.sh $OUT [what...]
set -euo pipefail
cd "$(dirname "$0")/.."
# Built unstripped with line tables, so the sampling profile (`starvla-bench profile`, which records
# module offsets) can be symbolised here with `benches/symbolize_profile.py` against this very
# binary (target-gpu/release/starvla-bench); the device gets a stripped copy (same offsets).
CARGO_PROFILE_RELEASE_STRIP=false CARGO_PROFILE_RELEASE_DEBUG=line-tables-only \
  scripts/gpu-build.sh build --release -p starvla-bench --features cublas
mkdir -p dist/bench
rm -f dist/bench/starvla-bench
# Compressed: the device tool carries at most 64 MiB (the tree included); gpu_bench.sh unpacks it.
strip -o target-gpu/starvla-bench.stripped target-gpu/release/starvla-bench
gzip -9 -c target-gpu/starvla-bench.stripped > dist/bench/starvla-bench.gz
cp benches/torch_vla_bench.py benches/gpu_bench.sh dist/bench/
cp target-gpu/ws/COMMIT dist/bench/COMMIT
# cubecl's persistent kernel cache, next to the binary (the device machine starts bare each time).
printf '[compilation]\ncache = "local"\n' > dist/bench/cubecl.toml
du -sh dist/bench
