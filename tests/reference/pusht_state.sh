#!/bin/bash
# The trained environment-state Push-T policy of models/pusht-state/: demonstrations -> LeRobot
# 0.7.1 training -> wrist blobs -> closed-loop evaluation in LeRobot's lerobot-eval and in wrist's
# device loop. Every command, version and seed is here; each stage can be run alone.
#
# usage: tests/reference/pusht_state.sh STAGE...
#        stages, in order: data train [dagger finetune] export eval-wrist eval-lerobot results plot [plugin]
# env:   LEROBOT_PYTHON  the LeRobot 0.7.1 interpreter (requirements-lerobot-0.7.1.txt + gym-pusht; see
#                        README.md beside this file; default /work/venvs/lerobot071/bin/python)
#        WORK            scratch folder for the dataset, the training run and the blobs (default /work/pusht-state)
#        TRAIN_THREADS   torch threads for training (default 1: one core trains, the other stays free)
#        EVAL_EPISODES   held-out episodes per evaluation (default 200)
#        EVAL_SEED       first held-out seed (default 100000, the main job's; training uses 1000000..1000599)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
py=${LEROBOT_PYTHON:-/work/venvs/lerobot071/bin/python}
bin=$(dirname "$py")
work=${WORK:-/work/pusht-state}
threads=${TRAIN_THREADS:-1}
episodes=${EVAL_EPISODES:-200}
eval_seed=${EVAL_SEED:-100000}
export HF_HUB_OFFLINE=1
mkdir -p "$work"

# Demonstrations: the MPC expert's demonstration mode (targets move <= 20 px per step and stay
# within 50 px of the pusher), seeds 1000000..1000599 (no evaluation uses them), only the solved
# episodes kept; then the camera is dropped with LeRobot's own editor (an environment-state policy).
TRAIN_SEED=1000000
TRAIN_EPISODES=600
# Training: LeRobot 0.7.1 diffusion, environment state (16 keypoints, MIN_MAX) + agent position,
# no camera, horizon 16, n_obs_steps 2, n_action_steps 8, down_dims 64/128/256, DDIM 10 steps in
# the saved config, batch 64, EMA of the weights (warmup schedule), seed 1000.
STEPS=${STEPS:-15000}
SAVE_FREQ=${SAVE_FREQ:-5000}

stage_data() {
  cargo build --release -p firmware-sim --manifest-path "$repo/Cargo.toml"
  rm -rf "$work/demo-cam" "$work/demo"
  "$repo/target/release/firmware-sim" record --env-state --demo --episodes $TRAIN_EPISODES \
    --seed $TRAIN_SEED --out "$work/demo-cam" --threads 2 | tee "$work/record.log"
  "$bin/lerobot-edit-dataset" --repo_id local/demo-cam --root "$work/demo-cam" \
    --new_repo_id local/demo --new_root "$work/demo" \
    --operation.type remove_feature --operation.feature_names "['observation.image']"
}

stage_train() {
  local resume=()
  if [[ -d $work/train/checkpoints/last ]]; then
    resume=(--config_path="$work/train/checkpoints/last/pretrained_model/train_config.json" --resume=true)
  fi
  OMP_NUM_THREADS=$threads MKL_NUM_THREADS=$threads "$bin/lerobot-train" \
    --dataset.repo_id=local/demo --dataset.root="$work/demo" \
    --policy.type=diffusion --policy.device=cpu --policy.push_to_hub=false \
    --policy.horizon=16 --policy.n_obs_steps=2 --policy.n_action_steps=8 \
    --policy.down_dims='[64,128,256]' \
    --policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10 \
    '--policy.normalization_mapping={"VISUAL":"MEAN_STD","STATE":"MIN_MAX","ENV":"MIN_MAX","ACTION":"MIN_MAX"}' \
    --batch_size=64 --steps=$STEPS --save_freq=$SAVE_FREQ --log_freq=100 --seed=1000 \
    --num_workers=0 --ema.type=warmup --trackio.enable=false \
    --output_dir="$work/train" "${resume[@]}" 2>&1 | tee -a "$work/train.log"
}

# DAgger: the policy of step DAGGER_FROM of the first run acts on DAGGER_EPISODES new seeds
# (2000000.., apart from the demonstrations' and every evaluation's), the demonstration-mode
# expert labels each state it visits; merged with the demonstrations (LeRobot's own merge).
DAGGER_FROM=${DAGGER_FROM:-005000}
DAGGER_EPISODES=${DAGGER_EPISODES:-200}
stage_dagger() {
  cargo build --release -p firmware-sim -p wrist-convert --manifest-path "$repo/Cargo.toml"
  "$repo/target/release/wrist" convert "$work/train/checkpoints/$DAGGER_FROM/pretrained_model_ema" \
    -o "$work/dagger-policy.blob"
  rm -rf "$work/dagger-cam" "$work/dagger" "$work/merged"
  "$repo/target/release/firmware-sim" dagger --blob "$work/dagger-policy.blob" --out "$work/dagger-cam" \
    --episodes "$DAGGER_EPISODES" --seed 2000000 | tee "$work/dagger.log"
  "$bin/lerobot-edit-dataset" --repo_id local/dagger-cam --root "$work/dagger-cam" \
    --new_repo_id local/dagger --new_root "$work/dagger" \
    --operation.type remove_feature --operation.feature_names "['observation.image']"
  "$bin/lerobot-edit-dataset" --new_repo_id local/merged --new_root "$work/merged" \
    --operation.type merge --operation.repo_ids "['local/demo', 'local/dagger']" \
    --operation.roots "['$work/demo', '$work/dagger']"
}

# Fine-tuning the EMA weights of step FINETUNE_FROM of the first run on the merged dataset (a new
# optimizer and cosine schedule of FINETUNE_STEPS; LeRobot takes the merged dataset's
# statistics), seed 1001.
FINETUNE_FROM=${FINETUNE_FROM:-010000}
FINETUNE_STEPS=${FINETUNE_STEPS:-5000}
FINETUNE_SAVE=${FINETUNE_SAVE:-$FINETUNE_STEPS}
stage_finetune() {
  rm -rf "$work/finetune"
  OMP_NUM_THREADS=$threads MKL_NUM_THREADS=$threads "$bin/lerobot-train" \
    --policy.path="$work/train/checkpoints/$FINETUNE_FROM/pretrained_model_ema" --policy.device=cpu --policy.push_to_hub=false \
    --dataset.repo_id=local/merged --dataset.root="$work/merged" \
    --batch_size=64 --steps=$FINETUNE_STEPS --save_freq=$FINETUNE_SAVE --log_freq=100 --seed=1001 \
    --num_workers=0 --ema.type=warmup --trackio.enable=false \
    --output_dir="$work/finetune" 2>&1 | tee "$work/finetune.log"
}

# The committed checkpoint: the EMA weights of the last training step, as LeRobot saved them.
# (FROM=finetune: of the DAgger fine-tuning instead of the first run)
stage_export() {
  local src=$work/${FROM:-train}/checkpoints/last/pretrained_model_ema
  rm -rf "$repo/models/pusht-state" && mkdir -p "$repo/models/pusht-state"
  cp "$src"/config.json "$src"/model.safetensors "$src"/policy_*.json "$src"/policy_*.safetensors \
    "$repo/models/pusht-state/"
  cp "$work/${FROM:-train}/checkpoints/last/pretrained_model/train_config.json" "$repo/models/pusht-state/"
  chmod 644 "$repo/models/pusht-state/"*
  "$py" "$here/make_state_calib.py" "$work/demo" "$repo/tests/fixtures/calib/pusht-state-demo128.safetensors"
}

# wrist in the device loop: the f32 blob, the f16 preset and calibrated i8 (the main job converts
# the checkpoint itself), EVAL_EPISODES held-out seeds from EVAL_SEED, 300 steps, 100 ms deadline.
stage_eval_wrist() {
  cargo build --release -p firmware-sim --manifest-path "$repo/Cargo.toml"
  mkdir -p "$work/eval"
  for w in f32 f16 i8; do
    "$repo/target/release/firmware-sim" --checkpoint "$repo/models/pusht-state" --weights $w \
      --episodes "$episodes" --seed "$eval_seed" --no-expert-comparison --quiet \
      --report "$work/eval/wrist-$w.json" | tee "$work/eval/wrist-$w.txt"
  done
}

# LeRobot's own evaluation of the PyTorch checkpoint on the same seeds, its environments in one
# process (the default, one subprocess per environment, needs 200 interpreters), one batch (0.7.1 needs
# --eval.recording=true for a state-only observation, and a second batch's recordings collide).
stage_eval_lerobot() {
  mkdir -p "$work/eval" && rm -rf "$work/eval/lerobot"
  OMP_NUM_THREADS=$threads "$bin/lerobot-eval" --policy.path="$repo/models/pusht-state" \
    --policy.device=cpu --env.type=pusht --env.obs_type=environment_state_agent_pos \
    --eval.n_episodes="$episodes" --eval.batch_size="$episodes" --eval.use_async_envs=false --eval.recording=true \
    --seed="$eval_seed" --output_dir="$work/eval/lerobot" 2>&1 | tee "$work/eval/lerobot.log" | grep -v Warning | tail -3
}

# Success with Wilson intervals, the two-proportion tests and the table (models/results/).
stage_results() {
  mkdir -p "$repo/models/results"
  "$py" "$here/pusht_state_results.py" --work "$work" --out "$repo/models/results/pusht-state-eval.json"
}

# wrist inside LeRobot through the lerobot_policy_wrist plugin (docs/python.md): the committed
# checkpoint's f32 blob as a LeRobot policy folder (`wrist export-lerobot`); lerobot-eval of the
# PyTorch checkpoint and of that folder on the same EVAL_EPISODES held-out seeds (one batch
# each, as stage_eval_lerobot); the side-by-side run that replays LeRobot's noise into wrist on
# PLUGIN_EPISODES seeds (first-chunk error, first divergence > 1 px, select_action latency, the
# policy server's runner); the table (models/results/plugin-equivalence.json).
PLUGIN_EPISODES=${PLUGIN_EPISODES:-100}
stage_plugin() {
  local p=$work/plugin
  mkdir -p "$p"
  cargo build --release -p wrist-convert --manifest-path "$repo/Cargo.toml"
  "$bin/pip" install -q "$repo/python" "$repo/python/lerobot-policy-wrist"
  "$repo/target/release/wrist" convert "$repo/models/pusht-state" -o "$p/pusht-state-f32.blob"
  rm -rf "$p/policy" && "$repo/target/release/wrist" export-lerobot "$p/pusht-state-f32.blob" "$p/policy"
  "$py" "$here/check_plugin.py" --wrist-bin "$repo/target/release/wrist" --checkpoint "$repo/models/pusht-state" --work "$p/checks"
  for which in torch wrist; do
    local path=$repo/models/pusht-state
    [[ $which == wrist ]] && path=$p/policy
    rm -rf "$p/eval-$which"
    OMP_NUM_THREADS=$threads taskset -c 0 "$bin/lerobot-eval" --policy.path="$path" \
      --policy.device=cpu --env.type=pusht --env.obs_type=environment_state_agent_pos \
      --eval.n_episodes="$episodes" --eval.batch_size="$episodes" --eval.use_async_envs=false --eval.recording=true \
      --seed="$eval_seed" --output_dir="$p/eval-$which" 2>&1 | tee "$p/eval-$which.log" | grep -v Warning | tail -2
  done
  taskset -c 0 "$py" "$here/plugin_equivalence.py" --torch-policy "$repo/models/pusht-state" --wrist-policy "$p/policy" \
    --episodes "$PLUGIN_EPISODES" --seed "$eval_seed" --out "$p/equivalence.json" | tail -3
  "$py" "$here/plugin_results.py" --work "$p" --out "$repo/models/results/plugin-equivalence.json"
}

# The loss curve of the training log.
stage_plot() {
  mkdir -p "$repo/models/results"
  "$py" "$here/pusht_state_results.py" --loss "$work/train.log" --out "$repo/models/results/pusht-state-loss.png"
}

for s in "$@"; do
  "stage_${s//-/_}"
done
