#!/usr/bin/env bash
# Runs the README's runnable command blocks literally, as a newcomer would paste them: every
# ```sh block that follows a `<!-- ci: run -->` line, one command per line (a trailing `\`
# continues it), each through bash from the repository root. Fails on the first command that
# fails, and when the README has fewer marked blocks than expected (a marker deleted by mistake
# would otherwise pass silently).
#
#   .ci/readme_commands.sh [--list] [--skip-pattern REGEX]
#
# The environment may shorten what the commands do (STARVLA_DEMOS, STARVLA_MAX_STEPS: see
# starvla-train/src/main.rs); the commands themselves are never rewritten. --skip-pattern leaves
# out commands matching REGEX (CI runs the test command as its own step).
set -euo pipefail
cd "$(dirname "$0")/.."

list=0
skip=''
while [ $# -gt 0 ]; do
    case "$1" in
        --list) list=1 ;;
        --skip-pattern) skip="$2"; shift ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
    shift
done

# The commands, one per output line (continuations joined).
extract() {
    awk '
        /^<!-- ci: run -->$/ { armed = 1; next }
        armed && /^```sh$/ { inblock = 1; armed = 0; blocks++; next }
        armed && !/^[[:space:]]*$/ { armed = 0 }
        inblock && /^```$/ { inblock = 0; if (cmd != "") { print cmd; cmd = "" }; next }
        inblock {
            line = $0
            if (line ~ /\\$/) { sub(/\\$/, "", line); cmd = cmd line; next }
            cmd = cmd line
            if (cmd !~ /^[[:space:]]*(#.*)?$/) print cmd
            cmd = ""
        }
        END { print blocks > "/dev/stderr" }
    ' README.md
}

blocks=$(extract 2>&1 >/dev/null)
mapfile -t commands < <(extract 2>/dev/null)
# The two main commands, starvla-sim tasks, starvla-data info, starvla-serve --help, starvla-vlm.
min_blocks=5
if [ "$blocks" -lt "$min_blocks" ]; then
    echo "README.md has $blocks blocks marked <!-- ci: run -->, expected at least $min_blocks" >&2
    exit 1
fi
for c in "${commands[@]}"; do
    if [ -n "$skip" ] && [[ "$c" =~ $skip ]]; then
        echo "== README (skipped here): $c"
        continue
    fi
    if [ "$list" = 1 ]; then
        echo "$c"
        continue
    fi
    echo "== README: $c"
    start=$(date +%s)
    bash -c "$c" || { echo "README command failed: $c" >&2; exit 1; }
    echo "== took $(( $(date +%s) - start )) s"
done
