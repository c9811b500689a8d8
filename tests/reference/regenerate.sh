#!/bin/bash
# (Re)generates the policy fixture cases with the real LeRobot (make_policy_golden.py beside this
# script), strips model.safetensors to model.skeleton (strip_skeleton.py) and copies the case into
# the fixture folder. See README.md beside this file.
#
# usage: tests/reference/regenerate.sh [CASE ...]        (no CASE: every case below)
# env:   LEROBOT_RELEASE which LeRobot release makes the fixtures (default: 0.6.1):
#                          0.6.1  -> tests/fixtures/policy/<case>/        (requirements-lerobot.txt)
#                          0.7.1  -> tests/fixtures/policy-0.7.1/<case>/  (requirements-lerobot-0.7.1.txt)
#                        the same cases and argument lists for both; the interpreter's lerobot
#                        version must be this release (checked before anything is written)
#        LEROBOT_PYTHON  interpreter with that lerobot release (default: python3)
#        PUSHT_PYTHON    interpreter with gym-pusht 0.1.8 (required)
#        WORK            scratch folder for the full, unstripped cases (default: /tmp/golden-work,
#                        /tmp/golden-work-<release> for a release other than 0.6.1)
#        VERIFY=1        also run `make_policy_golden.py verify` on each unstripped case
#        KEEP_MODEL=1    keep WORK/<case>/pretrained_model/model.safetensors (default: deleted
#                        after stripping; pusht-full's is ~1 GB)
#
# A 0.7.1 case keeps no copy of the camera frames its 0.6.1 case holds: share_inputs.py checks
# they are equal, drops obs.image from its io.safetensors and records where the frames are and
# their sha256 in inputs.json (the tests rebuild the full file and check its sha256).
#
# e.g. LEROBOT_RELEASE=0.7.1 LEROBOT_PYTHON=/work/venvs/lerobot071/bin/python \
#        PUSHT_PYTHON=/work/venvs/pusht/bin/python VERIFY=1 tests/reference/regenerate.sh two-level
#
# Rerunning with the pinned versions (requirements-*.txt) gives byte-identical files, meta.json
# included (meta.json records the command line, with absolute paths written as <path>; the
# argument lists below are exactly those recorded, so keep them as they are).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
release=${LEROBOT_RELEASE:-0.6.1}
case $release in
  0.6.1) fixtures=$repo/tests/fixtures/policy; work=${WORK:-/tmp/golden-work} ;;
  0.7.1) fixtures=$repo/tests/fixtures/policy-$release; work=${WORK:-/tmp/golden-work-$release} ;;
  *) echo "LEROBOT_RELEASE=$release: known releases are 0.6.1 and 0.7.1" >&2; exit 2 ;;
esac
py=${LEROBOT_PYTHON:-python3}
: "${PUSHT_PYTHON:?set PUSHT_PYTHON to an interpreter with gym-pusht 0.1.8}"
have=$("$py" -c 'import importlib.metadata as m; print(m.version("lerobot"))')
if [[ $have != "$release" ]]; then
  echo "$py has lerobot $have, LEROBOT_RELEASE is $release" >&2
  exit 2
fi
mkdir -p "$work"
work=$(cd "$work" && pwd)   # absolute, so meta.json records it as <path>

ORDER=(pusht-small pusht-variant pusht-batchnorm obs3-h32-k3 nonsquare-crop no-crop two-level noclip-ddim5 linear-vpred scaled-linear-sample resize-crop camera-480x640 env-state env-state-only quantiles quantile10 two-cameras two-cameras-separate resnet34 resnet50 resnet50-batchnorm resnet101 resnet152 pusht-full arm-6dof)

# the arguments of `make_policy_golden.py generate` for case $1, output folder $2 (sets array G)
case_args() {
  local c=$1 o=$2 p=$PUSHT_PYTHON
  case $c in
    # the three cases of shared/golden/policy (these argument lists reproduce them byte for byte)
    pusht-small) G=(--preset pusht-small --out "$o" --pusht-python "$p" --force) ;;
    pusht-variant) G=(--preset pusht-variant --out "$o" --pusht-python "$p" --force) ;;
    pusht-batchnorm) G=(--case pusht-batchnorm --out "$o" --seed 5 --env-seed 5 --steps 16 --ddim-steps 10
      --overrides '{"down_dims": [64, 128, 256], "use_group_norm": false}' --pusht-python "$p") ;;
    # this project's cases
    obs3-h32-k3) G=(--case obs3-h32-k3 --out "$o" --seed 11 --steps 24 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"n_obs_steps":3,"horizon":32,"n_action_steps":12,"kernel_size":3,"clip_sample_range":0.8}'
      --description 'Push-T config with down_dims (64,128,256), n_obs_steps 3, horizon 32, n_action_steps 12, kernel_size 3, clip_sample_range 0.8; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    nonsquare-crop) G=(--case nonsquare-crop --out "$o" --seed 12 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"image_shape":[3,81,121],"crop_shape":[64,96]}'
      --description 'Push-T config with down_dims (64,128,256), image 3x81x121 (512 canvas resized with INTER_AREA), centre crop 64x96 (margins 17 and 25: torchvision rounds the offsets 8.5 and 12.5 half to even, to 8 and 12), feature map 2x3; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    no-crop) G=(--case no-crop --out "$o" --seed 13 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"crop_shape":null,"spatial_softmax_num_keypoints":16}'
      --description 'Push-T config with down_dims (64,128,256), no crop (crop_shape null: the full 96x96 frame, feature map 3x3), 16 spatial-softmax keypoints; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    two-level) G=(--case two-level --out "$o" --seed 14 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128],"n_groups":4,"diffusion_step_embed_dim":32}'
      --description 'Push-T config with two U-Net levels, down_dims (64,128), GroupNorm with 4 groups, diffusion step embedding 32; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    noclip-ddim5) G=(--case noclip-ddim5 --out "$o" --seed 15 --steps 16 --ddim-steps 5
      --overrides '{"down_dims":[64,128,256],"clip_sample":false,"noise_scheduler_type":"DDIM","num_inference_steps":5}'
      --description 'Push-T config with down_dims (64,128,256), clip_sample false; DDIM 5 steps saved in config.json and sampled.'
      --pusht-python "$p") ;;
    linear-vpred) G=(--case linear-vpred --out "$o" --seed 18 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"beta_schedule":"linear"}' --unchecked-set 'prediction_type="v_prediction"'
      --description 'Push-T config with down_dims (64,128,256), linear betas (beta_start 1e-4, beta_end 0.02), v_prediction (set after LeRobot validation, which refuses it; diffusers runs it); DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    scaled-linear-sample) G=(--case scaled-linear-sample --out "$o" --seed 19 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"beta_schedule":"scaled_linear","beta_start":0.00085,"beta_end":0.012,"prediction_type":"sample","noise_scheduler_type":"DDIM","num_inference_steps":10}'
      --description 'Push-T config with down_dims (64,128,256), scaled_linear betas (beta_start 0.00085, beta_end 0.012), prediction_type sample; DDIM 10 steps saved in config.json and sampled.'
      --pusht-python "$p") ;;
    resize-crop) G=(--case resize-crop --out "$o" --seed 20 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"image_shape":[3,120,160],"resize_shape":[96,128],"crop_ratio":0.875}'
      --description 'Push-T config with down_dims (64,128,256), image 3x120x160 resized to 96x128 (torchvision Resize: bilinear, antialias), crop_ratio 0.875 (LeRobot derives crop_shape 84x112); DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    camera-480x640) G=(--case camera-480x640 --out "$o" --seed 21 --steps 2 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"image_shape":[3,480,640],"resize_shape":[240,320],"crop_ratio":0.9}'
      --description 'Push-T config with down_dims (64,128,256) at a camera resolution: image 3x480x640 resized to 240x320, crop_ratio 0.9 (crop 216x288, feature map 7x9); 2 steps, 1 chunk (frames are 0.9 MB each); DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    two-cameras) G=(--case two-cameras --out "$o" --seed 23 --steps 16 --ddim-steps 10 --cameras scene,gripper
      --overrides '{"down_dims":[64,128,256]}'
      --description 'Push-T config with down_dims (64,128,256) and two cameras, observation.images.scene (the frame) and observation.images.gripper (a pusher-centred view), in that order (not alphabetical), one shared encoder; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    two-cameras-separate) G=(--case two-cameras-separate --out "$o" --seed 24 --steps 16 --ddim-steps 10 --cameras scene,gripper
      --overrides '{"down_dims":[64,128,256],"use_separate_rgb_encoder_per_camera":true,"use_group_norm":false}'
      --description 'Push-T config with down_dims (64,128,256), two cameras (scene, gripper: a pusher-centred view), one encoder per camera (rgb_encoder.0 / rgb_encoder.1), BatchNorm backbones; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    resnet34) G=(--case resnet34 --out "$o" --seed 25 --steps 9 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"vision_backbone":"resnet34"}'
      --description 'Push-T config with down_dims (64,128,256) and a torchvision resnet34 trunk (BasicBlocks, layers of 3, 4, 6, 3 blocks), GroupNorm; 9 steps, 2 chunks; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    resnet50) G=(--case resnet50 --out "$o" --seed 26 --steps 9 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"vision_backbone":"resnet50"}'
      --description 'Push-T config with down_dims (64,128,256) and a torchvision resnet50 trunk (Bottlenecks, expansion 4, layers of 3, 4, 6, 3 blocks: a 2048-channel feature map), GroupNorm; 9 steps, 2 chunks; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    resnet50-batchnorm) G=(--case resnet50-batchnorm --out "$o" --seed 27 --steps 9 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"vision_backbone":"resnet50","use_group_norm":false}'
      --description 'Push-T config with down_dims (64,128,256) and a torchvision resnet50 trunk with BatchNorm (eval statistics from the generator, folded into the convs by wrist), conv3/bn3 included; 9 steps, 2 chunks; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    resnet101) G=(--case resnet101 --out "$o" --seed 28 --steps 9 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"vision_backbone":"resnet101"}'
      --description 'Push-T config with down_dims (64,128,256) and a torchvision resnet101 trunk (Bottlenecks, layers of 3, 4, 23, 3 blocks), GroupNorm; 9 steps, 2 chunks; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    resnet152) G=(--case resnet152 --out "$o" --seed 29 --steps 9 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"vision_backbone":"resnet152"}'
      --description 'Push-T config with down_dims (64,128,256) and a torchvision resnet152 trunk (Bottlenecks, layers of 3, 8, 36, 3 blocks: 50 blocks), GroupNorm; 9 steps, 2 chunks; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    pusht-full) G=(--case pusht-full --out "$o" --seed 16 --steps 9 --ddim-steps 10 --overrides '{}'
      --description 'The full Push-T checkpoint configuration (PUSHT_BASE: down_dims 512,1024,2048; model.safetensors ~1.05 GB, ships as a skeleton); DDPM in config.json, sampled with DDIM 10 steps; 9 steps, 2 chunks.'
      --pusht-python "$p") ;;
    arm-6dof) G=(--case arm-6dof --out "$o" --seed 27 --steps 1 --ddim-steps 10 --cameras front,wrist --arm-dof 6
      --overrides '{"horizon":64,"n_action_steps":32,"use_group_norm":false,"use_separate_rgb_encoder_per_camera":true,"crop_shape":null,"image_shape":[3,480,640],"resize_shape":[240,320]}'
      --description 'A real-arm configuration: LeRobot 0.6.1 DiffusionConfig class defaults (horizon 64, n_action_steps 32, BatchNorm ResNet18, one encoder per camera, down_dims 512/1024/2048, no crop) for a 6-DoF arm with two 480x640 cameras (observation.images.front: the scene frame, observation.images.wrist: a pusher-centred view) resized to 240x320 (feature map 8x10), 6-D state and action (a fixed joint trajectory); pretrained_backbone_weights null (weights from the generator; ImageNet weights would need a download); model.safetensors ~1.1 GB, ships as a skeleton; 1 step, 1 chunk (frames are 0.9 MB each; the queue holds two copies of the first observation, as at every episode start); DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    env-state) G=(--case env-state --out "$o" --seed 17 --steps 16 --ddim-steps 10 --env-state
      --overrides '{"down_dims":[64,128,256]}'
      --description 'Push-T config with down_dims (64,128,256), camera + observation.environment_state (the 16 gym-pusht block keypoints, MIN_MAX): global_cond per step [state, features, env_state]; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    env-state-only) G=(--case env-state-only --out "$o" --seed 20 --steps 16 --ddim-steps 10 --env-state --no-camera
      --overrides '{"down_dims":[64,128,256]}'
      --description 'Push-T config with down_dims (64,128,256), no camera: observation.state + observation.environment_state (the 16 gym-pusht block keypoints, MIN_MAX) only, global_cond per step [state, env_state]; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    quantiles) G=(--case quantiles --out "$o" --seed 22 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"normalization_mapping":{"VISUAL":"MEAN_STD","STATE":"QUANTILES","ACTION":"QUANTILES"}}'
      --description 'Push-T config with down_dims (64,128,256), QUANTILES normalisation of state and action (q01/q99 of the QUANTILE_STATS table), image MEAN_STD; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    quantile10) G=(--case quantile10 --out "$o" --seed 28 --steps 16 --ddim-steps 10
      --overrides '{"down_dims":[64,128,256],"normalization_mapping":{"VISUAL":"MEAN_STD","STATE":"QUANTILE10","ACTION":"QUANTILE10"}}'
      --description 'Push-T config with down_dims (64,128,256), QUANTILE10 normalisation of state and action (q10/q90 of the QUANTILE_STATS table: values outside the deciles map beyond [-1, 1]), image MEAN_STD; DDPM in config.json, sampled with DDIM 10 steps.'
      --pusht-python "$p") ;;
    *) echo "unknown case $c (known: ${ORDER[*]})" >&2; exit 2 ;;
  esac
}

cases=("$@")
[[ ${#cases[@]} -gt 0 ]] || cases=("${ORDER[@]}")
for c in "${cases[@]}"; do
  out=$work/$c
  case_args "$c" "$out"
  rm -rf "$out"
  "$py" "$here/make_policy_golden.py" generate "${G[@]}"
  if [[ ${VERIFY:-0} == 1 ]]; then
    "$py" "$here/make_policy_golden.py" verify "$out" --pusht-python "$PUSHT_PYTHON"
  fi
  dst=$fixtures/$c
  rm -rf "$dst"
  mkdir -p "$dst/pretrained_model"
  cp "$out/meta.json" "$out/io.safetensors" "$dst/"
  for f in "$out"/pretrained_model/*; do
    [[ $(basename "$f") == model.safetensors ]] || cp "$f" "$dst/pretrained_model/"
  done
  python3 "$here/strip_skeleton.py" "$out/pretrained_model/model.safetensors" "$dst/pretrained_model"
  # another release's case keeps no copy of the frames the 0.6.1 case of the same seeds holds
  if [[ $release != 0.6.1 && -f $repo/tests/fixtures/policy/$c/io.safetensors ]]; then
    python3 "$here/share_inputs.py" "$dst" "$repo/tests/fixtures/policy" "$c"
  fi
  chmod 644 "$dst"/* "$dst"/pretrained_model/* 2>/dev/null || true
  chmod 755 "$dst/pretrained_model"
  [[ ${KEEP_MODEL:-0} == 1 ]] || rm -f "$out/pretrained_model/model.safetensors"
done
