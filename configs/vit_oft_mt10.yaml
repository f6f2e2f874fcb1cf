# One VitOFT policy for the ten MetaWorld MT10 tasks, trained from random initialisation on
# starvla-sim's expert demonstrations (64x64 `corner2` camera, 4-D state as text, 8-step chunks);
# the instruction decides the task. Small enough that evaluation runs the policy on CPU cores;
# trained on the GPU machine (`--backend cuda`). Make the data:
#   for t in reach-v3 push-v3 pick-place-v3 door-open-v3 drawer-open-v3 drawer-close-v3 \
#            button-press-topdown-v3 peg-insert-side-v3 window-open-v3 window-close-v3; do
#     starvla-sim demo --task $t --episodes 50 --size 64 --out data/metaworld/$t; done
#   and a data/metaworld/mixtures.json with an `mt10` entry listing the ten, e.g.
#   {"mt10": [["reach-v3", 1.0, "sawyer"], ["push-v3", 1.0, "sawyer"], ...]}
# then evaluate each task on unseen seeds:
#   starvla-sim eval --task reach-v3 --ckpt runs/vit-oft-mt10 --episodes 50 --seed 1000 --size 64 --out eval/reach-v3
run_id: vit-oft-mt10
run_root_dir: runs
seed: 7
framework:
  name: VitOFT
  vit: {image_size: 64, patch_size: 8, hidden_size: 128, num_layers: 3, num_heads: 4, intermediate_size: 256, max_text_len: 160}
  action_model: {action_model_type: MLP, action_dim: 4, state_dim: 4, action_horizon: 8}
datasets:
  vla_data:
    data_root_dir: data/metaworld
    data_mix: mt10
    per_device_batch_size: 64
    include_state: true
    obs_image_size: [64, 64]
    action_norm: min_max
trainer:
  max_train_steps: 4000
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
