#!/usr/bin/env bash
# Builds CUDA binaries with the three small dependency patches in patches/ applied to the crates as
# fetched from crates.io (never vendored):
#   cubecl-cuda 0.10.0: a cubecl memory resource tells its CUDA stream, so cuBLASLt runs on
#                       burn's own stream with no host synchronisation;
#   cubecl-runtime 0.10.0: `ComputeClient::submit_to_server` queues a task on cubecl's server
#                       thread (the cuBLASLt call runs there, in order with cubecl's kernels);
#                       the memory pools' pages sized from at most 1 GiB (`STARVLA_POOL_PAGE_MB`,
#                       0: cubecl's sizes), and pages that split and merge their slices in place
#                       (`STARVLA_POOL_REBUILD=1`: cubecl's rebuild of every slice);
#   burn-cubecl 0.21.0: `float_matmul` asks a registered hook first (starvla's cuBLASLt GEMMs),
#                       `linear` with a bias a second one (the bias in cuBLASLt's epilogue), and
#                       the Linear weight gradient folds the batch into the contraction.
# Usage: scripts/gpu-build.sh [cargo args...]
#   default: build --release -p starvla-bench --features cuda   (binaries in target-gpu/release/)
#   CI:      scripts/gpu-build.sh check -p starvla-bench --features cuda
# The build runs in a copy of the sources (target-gpu/ws; see below), so the repository's Cargo.lock
# never sees the patched paths.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target-gpu}
export CUDARC_CUDA_VERSION=${CUDARC_CUDA_VERSION:-13000}
mkdir -p "$CARGO_TARGET_DIR"
cargo fetch >/dev/null
manifest=$(cargo metadata --format-version 1 \
  | python3 -c 'import json,sys; print(next(p["manifest_path"] for p in json.load(sys.stdin)["packages"] if p["name"]=="cubecl-cuda"))')
registry=$(dirname "$(dirname "$manifest")")
out=$CARGO_TARGET_DIR/patched
mkdir -p "$out"
config=$CARGO_TARGET_DIR/patch.toml
echo "[patch.crates-io]" > "$config.new"
for p in patches/*.patch; do
  name=$(basename "$p" .patch)            # e.g. cubecl-cuda-0.10.0
  stamp="$out/$name/.starvla-patch-$(sha256sum "$p" | cut -c1-16)"
  if [ ! -f "$stamp" ]; then
    rm -rf "${out:?}/$name"
    cp -r "$registry/$name" "$out/$name"
    patch -s -p2 -d "$out/$name" < "$p"
    touch "$stamp"
  fi
  echo "${name%-*} = { path = \"$out/$name\" }" >> "$config.new"
done
mv "$config.new" "$config"
# The sources: the committed tree (HEAD) by default, or the working tree with
# GPU_BUILD_FROM=worktree (tracked and untracked files git does not ignore). Files whose content
# did not change keep their old modification time, so cargo rebuilds only what changed; the others
# get the present time (an archive's or an older edit's time could predate the last build, and cargo
# would then keep the stale build).
ws=$CARGO_TARGET_DIR/ws
rm -rf "$ws.new" && mkdir -p "$ws.new"
if [ "${GPU_BUILD_FROM:-head}" = worktree ]; then
  # (files deleted in the working tree but still in the index are left out)
  git ls-files -z -co --exclude-standard | while IFS= read -r -d '' f; do [ -e "$f" ] && printf '%s\0' "$f"; done \
    | tar --null -T - -cf - | tar -xf - -C "$ws.new"
else
  git archive HEAD | tar -xf - -C "$ws.new"
fi
if [ -d "$ws" ]; then
  (cd "$ws.new" && find . -type f -print0) | while IFS= read -r -d '' f; do
    if [ -f "$ws/$f" ] && cmp -s "$ws/$f" "$ws.new/$f"; then touch -r "$ws/$f" "$ws.new/$f"; else touch "$ws.new/$f"; fi
  done
fi
[ -d .mujoco ] && ln -s "$root/.mujoco" "$ws.new/.mujoco"
rm -rf "$ws" && mv "$ws.new" "$ws"
echo "$(git rev-parse HEAD)$([ "${GPU_BUILD_FROM:-head}" = worktree ] && echo -worktree)" > "$ws/COMMIT"
export STARVLA_COMMIT=$(cat "$ws/COMMIT")
cd "$ws"
[ $# -gt 0 ] || set -- build --release -p starvla-bench --features cuda
cargo --config "$config" "$@"
