//! The trainer's optimizer against torch.optim.AdamW + clip_grad_norm_ on the same gradients
//! (`fixtures/optim/adamw.py`).

use burn::backend::{Autodiff, NdArray};
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use starvla_core::config::TrainConfig;
use starvla_core::tensor_io::{HostTensor, LoadOptions, TensorSource, collect_params, load_module};
use starvla_train::optim::{GroupedAdamW, ParamGroups};

type AB = Autodiff<NdArray<f32>>;

#[derive(Module, Debug)]
struct Net<B: burn::tensor::backend::Backend> {
    lin: Linear<B>,
}

fn t<const D: usize>(src: &TensorSource, name: &str) -> Tensor<AB, D> {
    Tensor::from_data(src.get(name).unwrap().data.clone(), &Default::default())
}

#[test]
fn grouped_adamw_with_global_clipping_matches_torch() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/optim/adamw.safetensors");
    let src = TensorSource::from_file(std::path::Path::new(path)).unwrap();
    let dev = Default::default();
    let init = TensorSource::from_map(
        [("lin.weight", "w0"), ("lin.bias", "b0")]
            .into_iter()
            .map(|(k, f)| (k.to_string(), src.get(f).unwrap().clone()))
            .collect::<std::collections::BTreeMap<String, HostTensor>>(),
        "init",
    );
    let (mut net, _) = load_module(Net::<AB> { lin: LinearConfig::new(4, 3).init(&dev) }, &init, &LoadOptions::default()).unwrap();
    let cfg = TrainConfig::from_yaml_str(
        "framework: {name: VitOFT}\ntrainer: {learning_rate: {base: 0.1}, gradient_clipping: 1.0, \
         optimizer: {betas: [0.9, 0.95], eps: 1.0e-8, weight_decay: 0.1}}\n",
        "t.yaml",
    )
    .unwrap();
    let groups = ParamGroups::new::<AB, _>(&net, &cfg.trainer).unwrap();
    let mut opt = GroupedAdamW::<AB>::new(groups, &cfg.trainer).unwrap();
    for (k, factor) in [1.0, 0.5, 0.25].into_iter().enumerate() {
        // loss = sum(W_torch * GW) + sum(b * GB) has exactly the fixture's gradients.
        let gw: Tensor<AB, 2> = t(&src, &format!("gw{k}"));
        let gb: Tensor<AB, 1> = t(&src, &format!("gb{k}"));
        let loss = (net.lin.weight.val().transpose() * gw).sum() + (net.lin.bias.as_ref().unwrap().val() * gb).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        let (n, stats) = opt.step(net, grads, factor).unwrap();
        net = n;
        let torch_norm = src.get(&format!("norm{k}")).unwrap().data.to_vec::<f32>().unwrap()[0] as f64;
        let (norm, _) = stats.read();
        assert!((norm - torch_norm).abs() < 1e-4 * torch_norm.max(1.0), "step {k}: norm {norm} vs {torch_norm}");
    }
    let ours = collect_params::<NdArray<f32>, _>(&burn::module::AutodiffModule::valid(&net), None);
    for (ours_name, theirs) in [("lin.weight", "w3"), ("lin.bias", "b3")] {
        let a = ours[ours_name].data.to_vec::<f32>().unwrap();
        let b = src.get(theirs).unwrap().data.to_vec::<f32>().unwrap();
        let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(err < 1e-6, "{ours_name}: max error {err}");
    }
}
