# The built-in reach task (no simulator needed): `starvla-train --config configs/builtin_reach.yaml`,
# and what `starvla-train` runs with no arguments when built without the `sim` feature.
# A VitOFT policy (small ViT + byte-text backbone, OFT head) learns, from random initialisation,
# the built-in reach task: the image shows one block, the instruction says whether to pick it up
# or touch its left or right side, and the 4-step action chunk (x, y, gripper) moves the end
# effector there. Every key here is a StarVLA key except framework.vit (the small backbone's
# sizes) and datasets.vla_data.action_norm.
run_id: builtin-reach
run_root_dir: runs
seed: 42

framework:
  name: VitOFT
  vit:
    image_size: 32
    patch_size: 8
    hidden_size: 64
    num_layers: 2
    num_heads: 4
    intermediate_size: 128
    max_text_len: 160
  action_model:
    action_model_type: MLP
    action_dim: 3
    action_horizon: 4

datasets:
  vla_data:
    data_mix: builtin_reach
    per_device_batch_size: 16
    action_norm: min_max

trainer:
  max_train_steps: 1200
  num_warmup_steps: 30
  save_interval: 400
  eval_interval: 200
  logging_frequency: 50
  learning_rate:
    base: 1.0e-3
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs:
    min_lr: 5.0e-5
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
