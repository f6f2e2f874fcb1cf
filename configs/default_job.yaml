# The job `cargo run --release -p starvla-train` runs with no arguments (embedded in the binary).
# starvla-sim's scripted expert records 16 demonstrations of MetaWorld button-press-topdown (the
# button box is placed at random, so the policy must find it in the 64x64 `corner2` image; 4-D
# state; PNG frames, kept in data/default-job and reused by later runs) and 2 held-out ones; a
# small VitOFT policy (ViT + byte-level text, OFT head) learns them from random initialisation;
# then it drives the simulator closed loop from 20 unseen seeds (the first episode saved as a
# rollout video). About 7 minutes on 2 CPU cores.
# The same job from a file: `starvla-train --config configs/default_job.yaml --make-demos 16`.
# Every key is a StarVLA key except framework.vit (the small backbone's sizes),
# datasets.vla_data.action_norm and trainer.sim_eval (the closed-loop evaluation).
run_id: default-job
run_root_dir: runs
seed: 7

framework:
  name: VitOFT
  vit:
    image_size: 64
    patch_size: 16
    hidden_size: 64
    num_layers: 2
    num_heads: 4
    intermediate_size: 128
    max_text_len: 160
  action_model:
    action_model_type: MLP
    action_dim: 4
    state_dim: 4
    action_horizon: 8

datasets:
  vla_data:
    data_root_dir: data/default-job
    data_mix: default_job
    per_device_batch_size: 16
    include_state: true
    obs_image_size: [64, 64]
    action_norm: min_max

trainer:
  max_train_steps: 1500
  num_warmup_steps: 50
  save_interval: 500
  # Closed-loop evaluation is the slow part on a CPU (rendering): only at the end here.
  eval_interval: 1500
  logging_frequency: 50
  learning_rate:
    base: 1.0e-3
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs:
    min_lr: 2.0e-5
  freeze_modules: ""
  loss_scale:
    vla: 1.0
  gradient_clipping: 1.0
  gradient_accumulation_steps: 1
  optimizer:
    name: AdamW
    betas: [0.9, 0.95]
    eps: 1.0e-08
    weight_decay: 1.0e-4
  sim_eval:
    task: button-press-topdown-v3
    episodes: 20
    seed: 1000
    # the expert needs ~65 steps; a failed episode would otherwise render the whole 500-step horizon
    max_steps: 150
    # re-plan after half of each 8-step chunk
    execute: 4
    # one rollout video of the final policy: runs/default-job/sim_eval/steps_1500/episode_000_seed1000.mp4
    videos: 1
