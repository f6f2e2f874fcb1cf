# VitGR00T on the built-in reach task (as configs/builtin_reach.yaml, with the GR00T head):
#   cargo run --release -p starvla-train -- --config configs/vit_gr00t.yaml
# The GR00T N1.5 flow-matching DiT (StarVLA's QwenGR00T head) on the small ViT backbone. StarVLA's
# keys and defaults; the DiT is scaled down from DiT-B (768 wide, 16 layers) for two CPU cores.
# On Qwen3-VL, leave diffusion_model_cfg's sizes out to get DiT-B.
run_id: vit-gr00t
run_root_dir: runs
seed: 42

framework:
  name: VitGR00T
  vit:
    image_size: 32
    patch_size: 8
    hidden_size: 64
    num_layers: 2
    num_heads: 4
    intermediate_size: 128
    max_text_len: 160
  action_model:
    action_model_type: DiT-B
    action_dim: 3
    action_horizon: 4
    hidden_size: 128
    add_pos_embed: true
    max_seq_len: 1024
    repeated_diffusion_steps: 4
    noise_beta_alpha: 1.5
    noise_beta_beta: 1.0
    noise_s: 0.999
    num_timestep_buckets: 1000
    num_inference_timesteps: 4
    num_target_vision_tokens: 8
    diffusion_model_cfg:
      attention_mode: interleaved
      num_attention_heads: 4
      attention_head_dim: 16
      num_layers: 4
      output_dim: 64
      dropout: 0.0
      final_dropout: true
      norm_type: ada_norm
      positional_embeddings: null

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
