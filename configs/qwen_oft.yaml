# QwenOFT (StarVLA's QwenOFT, after OpenVLA-OFT, Kim et al. 2025): Qwen3-VL + the OFT head. The
# prompt ends in " Please predict the next 8 robot actions: <action>🔍...🔍<action>."; the last
# layer's hidden states at the 8 placeholders go through a per-token MLPResNet to the actions,
# trained with L1. StarVLA's keys throughout; `base_vlm` is a local HF snapshot directory
# (config.json, tokenizer.json, safetensors: 4.57 or 5.x layout); nothing is downloaded.
run_id: qwen_oft_libero
run_root_dir: runs
seed: 42

framework:
  name: QwenOFT
  qwenvl:
    base_vlm: ./playground/Pretrained_models/Qwen3-VL-4B-Instruct
    attn_implementation: sdpa
    use_bf16: true
  action_model:
    action_model_type: MLP
    action_dim: 7
    action_horizon: 8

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
  optimizer:
    name: AdamW
    betas: [0.9, 0.95]
    eps: 1.0e-08
    weight_decay: 1.0e-08
