run_id: vit-oft-aloha
run_root_dir: runs
seed: 7
framework:
  name: VitOFT
  vit:
    image_size: 112
    patch_size: 8
    hidden_size: 192
    num_layers: 4
    num_heads: 6
    intermediate_size: 512
    max_text_len: 320
  action_model:
    action_model_type: MLP
    action_dim: 14
    state_dim: 14
    action_horizon: 20
datasets:
  vla_data:
    data_root_dir: data/aloha
    data_mix: aloha
    per_device_batch_size: 64
    include_state: true
    obs_image_size:
    - 112
    - 112
    action_norm: min_max
trainer:
  max_train_steps: 4300
  num_warmup_steps: 100
  save_interval: 250
  eval_interval: 1000
  logging_frequency: 100
  learning_rate:
    base: 0.0005
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs:
    min_lr: 0.00001
  freeze_modules: ""
  loss_scale:
    vla: 1.0
  gradient_clipping: 1.0
  gradient_accumulation_steps: 1
  optimizer:
    name: AdamW
    betas:
    - 0.9
    - 0.95
    eps: 1.0e-8
    weight_decay: 0.0001
