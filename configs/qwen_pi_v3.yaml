# QwenPI_v3 (StarVLA's QwenPI_v3): QwenPI with a LayerNorm+Linear projector per LLM layer to a
# 1024-wide DiT (16 heads), every block cross-attention (StarVLA PR #434's default), and 16
# repeats of each batch (`trainer.repeated_diffusion_steps`). pi0-style flow matching. (StarVLA's
# v3 writes the state into the prompt as text; here the state, when configured, is a DiT token.)
run_id: qwen_pi_v3_libero
run_root_dir: runs
seed: 42

framework:
  name: QwenPI_v3
  qwenvl:
    base_vlm: ./playground/Pretrained_models/Qwen3-VL-4B-Instruct
    attn_implementation: sdpa
    use_bf16: true
  action_model:
    action_model_type: LayerwiseFM
    action_dim: 7
    action_horizon: 16
    hidden_size: 1024
    num_inference_timesteps: 4
    diffusion_model_cfg:
      action_dit_hidden_dim: 1024
      attention_mode: all_cross
      attention_head_dim: 64
      dropout: 0.2

datasets:
  vla_data:
    dataset_py: lerobot_datasets
    data_root_dir: playground/Datasets/LEROBOT_LIBERO_DATA
    data_mix: libero_all
    CoT_prompt: "Your task is {instruction}. To identify the key objects for your task. Locate their bounding boxes in [x1,y1,x2,y2] format."
    per_device_batch_size: 16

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
  repeated_diffusion_steps: 16
  optimizer:
    name: AdamW
    betas: [0.9, 0.95]
    eps: 1.0e-08
    weight_decay: 1.0e-08
