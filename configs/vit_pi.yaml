# VitPI on the built-in reach task (as configs/builtin_reach.yaml, with the PI head):
#   cargo run --release -p starvla-train -- --config configs/vit_pi.yaml
# StarVLA's layer-wise cross-DiT (QwenPI / QwenFM; pi0-style flow matching) on the small ViT
# backbone: DiT block i cross-attends backbone layer i; the DiT runs at the backbone width
# (64 = 4 heads x 16). `--framework.name VitPI_v3` adds QwenPI_v3's per-layer projectors to
# `action_dit_hidden_dim` with all-cross attention. Real-time chunking defaults: `rtc`.
run_id: vit-pi
run_root_dir: runs
seed: 42

framework:
  name: VitPI
  vit:
    image_size: 32
    patch_size: 8
    hidden_size: 64
    num_layers: 2
    num_heads: 4
    intermediate_size: 128
    max_text_len: 160
  action_model:
    action_model_type: LayerwiseFM
    action_dim: 3
    action_horizon: 4
    hidden_size: 128
    add_pos_embed: true
    max_seq_len: 1024
    repeated_diffusion_steps: 2
    noise_beta_alpha: 1.5
    noise_beta_beta: 1.0
    noise_s: 0.999
    num_timestep_buckets: 1000
    num_inference_timesteps: 4
    num_target_vision_tokens: 8
    diffusion_model_cfg:
      attention_mode: all_cross
      attention_head_dim: 16
      dropout: 0.0
      final_dropout: true
      norm_type: ada_norm
      positional_embeddings: null
    rtc:
      inference_delay: 1
      mode: simulated_delay
      prefix_attention_schedule: exp
      max_guidance_weight: 10.0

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
