# QwenFast (StarVLA's QwenFast; FAST tokenisation of Pertsch et al. 2025, as in pi0-FAST):
# Qwen3-VL answers with action tokens. Each 16-step chunk is DCT-compressed (orthonormal, along
# time), scaled by 10, rounded and BPE-tokenised; BPE id k is the LLM token <robot_action_k>
# (2048 tokens appended to the vocabulary). Training is causal-LM cross-entropy on the answer;
# inference is generation constrained to action tokens and <|im_end|>. Without
# `action_model.fast_tokenizer` (a FAST processor directory: processor_config.json +
# tokenizer.json, e.g. one fitted by openpi/lerobot), the BPE is fitted on the training actions
# and saved as <run>/fast_tokenizer/.
run_id: qwen_fast_libero
run_root_dir: runs
seed: 42

framework:
  name: QwenFast
  qwenvl:
    base_vlm: ./playground/Pretrained_models/Qwen3-VL-4B-Instruct
    attn_implementation: sdpa
    use_bf16: true
  action_model:
    action_model_type: FAST
    action_dim: 7
    action_horizon: 16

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
