//! The run layout, module <-> safetensors under PyTorch names, and atomicity: an interrupted save
//! leaves the previous checkpoint loadable.

use std::collections::BTreeMap;

use burn::backend::NdArray;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Tensor, TensorData};
use starvla_core::checkpoint::{RunDir, TrainState, resolve_weights};
use starvla_core::config::TrainConfig;
use starvla_core::nn::{RmsNorm, RmsNormConfig};
use starvla_core::tensor_io::{HostTensor, LoadOptions, TensorSource, collect_params, load_module, param_shapes};

type B = NdArray<f32>;

#[derive(Module, Debug)]
struct Block<B: burn::tensor::backend::Backend> {
    proj: Linear<B>,
    norm: RmsNorm<B>,
}

#[derive(Module, Debug)]
struct Net<B: burn::tensor::backend::Backend> {
    layers: Vec<Block<B>>,
    head: Linear<B>,
}

fn net(seed: u64) -> Net<B> {
    let dev = Default::default();
    <B as burn::tensor::backend::Backend>::seed(&dev, seed);
    Net {
        layers: (0..2).map(|_| Block { proj: LinearConfig::new(3, 5).init(&dev), norm: RmsNormConfig::new(5).init(&dev) }).collect(),
        head: LinearConfig::new(5, 2).with_bias(false).init(&dev),
    }
}

fn values(n: &Net<B>) -> Vec<f32> {
    collect_params::<B, _>(n, None).values().flat_map(|t| t.data.to_vec::<f32>().unwrap()).collect()
}

#[test]
fn parameters_get_pytorch_names_and_layout() {
    let n = net(1);
    let shapes = param_shapes::<B, _>(&n);
    let names: Vec<&str> = shapes.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        vec![
            "head.weight",
            "layers.0.norm.weight",
            "layers.0.proj.bias",
            "layers.0.proj.weight",
            "layers.1.norm.weight",
            "layers.1.proj.bias",
            "layers.1.proj.weight"
        ]
    );
    // nn.Linear(3, 5).weight is [5, 3] in PyTorch.
    assert_eq!(shapes["layers.0.proj.weight"], vec![5, 3]);
    assert_eq!(shapes["head.weight"], vec![2, 5]);
    let p = collect_params::<B, _>(&n, None);
    let burn_w = n.layers[0].proj.weight.val().into_data().to_vec::<f32>().unwrap(); // [3, 5]
    let torch_w = p["layers.0.proj.weight"].data.to_vec::<f32>().unwrap(); // [5, 3]
    for i in 0..3 {
        for o in 0..5 {
            assert_eq!(burn_w[i * 5 + o], torch_w[o * 3 + i]);
        }
    }
}

#[derive(Module, Debug)]
enum AnyNet<B: burn::tensor::backend::Backend> {
    Small(Net<B>),
}

#[test]
fn enum_variants_add_no_path_component() {
    let wrapped = AnyNet::Small(net(1));
    let names: Vec<String> = param_shapes::<B, _>(&wrapped).into_keys().collect();
    assert_eq!(names, param_shapes::<B, _>(&net(1)).into_keys().collect::<Vec<_>>());
    let src = TensorSource::from_map(collect_params::<B, _>(&net(1), None), "x");
    let (_, report) = load_module(AnyNet::Small(net(2)), &src, &LoadOptions::default()).unwrap();
    report.strict("x").unwrap();
}

#[test]
fn load_reports_missing_and_unexpected_by_name_and_rejects_bad_shapes() {
    let a = net(1);
    let mut tensors = collect_params::<B, _>(&a, None);
    tensors.remove("layers.1.norm.weight");
    tensors.insert("layers.9.extra".into(), HostTensor { shape: vec![1], data: TensorData::new(vec![1.0f32], [1]) });
    let src = TensorSource::from_map(tensors.clone(), "ckpt.safetensors");
    let (b, report) = load_module(net(2), &src, &LoadOptions::default()).unwrap();
    assert_eq!(report.missing, vec!["layers.1.norm.weight"]);
    assert_eq!(report.unexpected, vec!["layers.9.extra"]);
    let err = report.strict("ckpt.safetensors").unwrap_err().to_string();
    assert!(err.contains("missing tensors: layers.1.norm.weight") && err.contains("unexpected tensors: layers.9.extra"), "{err}");
    assert_eq!(b.head.weight.val().into_data(), a.head.weight.val().into_data());
    // `only` (StarVLA's reload_modules) loads one subtree.
    let (c, report) = load_module(net(2), &src, &LoadOptions { only: vec!["head".into()], ..Default::default() }).unwrap();
    assert_eq!(report.loaded, vec!["head.weight"]);
    assert!(report.missing.is_empty() && report.unexpected.is_empty());
    assert_eq!(c.head.weight.val().into_data(), a.head.weight.val().into_data());
    assert_ne!(c.layers[0].proj.weight.val().into_data(), a.layers[0].proj.weight.val().into_data());
    // A wrong shape is an error naming the tensor.
    tensors.insert("head.weight".into(), HostTensor { shape: vec![5, 2], data: TensorData::new(vec![0.0f32; 10], [5, 2]) });
    let src = TensorSource::from_map(tensors, "ckpt.safetensors");
    let err = load_module(net(2), &src, &LoadOptions::default()).unwrap_err().to_string();
    assert!(err.contains("head.weight") && err.contains("[5, 2]") && err.contains("[2, 5]"), "{err}");
}

#[test]
fn run_directory_round_trip_with_resume_state() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path().join("run")).unwrap();
    let cfg = TrainConfig::from_yaml_str("framework: {name: QwenOFT}\nwandb_project: p\n", "c.yaml").unwrap();
    run.write_config(&cfg).unwrap();
    assert_eq!(run.read_config().unwrap().framework, cfg.framework);
    assert!(std::fs::read_to_string(run.root().join("config.full.yaml")).unwrap().contains("wandb_project"));
    let a = net(1);
    let state = TrainState {
        tensors: BTreeMap::from([("adam.m.head.weight".to_string(), HostTensor { shape: vec![2], data: TensorData::new(vec![0.5f32, -0.5], [2]) })]),
        meta: serde_json::json!({"step": 10, "cursor": 80}),
    };
    run.save_checkpoint(10, &collect_params::<B, _>(&a, None), Some(&state)).unwrap();
    assert_eq!(run.latest_step().unwrap(), Some(10));
    assert!(run.model_path(10).ends_with("checkpoints/steps_10_model.safetensors"));
    let (b, report) = load_module(net(2), &run.load_model(10).unwrap(), &LoadOptions::default()).unwrap();
    report.strict("x").unwrap();
    assert_eq!(values(&a), values(&b));
    let back = run.load_train_state(10).unwrap();
    assert_eq!(back.meta, state.meta);
    assert_eq!(back.tensors["adam.m.head.weight"].data.to_vec::<f32>().unwrap(), vec![0.5, -0.5]);
    assert_eq!(std::fs::read_to_string(run.summary_path()).unwrap(), "{\"steps\":10}\n");
    assert_eq!(resolve_weights(run.root()).unwrap(), run.model_path(10));
}

#[test]
fn an_interrupted_save_leaves_the_previous_checkpoint_loadable() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path()).unwrap();
    let a = net(1);
    run.save_checkpoint(100, &collect_params::<B, _>(&a, None), None).unwrap();
    // A crash while writing step 200's weights: only a partial temporary file exists.
    let tmp = starvla_core::atomic::temp_path(&run.model_path(200));
    std::fs::write(&tmp, b"partial").unwrap();
    assert_eq!(run.latest_step().unwrap(), Some(100));
    // A crash after step 200's weights but before its summary line: still step 100.
    std::fs::write(run.model_path(200), b"garbage, never completed").unwrap();
    assert_eq!(run.latest_step().unwrap(), Some(100));
    assert_eq!(resolve_weights(dir.path()).unwrap(), run.model_path(100));
    let (b, report) = load_module(net(3), &run.load_model(100).unwrap(), &LoadOptions::default()).unwrap();
    report.strict("x").unwrap();
    assert_eq!(values(&a), values(&b));
    // A failed write (the target is a directory) reports the path and changes nothing.
    std::fs::create_dir_all(run.model_path(300)).unwrap();
    let err = run.save_checkpoint(300, &collect_params::<B, _>(&a, None), None).unwrap_err().to_string();
    assert!(err.contains("steps_300_model.safetensors"), "{err}");
    assert_eq!(run.latest_step().unwrap(), Some(100));
    // Saving again overwrites atomically and the summary records each step once.
    run.save_checkpoint(100, &collect_params::<B, _>(&a, None), None).unwrap();
    run.save_checkpoint(400, &collect_params::<B, _>(&a, None), None).unwrap();
    assert_eq!(std::fs::read_to_string(run.summary_path()).unwrap(), "{\"steps\":100}\n{\"steps\":400}\n");
    // Corrupt weights are reported with the file name.
    let err = TensorSource::from_file(&run.model_path(200)).err().unwrap().to_string();
    assert!(err.contains("steps_200_model.safetensors") && err.contains("not a valid safetensors"), "{err}");
    let _ = Tensor::<B, 1>::zeros([1], &Default::default());
}
