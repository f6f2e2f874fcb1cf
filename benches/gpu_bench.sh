#!/usr/bin/env bash
# The whole performance measurement in one device call, ours and PyTorch's on the same card:
#   (here)   benches/pack_gpu_bench.sh            # builds starvla-bench (CUDA + cuBLASLt) into dist/bench
#   (device) run(carry=["dist/bench"]): bash dist/bench/gpu_bench.sh $OUT [what...]
# `what` (default: check gemm QwenOFT QwenGR00T): any of
#   check      cuBLASLt against burn's kernels
#   host       the host's cost per tensor operation (ours only)
#   gemm       the GEMM table (ours, then torch.matmul at the same shapes)
#   FRAMEWORK  a framework's training and predict_action (QwenGR00T, QwenOFT, QwenPI, QwenFast,
#              NAME:frozen, NAME:recompute = activations recomputed per layer on both sides),
#              ours then PyTorch's, each in its own process (an OOM ends only that run)
# Knobs: STEPS (10), WARMUP (3), INFER_RUNS (10), BATCH (8), SIZE (4b), TORCH=0 skips PyTorch,
# LIMIT (seconds per process, 300), CKPT=balanced (our training with burn's activation
# checkpointing; a FRAMEWORK+ckpt entry does it for that entry alone, ours only), PROFILE=1
# (samples our stacks: host and vla runs write *.prof, symbolised here with
# benches/symbolize_profile.py; PROFILE_SCOPE=predict|forward|all for vla runs, default predict),
# STARVLA_POOL_PAGE_MB, STARVLA_POOL_REBUILD (cubecl's memory pools; scripts/gpu-build.sh). Every result goes to $OUT as it comes: ours.jsonl,
# torch.jsonl, *.log, and table.md at the end.
set -u
out=${1:?usage: gpu_bench.sh OUT [what...]}
shift
[ $# -gt 0 ] || set -- check gemm QwenOFT QwenGR00T
here=$(cd "$(dirname "$0")" && pwd)
cd "$here"
mkdir -p "$out"
steps=${STEPS:-10} warmup=${WARMUP:-3} runs=${INFER_RUNS:-10} batch=${BATCH:-8} size=${SIZE:-4b} limit=${LIMIT:-300}
# cubecl's kernel cache in this folder (its cubecl.toml): the second process starts warm.
# (CUBECL_DEBUG_LOG must be unset or name a file: cubecl opens even an empty path and panics.)
[ -n "${CUBECL_DEBUG_LOG:-}" ] || unset CUBECL_DEBUG_LOG
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$out/gpu.txt" 2>&1
cat COMMIT > "$out/commit.txt" 2>/dev/null
python -c "import torch, transformers; print('torch', torch.__version__, 'transformers', transformers.__version__)" > "$out/versions.txt" 2>&1
# The binary travels compressed (the device tool carries at most 64 MiB with the tree).
bench=./starvla-bench
if [ ! -x "$bench" ] && [ -f starvla-bench.gz ]; then
  bench=${TMPDIR:-/tmp}/starvla-bench
  gunzip -c starvla-bench.gz > "$bench" && chmod +x "$bench"
fi
common=(--size "$size" --batch "$batch" --steps "$steps" --warmup "$warmup" --infer-runs "$runs" --out "$out/ours.jsonl")
torch_args=(--ours "$out/ours.jsonl" --out "$out/torch.jsonl" --steps "$steps" --warmup "$warmup" --infer-runs "$runs")
for w in "$@"; do
  echo "== $w $(date +%T)" | tee -a "$out/progress.txt"
  case $w in
    check) timeout "$limit" $bench check "${common[@]}" > /dev/null 2> "$out/check.log" ;;
    host)
      timeout "$limit" $bench host --out "$out/host.jsonl" ${PROFILE:+--profile "$out/host.prof"} > /dev/null 2> "$out/host.log"
      echo "rc $?" >> "$out/host.log"
      ;;
    gemm)
      timeout "$limit" $bench gemm "${common[@]}" > /dev/null 2> "$out/gemm.log"
      [ "${TORCH:-1}" = 1 ] && timeout "$limit" python torch_vla_bench.py "${torch_args[@]}" --frameworks none > /dev/null 2> "$out/torch_gemm.log"
      ;;
    *+ckpt)
      w=${w%+ckpt}
      timeout "$limit" $bench vla --frameworks "$w" --checkpointing balanced "${common[@]}" > /dev/null 2> "$out/vla_${w//:/_}_ckpt.log"
      echo "rc $?" >> "$out/vla_${w//:/_}_ckpt.log"
      ;;
    *)
      prof=()
      [ -n "${PROFILE:-}" ] && prof=(--profile "$out/vla_${w//:/_}.prof" --profile-scope "${PROFILE_SCOPE:-predict}")
      timeout "$limit" $bench vla --frameworks "$w" ${CKPT:+--checkpointing "$CKPT"} "${prof[@]}" "${common[@]}" > /dev/null 2> "$out/vla_${w//:/_}.log"
      echo "rc $?" >> "$out/vla_${w//:/_}.log"
      if [ "${TORCH:-1}" = 1 ]; then
        fw=${w%%:*}
        timeout "$limit" python torch_vla_bench.py "${torch_args[@]}" --skip-gemm --frameworks "$w" > /dev/null 2> "$out/torch_${w//:/_}.log"
        echo "rc $?" >> "$out/torch_${w//:/_}.log"
      fi
      ;;
  esac
  $bench table --ours "$out/ours.jsonl" --torch "$out/torch.jsonl" > "$out/table.md" 2>/dev/null
done
echo "== done $(date +%T)" | tee -a "$out/progress.txt"
cat "$out/table.md" 2>/dev/null
