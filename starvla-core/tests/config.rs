//! The StarVLA YAML schema: a real StarVLA config loads, overrides apply, unknown keys fail with
//! their full path, and the schedule follows transformers' formula.

use starvla_core::config::*;

const LIBERO: &str = include_str!("../../configs/starvla/starvla_cotrain_libero.yaml");

fn ov(key: &str, value: &str) -> Override {
    Override { key: key.into(), value: value.into() }
}

#[test]
fn starvla_libero_config_loads_with_every_value() {
    let cfg = TrainConfig::from_yaml_str(LIBERO, "libero.yaml").unwrap();
    assert_eq!(cfg.framework.name, "QwenGR00T");
    let vl = cfg.framework.qwenvl.as_ref().unwrap();
    assert_eq!(vl.vl_hidden_dim, Some(2048));
    assert_eq!(vl.base_vlm.as_deref(), Some("./playground/Pretrained_models/Qwen3-VL-4B-Instruct"));
    let am = &cfg.framework.action_model;
    assert_eq!((am.action_dim, am.state_dim(), am.horizon_or(16)), (7, Some(7), 8));
    let vla = cfg.datasets.vla_data.as_ref().unwrap();
    assert_eq!(vla.data_mix, "libero_all");
    assert_eq!(vla.per_device_batch_size, 16);
    assert!(vla.cot_prompt.as_ref().unwrap().starts_with("Your task is {instruction}."));
    assert!(!vla.include_state);
    assert_eq!(cfg.datasets.vlm_data.as_ref().unwrap().per_device_batch_size, 4);
    let t = &cfg.trainer;
    assert_eq!((t.max_train_steps, t.num_warmup_steps, t.save_interval), (100_000, 5_000, 5_000));
    assert_eq!((t.eval_interval, t.logging_frequency, t.gradient_accumulation_steps), (100, 10, 4));
    assert_eq!(t.base_lr(), 2.5e-5);
    let groups: Vec<_> = t.lr_groups().collect();
    assert_eq!(groups, vec![("qwen_vl_interface", 1.0e-5), ("action_model", 1.0e-4)]);
    assert_eq!(t.freeze_modules, vec!["qwen_vl_interface".to_string()]);
    assert_eq!((t.loss_scale.vla, t.loss_scale.vlm), (1.0, 0.1));
    assert_eq!(t.clip_norm().unwrap(), Some(1.0));
    assert_eq!(t.optimizer.betas, [0.9, 0.95]);
    assert_eq!((t.optimizer.eps, t.optimizer.weight_decay), (1e-8, 1e-8));
    assert_eq!((cfg.seed, cfg.run_id.as_str()), (42, "starvla"));
    // Keys StarVLA itself ignores are accepted and reported, not silently dropped.
    let ignored: Vec<&str> = cfg.ignored.iter().map(|(k, _)| k.as_str()).collect();
    for key in ["wandb_entity", "trainer.weight_decay", "trainer.gradient_checkpointing", "datasets.vla_data.video_backend"] {
        assert!(ignored.contains(&key), "{key} not reported in {ignored:?}");
    }
}

#[test]
fn overrides_apply_before_typing() {
    let cfg = TrainConfig::from_yaml_with_overrides(
        LIBERO,
        "libero.yaml",
        &[
            ov("trainer.learning_rate.base", "1e-4"),
            ov("framework.name", "QwenPI"),
            ov("trainer.freeze_modules", "qwen_vl_interface, action_model.net"),
            ov("datasets.vla_data.include_state", "true"),
            ov("trainer.optimizer.betas", "[0.8, 0.9]"),
            ov("seed", "7"),
        ],
    )
    .unwrap();
    assert_eq!(cfg.trainer.base_lr(), 1e-4);
    assert_eq!(cfg.framework.name, "QwenPI");
    assert_eq!(cfg.trainer.freeze_modules, vec!["qwen_vl_interface", "action_model.net"]);
    assert!(cfg.datasets.vla_data.unwrap().include_state);
    assert_eq!(cfg.trainer.optimizer.betas, [0.8, 0.9]);
    assert_eq!(cfg.seed, 7);
    // An override of a key that does not exist is rejected like the file would be.
    let err = TrainConfig::from_yaml_with_overrides(LIBERO, "libero.yaml", &[ov("trainer.learning_rte.base", "1")]).unwrap_err();
    assert!(err.to_string().contains("`trainer.learning_rte`"), "{err}");
    // An empty CLI flag (`--trainer.freeze_modules` alone) means "freeze nothing", as in StarVLA.
    let cfg = TrainConfig::from_yaml_with_overrides(LIBERO, "x", &[ov("trainer.freeze_modules", "true")]).unwrap();
    assert!(cfg.trainer.freeze_modules.is_empty());
}

#[test]
fn unknown_keys_are_errors_naming_their_full_path() {
    for (yaml, path) in [
        ("framework: {name: QwenOFT}\nsed: 1\n", "`sed`"),
        ("framework: {name: QwenOFT}\ntrainer: {optimizer: {nme: AdamW}}\n", "`trainer.optimizer.nme`"),
        ("framework: {name: QwenOFT, action_model: {action_dimm: 7}}\n", "`framework.action_model.action_dimm`"),
        ("framework: {name: QwenOFT, action_model: {diffusion_model_cfg: {num_layer: 2}}}\n", "`framework.action_model.diffusion_model_cfg.num_layer`"),
        ("framework: {name: QwenOFT}\ndatasets: {vla_data: {data_mixx: a}}\n", "`datasets.vla_data.data_mixx`"),
        ("framework: {name: QwenOFT}\ntrainer: {scheduler_specific_kwargs: {min_lrr: 1}}\n", "`trainer.scheduler_specific_kwargs.min_lrr`"),
    ] {
        let err = TrainConfig::from_yaml_str(yaml, "bad.yaml").unwrap_err().to_string();
        assert!(err.contains(path) && err.contains("bad.yaml") && err.contains("unknown"), "{yaml} -> {err}");
    }
}

#[test]
fn wrong_types_and_bad_values_name_the_key() {
    let err = TrainConfig::from_yaml_str("framework: {name: QwenOFT}\ntrainer: {max_train_steps: many}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("trainer.max_train_steps"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: VitOFT}\ntrainer: {gradient_accumulation_steps: 0}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("trainer.gradient_accumulation_steps"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: VitOFT}\ntrainer: {optimizer: {name: SGD}}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("trainer.optimizer.name") && err.contains("SGD"), "{err}");
    let err =
        TrainConfig::from_yaml_str("framework: {name: VitOFT}\ntrainer: {gradient_clipping: 1.0, max_grad_norm: 2.0}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("trainer.max_grad_norm"), "{err}");
    let err = TrainConfig::from_yaml_str("trainer: {}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("framework"), "{err}");
    assert!(TrainConfig::from_yaml_str("framework: [unclosed\n", "f.yaml").unwrap_err().to_string().contains("f.yaml"));
}

#[test]
fn lenient_values_match_what_starvla_accepts() {
    // PyYAML reads 1e-05 as a string; StarVLA configs carry it, so a float-like string is accepted.
    let cfg = TrainConfig::from_yaml_str(
        "framework: {name: QwenOFT, action_model: {future_action_window_size: 15}}\n\
         trainer: {learning_rate: {base: '1e-05'}}\n\
         datasets: {vla_data: {include_state: 'False', data_mix: m}}\n",
        "f.yaml",
    )
    .unwrap();
    assert_eq!(cfg.trainer.base_lr(), 1e-5);
    assert!(!cfg.datasets.vla_data.unwrap().include_state);
    assert_eq!(cfg.framework.action_model.horizon_or(8), 16);
}

#[test]
fn resolved_config_round_trips_through_yaml() {
    let cfg = TrainConfig::from_yaml_str(LIBERO, "libero.yaml").unwrap();
    let again = TrainConfig::from_yaml_str(&cfg.to_yaml(), "config.yaml").unwrap();
    assert_eq!(again.framework, cfg.framework);
    assert_eq!(again.trainer, cfg.trainer);
    assert_eq!(again.datasets, cfg.datasets);
    // The full tree keeps the ignored keys too.
    let full = TrainConfig::from_yaml_str(&cfg.full_yaml(), "config.full.yaml").unwrap();
    assert_eq!(full.ignored, cfg.ignored);
}

#[test]
fn cosine_with_min_lr_matches_transformers_formula() {
    let mut t = TrainConfig::from_yaml_str(LIBERO, "libero.yaml").unwrap().trainer;
    t.num_warmup_steps = 10;
    t.max_train_steps = 110;
    let s = t.schedule().unwrap();
    let r = 1e-6 / 2.5e-5; // min_lr is relative to the base group's lr
    let expect = |step: u64| -> f64 {
        if step < 10 {
            step as f64 / 10.0
        } else {
            let p = (step - 10) as f64 / 100.0;
            let c = 0.5 * (1.0 + (std::f64::consts::PI * p).cos());
            c * (1.0 - r) + r
        }
    };
    for step in [0, 1, 5, 9, 10, 11, 35, 60, 99, 110, 150] {
        assert!((s.factor(step) - expect(step)).abs() < 1e-12, "step {step}");
    }
    assert_eq!(s.factor(0), 0.0);
    assert!((s.factor(110) - r).abs() < 1e-12);
    // Other schedules.
    let kw = SchedulerKwargs::default();
    let lin = Schedule::new(SchedulerType::Linear, 2, 12, 1.0, &kw).unwrap();
    assert_eq!((lin.factor(1), lin.factor(2), lin.factor(7), lin.factor(12)), (0.5, 1.0, 0.5, 0.0));
    let cw = Schedule::new(SchedulerType::ConstantWithWarmup, 4, 12, 1.0, &kw).unwrap();
    assert_eq!((cw.factor(2), cw.factor(4), cw.factor(100)), (0.5, 1.0, 1.0));
    assert!(Schedule::new(SchedulerType::CosineWithMinLr, 0, 10, 1.0, &kw).is_err());
}

#[test]
fn sim_eval_takes_defaults_and_rejects_bad_values() {
    let cfg = TrainConfig::from_yaml_str("framework: {name: VitOFT}\ntrainer: {sim_eval: {task: drawer-close-v3}}\n", "s.yaml").unwrap();
    let sim = cfg.trainer.sim_eval.as_ref().unwrap();
    assert_eq!((sim.task.as_str(), sim.episodes, sim.seed, sim.size, sim.execute, sim.ensemble), ("drawer-close-v3", 10, 1000, None, None, false));
    let cfg = TrainConfig::from_yaml_with_overrides(
        "framework: {name: VitOFT}\ntrainer: {sim_eval: {task: reach-v3, size: 64}}\n",
        "s.yaml",
        &[ov("trainer.sim_eval.episodes", "3")],
    )
    .unwrap();
    assert_eq!(cfg.trainer.sim_eval.as_ref().unwrap().episodes, 3);
    for (yaml, key) in [
        ("trainer: {sim_eval: {task: reach-v3, episodes: 0}}", "trainer.sim_eval.episodes"),
        ("trainer: {sim_eval: {task: ' '}}", "trainer.sim_eval.task"),
        ("trainer: {sim_eval: {task: reach-v3, size: 0}}", "trainer.sim_eval.size"),
        ("trainer: {sim_eval: {task: reach-v3, ensemble: true, execute: 2}}", "trainer.sim_eval.execute"),
        ("trainer: {sim_eval: {task: reach-v3, episode: 2}}", "trainer.sim_eval.episode"),
    ] {
        let err = TrainConfig::from_yaml_str(&format!("framework: {{name: VitOFT}}\n{yaml}\n"), "s.yaml").unwrap_err().to_string();
        assert!(err.contains(key), "{yaml} -> {err}");
    }
}

#[test]
fn a_framework_not_built_here_is_refused_on_its_name_before_its_heads_keys() {
    // A StarVLA world-model config: its head's keys would be "unknown" to every head built here.
    let yaml = "framework:\n  name: CosmoPredict2GR00T\n  world_model: {base_wm: /models/Cosmos-Predict2-2B}\n  action_model: {action_model_type: DiT-B, extract_layers: [27]}\n";
    let err = TrainConfig::from_yaml_str(yaml, "cosmos.yaml").unwrap_err().to_string();
    assert!(err.contains("cosmos.yaml") && err.contains("framework.name") && err.contains("CosmoPredict2GR00T"), "{err}");
    assert!(err.contains("Cosmos-Predict2") && err.contains("QwenGR00T") && !err.contains("unknown key"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: QwenXYZ, bogus: 1}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("unknown framework `QwenXYZ`") && err.contains("VitOFT") && !err.contains("bogus"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: [QwenOFT]}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("framework.name"), "{err}");
    for (name, family) in starvla_core::config::framework::BUILT_FRAMEWORKS {
        let cfg = TrainConfig::from_yaml_str(&format!("framework: {{name: {name}}}\n"), "f.yaml").unwrap();
        assert_eq!(cfg.framework.action_model.head, HeadConfig::empty(*family), "{name}");
    }
    // Refused on the name even when the file carries that framework's own head keys, StarVLA's
    // world-model GR00T keys and keys of a head built here alike.
    let yaml = "framework:\n  name: WanGR00T\n  action_model: {action_model_type: DiT-B, hidden_size: 1024, extract_layers: [27], \
                diffusion_model_cfg: {num_layers: 16, cross_attention_dim: 3072}, repeated_diffusion_steps: 8}\n";
    let err = TrainConfig::from_yaml_str(yaml, "wan.yaml").unwrap_err().to_string();
    assert!(err.contains("wan.yaml") && err.contains("`framework.name`") && err.contains("WanGR00T") && err.contains("Wan2.2"), "{err}");
    assert!(!err.contains("extract_layers") && !err.contains("unknown key"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {action_model: {hidden_size: 1}}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("`framework.name`") && err.contains("missing"), "{err}");
}

/// `framework.action_model` is one flat mapping in StarVLA's files: the shared keys and the keys of
/// the framework's head are typed, another head's keys are reported as having no effect (naming
/// the head that reads them), and a key no head reads is an error naming the file and the key.
#[test]
fn action_model_keys_are_read_by_the_frameworks_head() {
    let cfg = TrainConfig::from_yaml_str(
        "framework: {name: QwenGR00T, action_model: {action_dim: 5, action_horizon: 4, hidden_size: 64, diffusion_model_cfg: {num_layers: 2}, \
         rtc: {inference_delay: 2}}}\n",
        "g.yaml",
    )
    .unwrap();
    let am = &cfg.framework.action_model;
    assert_eq!((am.action_dim, am.horizon_or(8)), (5, 4));
    let flow = am.flow().expect("GR00T reads the flow section");
    assert_eq!((flow.hidden_size, flow.diffusion_model_cfg.as_ref().unwrap().num_layers), (Some(64), Some(2)));
    assert_eq!(flow.rtc_options().inference_delay, 2);
    assert!(am.oft().is_none() && am.fast().is_none() && cfg.ignored.is_empty());

    // StarVLA-style files carry one head's keys under another framework: accepted, without effect.
    let cfg = TrainConfig::from_yaml_str(
        "framework: {name: QwenOFT, action_model: {action_model_type: MLP, action_hidden_dim: 32, hidden_size: 1024, \
         diffusion_model_cfg: {num_layers: 16}, fast_tokenizer: /tok}}\n",
        "o.yaml",
    )
    .unwrap();
    assert_eq!(cfg.framework.action_model.oft().unwrap().action_hidden_dim, Some(32));
    let ignored: Vec<(&str, &str)> = cfg.ignored.iter().map(|(k, why)| (k.as_str(), why.as_str())).collect();
    for (key, head) in [
        ("framework.action_model.hidden_size", "flow-matching head of GR00T and PI"),
        ("framework.action_model.diffusion_model_cfg", "flow-matching head of GR00T and PI"),
        ("framework.action_model.fast_tokenizer", "FAST head"),
    ] {
        let why = ignored.iter().find(|(k, _)| *k == key).unwrap_or_else(|| panic!("{key} not reported in {ignored:?}")).1;
        assert!(why.contains(head) && why.contains("QwenOFT uses the OFT head"), "{key}: {why}");
    }
    assert!(cfg.ignored_report().iter().any(|l| l.contains("`framework.action_model.hidden_size` has no effect")));
    // ... and written back only as the head's own: the resolved config reloads without them.
    let yaml = cfg.to_yaml();
    assert!(yaml.contains("action_hidden_dim") && !yaml.contains("hidden_size:") && !yaml.contains("fast_tokenizer"), "{yaml}");
    assert_eq!(TrainConfig::from_yaml_str(&yaml, "config.yaml").unwrap().framework, cfg.framework);

    // Another head's keys are still typed as that head's: a misspelt one is an error.
    let err =
        TrainConfig::from_yaml_str("framework: {name: QwenFast, action_model: {diffusion_model_cfg: {num_layer: 2}}}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("f.yaml") && err.contains("`framework.action_model.diffusion_model_cfg.num_layer`") && err.contains("unknown"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: VitPI, action_model: {noise_s: high}}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("`framework.action_model.noise_s`"), "{err}");
    // A key no head reads names the file, the key and what the framework's head reads.
    let err = TrainConfig::from_yaml_str("framework: {name: VitOFT, action_model: {action_hiden_dim: 2}}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("f.yaml") && err.contains("`framework.action_model.action_hiden_dim`") && err.contains("unknown key"), "{err}");
    assert!(err.contains("`action_hidden_dim`") && err.contains("the OFT head"), "{err}");
    let err = TrainConfig::from_yaml_str("framework: {name: VitOFT, action_model: [1]}\n", "f.yaml").unwrap_err().to_string();
    assert!(err.contains("`framework.action_model`") && err.contains("map"), "{err}");
}

/// A `config.yaml` written before the heads had sections of their own (one flat union of keys, as
/// the resolved config of every earlier run holds it) loads into the same values.
#[test]
fn a_config_saved_before_the_head_sections_loads() {
    let saved = "framework:\n  name: VitPI\n  action_model:\n    action_model_type: LayerwiseFM\n    action_dim: 3\n    state_dim: 2\n    \
                 action_horizon: 4\n    hidden_size: 16\n    repeated_diffusion_steps: 2\n    noise_beta_alpha: 1.5\n    num_inference_timesteps: 4\n    \
                 diffusion_model_cfg:\n      attention_mode: interleaved\n      attention_head_dim: 8\n      output_dim: 16\n    \
                 rtc:\n      inference_delay: 1\n      mode: guided\n      prefix_attention_schedule: exp\n      max_guidance_weight: 10.0\n  \
                 vit:\n    hidden_size: 32\ndatasets: {}\ntrainer: {}\nseed: 42\nrun_root_dir: runs\nrun_id: starvla\n";
    let cfg = TrainConfig::from_yaml_str(saved, "config.yaml").unwrap();
    assert!(cfg.ignored.is_empty(), "{:?}", cfg.ignored);
    let am = &cfg.framework.action_model;
    assert_eq!((am.action_model_type.as_deref(), am.action_dim, am.state_dim(), am.horizon_or(16)), (Some("LayerwiseFM"), 3, Some(2), 4));
    let flow = am.flow().unwrap();
    assert_eq!((flow.hidden_size, flow.repeated_diffusion_steps, flow.noise_beta_alpha), (Some(16), Some(2), Some(1.5)));
    assert_eq!(flow.diffusion_model_cfg.as_ref().unwrap().attention_mode_or(AttentionMode::AllCross), AttentionMode::Interleaved);
    assert_eq!(flow.rtc.as_ref().unwrap().mode, RtcMode::Guided);
    let again = TrainConfig::from_yaml_str(&cfg.to_yaml(), "config.yaml").unwrap();
    assert_eq!(again.framework, cfg.framework);
    for name in ["QwenOFT", "QwenFast"] {
        let key = if name == "QwenOFT" { "action_hidden_dim: 64" } else { "fast_tokenizer: /runs/x/fast_tokenizer" };
        let cfg = TrainConfig::from_yaml_str(&format!("framework:\n  name: {name}\n  action_model:\n    action_dim: 7\n    {key}\n"), "config.yaml").unwrap();
        assert!(cfg.ignored.is_empty() && cfg.to_yaml().contains(key), "{name}");
    }
}

const OXE: &str = include_str!("../../configs/starvla/starvla_cotrain_oxe.yaml");

/// StarVLA's Qwen2.5-VL config (SimplerEnv's OXE co-training) loads as it is.
#[test]
fn starvla_qwen2_5_vl_oxe_config_loads() {
    let cfg = TrainConfig::from_yaml_str(OXE, "starvla_cotrain_oxe.yaml").unwrap();
    assert_eq!(cfg.framework.name, "QwenGR00T");
    let vl = cfg.framework.qwenvl.as_ref().unwrap();
    assert_eq!(vl.base_vlm.as_deref(), Some("./playground/Pretrained_models/Qwen2.5-VL-3B-Instruct"));
    assert_eq!(vl.vl_hidden_dim, Some(2048));
    let am = &cfg.framework.action_model;
    assert_eq!((am.action_dim, am.state_dim(), am.horizon_or(8)), (7, Some(7), 16));
    let vla = cfg.datasets.vla_data.as_ref().unwrap();
    assert_eq!((vla.data_mix.as_str(), vla.per_device_batch_size), ("bridge_rt_1", 16));
    let t = &cfg.trainer;
    assert_eq!((t.max_train_steps, t.gradient_accumulation_steps), (100_000, 1));
    assert!(t.freeze_modules.is_empty());
}

/// Every shipped config (`configs/`, `configs/starvla/`) loads, and every key it writes under
/// `framework.action_model` is read by its framework's head: none is set aside as without effect.
#[test]
fn every_shipped_config_gives_its_head_every_action_model_key() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut files: Vec<_> = [root.clone(), root.join("starvla")]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()))
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    for path in files {
        let cfg = TrainConfig::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let stray: Vec<_> = cfg.ignored.iter().filter(|(k, _)| k.starts_with("framework.action_model")).collect();
        assert!(stray.is_empty(), "{}: {stray:?}", path.display());
        let (_, family) = framework::BUILT_FRAMEWORKS.iter().find(|(n, _)| *n == cfg.framework.name).unwrap();
        assert_eq!(cfg.framework.action_model.head.family(), *family, "{}", path.display());
    }
}
