#!/usr/bin/env bash
# Fetches what starvla-sim needs at build and run time into <workspace root>/.mujoco/ (git-ignored):
#   .mujoco/lib/libmujoco.so*      MuJoCo 3.17.0 from the PyPI wheel (mujoco-rs 7 binds exactly 3.17.0)
#   .mujoco/metaworld/             the metaworld 3.1.1 package (MJCF, meshes, task code, scripted policies)
#   .mujoco/gym_aloha/             the gym-aloha 0.1.5 package (ALOHA MJCF and meshes)
# The assets are read from there at run time and never copied into the repository.
# Needs: a python3 with pip (to download wheels) and unzip. Idempotent.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEST="${STARVLA_MUJOCO_DIR:-$ROOT/.mujoco}"
PY="${PYTHON:-python3}"
mkdir -p "$DEST/wheels" "$DEST/lib"
cd "$DEST"

fetch() { # $1 = requirement, $2 = glob of the wheel
  if ! ls wheels/$2 >/dev/null 2>&1; then
    "$PY" -m pip download --quiet --no-deps --only-binary=:all: "$1" -d wheels
  fi
}

fetch "mujoco==3.17.0" "mujoco-3.17.0-*manylinux*x86_64*.whl"
fetch "metaworld==3.1.1" "metaworld-3.1.1-*.whl"
fetch "gym-aloha==0.1.5" "gym_aloha-0.1.5-*.whl"

if [ ! -f lib/libmujoco.so.3.17.0 ]; then
  tmp="$(mktemp -d)"
  unzip -q -o wheels/mujoco-3.17.0-*.whl 'mujoco/libmujoco.so*' -d "$tmp"
  cp "$tmp"/mujoco/libmujoco.so.3.17.0 lib/
  rm -rf "$tmp"
fi
ln -sf libmujoco.so.3.17.0 lib/libmujoco.so
[ -d metaworld ] || unzip -q -o wheels/metaworld-3.1.1-*.whl 'metaworld/*' -d .
[ -d gym_aloha ] || unzip -q -o wheels/gym_aloha-0.1.5-*.whl 'gym_aloha/*' -d .
echo "starvla-sim: MuJoCo 3.17.0 in $DEST/lib, MetaWorld in $DEST/metaworld, ALOHA in $DEST/gym_aloha"
