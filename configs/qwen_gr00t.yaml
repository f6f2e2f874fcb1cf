# QwenGR00T (StarVLA's QwenGR00T, after NVIDIA GR00T N1.5): Qwen3-VL is System 2, a DiT-B
# flow-matching action expert System 1. The DiT's tokens are [state | 32 learned future tokens |
# 8 noisy action tokens]; its blocks alternate cross-attention to the VLM's last layer (with the
# padding mask) and self-attention (`attention_mode: interleaved`), conditioned on the flow time
# through AdaLayerNorm. Training: Beta(1.5, 1) times, each batch repeated 8 times, MSE on the
# velocity; inference: 4 Euler steps from noise. StarVLA's keys and defaults throughout.
run_id: qwen_gr00t_libero
run_root_dir: runs
seed: 42

framework:
  name: QwenGR00T
  qwenvl:
    base_vlm: ./playground/Pretrained_models/Qwen3-VL-4B-Instruct
    attn_implementation: sdpa
    use_bf16: true
  action_model:
    action_model_type: DiT-B
    action_dim: 7
    state_dim: 7
    action_horizon: 8
    hidden_size: 1024
    num_target_vision_tokens: 32
    repeated_diffusion_steps: 8
    noise_beta_alpha: 1.5
    noise_beta_beta: 1.0
    noise_s: 0.999
    num_timestep_buckets: 1000
    num_inference_timesteps: 4
    diffusion_model_cfg:
      num_layers: 16
      attention_mode: interleaved
      output_dim: 1024
      dropout: 0.2

datasets:
  vla_data:
    dataset_py: lerobot_datasets
    data_root_dir: playground/Datasets/LEROBOT_LIBERO_DATA
    data_mix: libero_all
    CoT_prompt: "Your task is {instruction}. To identify the key objects for your task. Locate their bounding boxes in [x1,y1,x2,y2] format."
    per_device_batch_size: 16
    include_state: true

trainer:
  max_train_steps: 30000
  num_warmup_steps: 5000
  save_interval: 5000
  eval_interval: 100
  logging_frequency: 10
  learning_rate:
    base: 2.5e-05
    qwen_vl_interface: 1.0e-05
    action_model: 1.0e-04
  lr_scheduler_type: cosine_with_min_lr
  scheduler_specific_kwargs:
    min_lr: 1.0e-06
  freeze_modules: ""
  loss_scale:
    vla: 1.0
  gradient_clipping: 1.0
  gradient_accumulation_steps: 1
  optimizer:
    name: AdamW
    betas: [0.9, 0.95]
    eps: 1.0e-08
    weight_decay: 1.0e-08
