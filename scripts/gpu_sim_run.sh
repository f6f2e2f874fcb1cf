#!/bin/bash
# The GPU-machine run for #6 (LoRA vs full memory on the 4B architecture) and #8 (MT10 and ALOHA
# policies: demonstrations -> training -> closed-loop evaluation).
# Usage (from dist/, packed by scripts/pack_gpu_dist.sh): gpu_sim_run.sh OUT train|eval|all
# (eval on a fresh machine expects the ckpt_*.tar.gz the train stage returned, in dist/).
# ALOHA_FULL (default 1): ALOHA demonstrations run to the 400-step horizon, as ACT's and LeRobot's
# datasets do. ALOHA_FULL=0 ends them at the first success; a policy trained on those learns to
# hold still at the moment of first contact (the chunk padding repeats the last action) and
# freezes just short of the cube (starvla-sim/examples/aloha_handover_trace.rs).
# ALOHA_JITTER: the ALOHA expert's per-seed handover-point jitter in metres (default 0: ACT's script).
# ALOHA_SIZE: the ALOHA camera size for demonstrations and evaluation (default 112; the training
# size comes from the config, e.g. TRAIN_ARGS_ALOHA='--framework.vit.image_size 224 ...').
# RESUME=1 with train: continue the ALOHA run where the last call stopped (`trainer.is_resume`):
# on a warm machine from its run directory and demonstrations, on a fresh one from the
# ckpt_vit-oft-aloha.tar.gz + state_vit-oft-aloha.tar.gz in dist/, with the demonstrations made again.
set -u
OUT=$1
STAGE=$2
cd "$(dirname "$0")"
DIST=$PWD
# Work outside the carried folder: a warm machine keeps it between the train and eval calls.
D=/tmp/starvla-work
mkdir -p $D && cp $DIST/cubecl.toml $D/ && cd $D
T0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - T0 )) s] $*"; }
# Seconds from now until $1 seconds after the start of this script, at least $2.
until_mark() { local s=$(( $1 - ($(date +%s) - T0) )); echo $(( s < $2 ? $2 : s )); }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
DIST=$DIST python3 - <<'PY'
import glob, os, tarfile
dist = os.environ["DIST"]
for f in [f"{dist}/bins.tar.xz", f"{dist}/assets.tar.xz"]:
    tarfile.open(f).extractall(".")
# A fresh machine for the eval stage: the checkpoints the train stage returned.
if not os.path.isdir("runs"):
    for f in glob.glob(f"{dist}/ckpt_*.tar.gz") + glob.glob(f"{dist}/state_*.tar.gz"):
        tarfile.open(f).extractall(".")
PY
for f in $DIST/debs/*.deb; do dpkg -x "$f" /; done
ldconfig
export MUJOCO_GL=egl STARVLA_MUJOCO_DIR=$D/mujoco
# results.json records the commit the binaries came from (packed by pack_gpu_dist.sh).
[ -f $DIST/COMMIT ] && export STARVLA_COMMIT=$(cat $DIST/COMMIT)
# Each call's evaluation results are its own (they come back in this call's archive).
rm -rf eval
if [ "$STAGE" != eval ] && [ "${RESUME:-0}" != 1 ]; then rm -rf data runs logs; fi
mkdir -p logs data/metaworld data/aloha
MT10="reach-v3 push-v3 pick-place-v3 door-open-v3 drawer-open-v3 drawer-close-v3 button-press-topdown-v3 peg-insert-side-v3 window-open-v3 window-close-v3"
# Evaluation results and logs go to eval/ (results.json is rewritten after every episode). Once
# an evaluation starts, a loop snapshots eval/ into $OUT/eval_results.tar.gz every 15 s: a call cut
# off by its time limit still returns every finished episode, and one archive stays inside the
# device tool's 8 returned files (a folder of 20-40 results.json does not). One CPU thread per
# process: 20-40 processes share the 16 cores.
E=$D/eval
mkdir -p $E/logs
SNAP=""
# The evaluation processes, for `wait` (a bare `wait` would also wait for the snapshot loop,
# which never ends, and run the call into its time limit).
EVAL_PIDS=""
snapshot_eval() {
  [ -n "$SNAP" ] && return
  ( while sleep 15; do tar czf $OUT/.eval.tgz -C $D eval 2>/dev/null && mv $OUT/.eval.tgz $OUT/eval_results.tar.gz; done ) &
  SNAP=$!
}
# 50 episodes per MT10 task (seeds 1000-1049, in two processes of 25) of the checkpoint $1.
mt10_eval() {
  snapshot_eval
  for t in ${EVAL_TASKS:-$MT10}; do
    for k in 0 1; do
      RAYON_NUM_THREADS=1 timeout ${EVAL_S:-420} ./bin/starvla-sim eval --task $t --ckpt $1 --episodes 25 --seed $((1000 + 25 * k)) --size 64 --out $E/$t-$k > $E/logs/eval_$t-$k.log 2>&1 &
      EVAL_PIDS="$EVAL_PIDS $!"
    done
  done
}
# MT10_CKPT_TAR=ckpt.tar.gz (in dist; with MT10_RUN=0 LORA=0): evaluate that MT10 checkpoint on
# EVAL_TASKS at once, beside the ALOHA stages, instead of a checkpoint trained in this run.
if [ -n "${MT10_CKPT_TAR:-}" ]; then
  mkdir -p prev && tar xzf $DIST/$MT10_CKPT_TAR -C prev
  stamp "mt10 eval of $MT10_CKPT_TAR"
  mt10_eval prev/runs/vit-oft-mt10
fi
ls -la bin | tee logs/bins.txt

if [ "$STAGE" = train ] || [ "$STAGE" = all ]; then
# 1. LoRA against full fine-tuning, alone on the GPU (the sampler reads nvidia-smi's total).
#    LORA=0 skips it.
stamp "lora memory"
for m in $([ "${LORA:-1}" = 1 ] && echo lora full); do timeout 120 ./bin/starvla-lora-memory --mode $m --steps 3 > logs/lora_$m.json 2> logs/lora_$m.log; echo "rc $?" >> logs/lora_$m.log; done
cat logs/lora_*.json 2>/dev/null

# 2. Rendering speed at the training resolutions (and 224); BENCH=0 skips it.
stamp "render bench"
[ "${BENCH:-1}" = 1 ] && for s in 64 224; do ./bin/starvla-sim bench-render --task pick-place-v3 --frames 300 --size $s; done 2>&1 | tee logs/render.txt
[ "${BENCH:-1}" = 1 ] && for s in 112 224; do ./bin/starvla-sim bench-render --task AlohaTransferCube-v0 --frames 300 --size $s; done 2>&1 | tee -a logs/render.txt

# 3. Demonstrations (PNG cameras: this build links no FFmpeg). All processes share one GPU for
#    rendering (~400 frames/s in all), so each stops starting episodes after DEMO_S seconds and
#    keeps what it recorded; the mixtures list only the datasets that were written.
stamp "demos"
pids=""
# MT10_RUN=0: ALOHA only (no MT10 demonstrations, training or evaluation).
for t in $([ "${MT10_RUN:-1}" = 1 ] && echo $MT10); do
  timeout $(( ${DEMO_S:-200} + 90 )) ./bin/starvla-sim demo --task $t --episodes ${MT10_DEMOS:-30} --size 64 --codec png --max-seconds ${DEMO_S:-200} --out data/metaworld/$t > logs/demo_$t.json 2>&1 &
  pids="$pids $!"
done
# A resumed run keeps the demonstrations a warm machine still has.
[ "${RESUME:-0}" = 1 ] && [ -f data/aloha/mixtures.json ] && grep -q tc data/aloha/mixtures.json && ALOHA_DEMO_SKIP=1
# ALOHA_PROCS processes of ALOHA_DEMOS episodes each, on seeds k*100.. (up to 10 processes of up to
# 100 stay clear of the evaluation's seeds, which start at 1000).
for k in $([ "${ALOHA:-1}" = 1 ] && [ -z "${ALOHA_DEMO_SKIP:-}" ] && seq 0 $(( ${ALOHA_PROCS:-4} - 1 ))); do
  timeout $(( ${DEMO_S:-200} + 90 )) ./bin/starvla-sim demo --task AlohaTransferCube-v0 --episodes ${ALOHA_DEMOS:-25} --seed $((k * 100)) --size ${ALOHA_SIZE:-112} --codec png --max-seconds ${DEMO_S:-200} --handover-jitter ${ALOHA_JITTER:-0} $([ "${ALOHA_FULL:-1}" = 1 ] && echo --full-horizon || echo --stop-at-success) --out data/aloha/tc$k > logs/demo_aloha$k.json 2>&1 &
  pids="$pids $!"
done
# (only these: an MT10_CKPT_TAR evaluation may still be running)
wait $pids
MT10=$MT10 python3 - <<'PY'
import json, os
def done(root, names):
    return [n for n in names if os.path.exists(f"{root}/{n}/meta/starvla_sim.json")]
mt10 = done("data/metaworld", os.environ["MT10"].split())
json.dump({"mt10": [[t, 1.0, "sawyer"] for t in mt10]}, open("data/metaworld/mixtures.json", "w"))
json.dump({"aloha": [[t, 1.0, "aloha"] for t in done("data/aloha", sorted(os.listdir("data/aloha")))]}, open("data/aloha/mixtures.json", "w"))
print("mt10 datasets:", len(mt10))
PY
grep -h '"frames"\|"task"\|stopped_by' logs/demo_*.json | paste - - - | head -20
stamp "demos done"

# 4. Training, both on the GPU at once (TRAIN_ARGS for both, TRAIN_ARGS_MT10 / _ALOHA for one).
#    TRAIN_END=N: training stops N seconds after this script started (whatever the demonstrations
#    took), so that the call ends inside its time limit; else after TRAIN_S seconds.
if [ -n "${TRAIN_END:-}" ]; then TRAIN_S=$(until_mark $TRAIN_END 60); stamp "training for at most $TRAIN_S s"; fi
[ "${MT10_RUN:-1}" = 1 ] && timeout ${TRAIN_S:-400} ./bin/starvla-train --config $DIST/../configs/vit_oft_mt10.yaml --backend cuda ${TRAIN_ARGS:-} ${TRAIN_ARGS_MT10:-} > logs/train_mt10.log 2>&1 &
pids="$!"
if [ "${ALOHA:-1}" = 1 ]; then
  timeout ${TRAIN_S:-400} ./bin/starvla-train --config $DIST/../configs/vit_oft_aloha.yaml --backend cuda ${TRAIN_ARGS:-} ${TRAIN_ARGS_ALOHA:-} $([ "${RESUME:-0}" = 1 ] && echo --trainer.is_resume true) >> logs/train_aloha.log 2>&1 &
  pids="$pids $!"
fi
wait $pids
stamp "training done"
grep -h "starvla-train: error" logs/train_*.log
tail -c 1500 logs/train_mt10.log; tail -c 1500 logs/train_aloha.log
ls runs/*/checkpoints | head -30
tar czf "$OUT/train_logs.tar.gz" logs runs/*/metrics.jsonl runs/*/summary.jsonl runs/*/*.png data/*/mixtures.json data/*/*/meta/info.json
for r in vit-oft-mt10 vit-oft-aloha; do
  # The last completed save (summary.jsonl's last line): a save cut off by the timeout may have
  # left a newer model file that no summary line names.
  st=$(python3 -c "import json,sys; l=[json.loads(x) for x in open(sys.argv[1]) if x.strip()]; print(max(x['steps'] for x in l))" runs/$r/summary.jsonl 2>/dev/null)
  m=$([ -n "$st" ] && ls runs/$r/checkpoints/steps_${st}_model.safetensors 2>/dev/null)
  # The train state (optimizer moments, data cursor) in its own archive, for RESUME=1: the device
  # tool returns files up to 16 MiB, and the model must come back even when the state does not.
  [ -n "$m" ] && tar czf "$OUT/ckpt_$r.tar.gz" runs/$r/config*.yaml runs/$r/summary.jsonl runs/$r/metrics.jsonl runs/$r/dataset_statistics.json "$m"
  [ -n "$m" ] && tar czf "$OUT/state_$r.tar.gz" runs/$r/checkpoints/steps_${st}_train_state.*
done
fi
if [ "$STAGE" = eval ] || [ "$STAGE" = all ]; then

# 5. Closed-loop evaluation on unseen seeds (policy on the CPU in-process, rendering on the GPU).
# 50 episodes per MT10 task (seeds 1000-1049) and 100 ALOHA episodes (1000-1099), in pieces of
# 25 and 10 so that the processes share the cores.
# EVAL_TASKS: a subset of MT10 (e.g. the tasks a cut-off run did not finish); EVAL_TASKS=none: no
# MT10. ALOHA_ENSEMBLE=1 adds the same 100 ALOHA episodes with ACT's temporal ensembling.
export RAYON_NUM_THREADS=1
# EVAL_END=N: the evaluations stop N seconds after this script started (with `all`, whatever
# training took); else after EVAL_S seconds.
if [ -n "${EVAL_END:-}" ]; then EVAL_S=$(until_mark $EVAL_END 30); stamp "evaluating for at most $EVAL_S s"; fi
snapshot_eval
[ "${EVAL_TASKS:-}" = none ] || [ "${MT10_RUN:-1}" = 0 ] || mt10_eval runs/vit-oft-mt10
for k in $([ "${ALOHA:-1}" = 1 ] && echo 0 1 2 3 4 5 6 7 8 9); do
  timeout ${EVAL_S:-420} ./bin/starvla-sim eval --task AlohaTransferCube-v0 --ckpt runs/vit-oft-aloha --episodes 10 --seed $((1000 + 10 * k)) --size ${ALOHA_SIZE:-112} --chunk 10 --out $E/aloha-$k > $E/logs/eval_aloha-$k.log 2>&1 &
  EVAL_PIDS="$EVAL_PIDS $!"
  if [ "${ALOHA_ENSEMBLE:-0}" = 1 ]; then
    timeout ${EVAL_S:-420} ./bin/starvla-sim eval --task AlohaTransferCube-v0 --ckpt runs/vit-oft-aloha --episodes 10 --seed $((1000 + 10 * k)) --size ${ALOHA_SIZE:-112} --ensemble --out $E/alohaensemble-$k > $E/logs/eval_alohaensemble-$k.log 2>&1 &
    EVAL_PIDS="$EVAL_PIDS $!"
  fi
done
wait $EVAL_PIDS
stamp "eval done"
E=$E python3 - <<'PY'
import json, glob, collections, os
tot = collections.defaultdict(lambda: [0, 0])
for f in sorted(glob.glob(os.environ["E"] + "/*/results.json")):
    r = json.load(open(f))
    eps = r.get("episodes") or []
    task = f.split("/")[-2].rsplit("-", 1)[0]
    tot[task][0] += sum(1 for e in eps if e.get("success")); tot[task][1] += len(eps)
for t, (s, n) in tot.items():
    print(f"{t}: {s}/{n}")
PY
fi
if [ -n "$SNAP" ]; then kill $SNAP; tar czf $OUT/eval_results.tar.gz -C $D eval; fi
stamp "end"
