# A VitOFT policy for ALOHA transfer cube, trained from random initialisation on starvla-sim's
# scripted (mocap waypoint) demonstrations: 112x112 top camera, the 14 joint positions as state
# text, 20-step chunks of 14-D joint targets. Sized for the GPU machine (`--backend cuda`):
#   starvla-sim demo --task AlohaTransferCube-v0 --episodes 200 --size 112 --out data/aloha/transfer-cube
# (ALOHA episodes run all 400 steps by default, as ACT and LeRobot record them; episodes cut at the
# first success, `--stop-at-success`, teach the policy to stop at the first touch)
#   echo '{"aloha": [["transfer-cube", 1.0, "aloha"]]}' > data/aloha/mixtures.json
# This config on 200 such episodes (H100, 4300 steps, ~6 min) succeeded on 100/100 unseen seeds
# (benches/results/2026-12-14-aloha-full-horizon.txt). Then evaluate closed loop on unseen seeds
# (re-planning every 10 steps):
#   starvla-sim eval --task AlohaTransferCube-v0 --ckpt runs/vit-oft-aloha --episodes 100 --seed 1000 --size 112 --chunk 10 --out eval/aloha
run_id: vit-oft-aloha
run_root_dir: runs
seed: 7
framework:
  name: VitOFT
  vit: {image_size: 112, patch_size: 8, hidden_size: 192, num_layers: 4, num_heads: 6, intermediate_size: 512, max_text_len: 320}
  action_model: {action_model_type: MLP, action_dim: 14, state_dim: 14, action_horizon: 20}
datasets:
  vla_data:
    data_root_dir: data/aloha
    data_mix: aloha
    per_device_batch_size: 64
    include_state: true
    obs_image_size: [112, 112]
    action_norm: min_max
trainer:
  max_train_steps: 4300
  num_warmup_steps: 100
  save_interval: 500
  eval_interval: 1000
  logging_frequency: 100
  learning_rate: {base: 5.0e-4}
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs: {min_lr: 1.0e-5}
  freeze_modules: ""
  loss_scale: {vla: 1.0}
  gradient_clipping: 1.0
  gradient_accumulation_steps: 1
  optimizer: {name: AdamW, betas: [0.9, 0.95], eps: 1.0e-08, weight_decay: 1.0e-4}
