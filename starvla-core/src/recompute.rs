//! Activation recomputation per layer (HF's `gradient_checkpointing`, what StarVLA's
//! `framework.qwenvl.enable_gradient_checkpointing` turns on): a training step first runs the
//! model without a graph, keeping only the states between layers; the head is then trained on
//! those states, and each layer, from the top down, is run again under autodiff from its saved
//! input and back-propagated alone, seeded with the gradient the layer above returned. Peak
//! activation memory is one layer's instead of every layer's, for one more forward pass.
//!
//! burn's autodiff cannot run a backward inside another (each graph's lock is held through its
//! backward, and the clean-up after one locks every graph), so the step is a chain of separate
//! backward passes, one per segment, rather than a custom node that recomputes in its backward.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::backend::{AutodiffBackend, Backend};
use burn::tensor::{DType, Tensor};

use crate::error::Result;
use crate::example::Example;
use crate::framework::Losses;

/// The objective a training step minimises, from a framework's named losses.
pub type Objective<'a, AB> = &'a dyn Fn(&Losses<AB>) -> Result<Tensor<AB, 1>>;

/// Receives the gradients of each segment's backward pass as it completes.
pub type GradientSink<'a, AB> = &'a mut dyn FnMut(<AB as AutodiffBackend>::Gradients);

/// A training forward and backward in one call, for frameworks that recompute activations.
pub trait RecomputedTraining<AB: AutodiffBackend> {
    /// `None` when this framework trains by [`crate::Framework::forward`] and one backward pass
    /// (recomputation off, or not built for its backbone); otherwise its losses (their graphs
    /// spent) and the gradients of `objective(losses)` with respect to its parameters.
    fn recomputed_step(&self, examples: &[Example], objective: Objective<'_, AB>) -> Option<Result<(Losses<AB>, GradientsParams)>>;
}

/// `t` as a fresh leaf that collects its own gradient.
pub fn leaf<AB: AutodiffBackend, const D: usize>(t: &Tensor<AB::InnerBackend, D>) -> Tensor<AB, D> {
    Tensor::from_inner(t.clone()).require_grad()
}

/// Runs one segment again under autodiff and back-propagates through it alone.
///
/// `f` maps leaves made from `inputs` to outputs; `upstream[k]` is the gradient arriving at
/// output `k` (`None`: nothing above reads it). The backward pass of `sum_k <output_k,
/// upstream_k>` hands the segment's parameter gradients to `sink` and returns the gradient of
/// each input (`None` where none flows). A segment that nothing above reads is not run. The
/// outputs must depend on a leaf or a trainable parameter (a segment without inputs whose
/// parameters are all frozen has nothing to back-propagate: do not call it).
pub fn backward_segment<AB: AutodiffBackend, const D: usize>(
    inputs: &[Tensor<AB::InnerBackend, D>],
    f: impl FnOnce(&[Tensor<AB, D>]) -> Vec<Tensor<AB, D>>,
    upstream: &[Option<Tensor<AB::InnerBackend, D>>],
    sink: GradientSink<'_, AB>,
) -> Vec<Option<Tensor<AB::InnerBackend, D>>> {
    if upstream.iter().all(Option::is_none) {
        return vec![None; inputs.len()];
    }
    let leaves: Vec<Tensor<AB, D>> = inputs.iter().map(leaf::<AB, D>).collect();
    let outputs = f(&leaves);
    assert_eq!(outputs.len(), upstream.len(), "a segment's outputs and upstream gradients pair one to one");
    // f32 terms: the value is never read, and its gradient with respect to each output is the
    // upstream gradient exactly, in the output's dtype.
    let seed = outputs
        .into_iter()
        .zip(upstream)
        .filter_map(|(o, g)| g.as_ref().map(|g| (o.clone() * Tensor::from_inner(g.clone().cast(o.dtype()))).sum().cast(DType::F32)))
        .reduce(|a, b| a + b);
    let Some(seed) = seed else {
        return vec![None; inputs.len()];
    };
    let mut grads = seed.backward();
    let out = leaves.iter().map(|l| l.grad_remove(&mut grads)).collect();
    sink(grads);
    out
}

/// Whether any float parameter of `m` collects a gradient (frozen modules' parameters do not:
/// the trainer stops them), so a segment chain can end where nothing below it trains.
pub fn trains_any<B: Backend, M: Module<B>>(m: &M) -> bool {
    struct Any(bool);
    impl<B: Backend> ModuleVisitor<B> for Any {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            self.0 |= param.val().is_require_grad();
        }
    }
    let mut v = Any(false);
    m.visit(&mut v);
    v.0
}

/// `a + b` where either may be absent.
pub fn add_grads<AB: AutodiffBackend, const D: usize>(
    a: Option<Tensor<AB::InnerBackend, D>>,
    b: Option<Tensor<AB::InnerBackend, D>>,
) -> Option<Tensor<AB::InnerBackend, D>> {
    match (a, b) {
        (Some(a), Some(b)) => {
            let dtype = a.dtype();
            Some(a + b.cast(dtype))
        }
        (a, b) => a.or(b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::module::AutodiffModule;
    use burn::nn::{Linear, LinearConfig};

    type AB = Autodiff<NdArray<f32>>;

    #[derive(Module, Debug)]
    struct Chain<B: burn::tensor::backend::Backend> {
        layers: Vec<Linear<B>>,
    }

    /// Three tanh-linear layers trained through a chain of segments give the gradients of one
    /// backward pass through all of them.
    #[test]
    fn a_chain_of_segments_gives_the_gradients_of_one_backward_pass() {
        let dev = Default::default();
        let net = Chain::<AB> { layers: (0..3).map(|_| LinearConfig::new(4, 4).init(&dev)).collect() };
        let x = Tensor::<AB, 2>::random([5, 4], burn::tensor::Distribution::Normal(0.0, 1.0), &dev);
        let loss = |y: Tensor<AB, 2>| y.powi_scalar(2).sum();
        let mut y = x.clone();
        for l in &net.layers {
            y = l.forward(y).tanh();
        }
        let whole = GradientsParams::from_grads(loss(y).backward(), &net);

        let inner = net.valid();
        let mut xs = vec![x.inner()];
        for l in &inner.layers {
            let next = l.forward(xs.last().unwrap().clone()).tanh();
            xs.push(next);
        }
        let top = leaf::<AB, 2>(xs.last().unwrap());
        let mut g = top.grad(&loss(top.clone()).backward());
        let mut parts = Vec::new();
        for (i, l) in net.layers.iter().enumerate().rev() {
            let got = backward_segment::<AB, 2>(&xs[i..i + 1], |x| vec![l.forward(x[0].clone()).tanh()], &[g.take()], &mut |gr| {
                parts.push(GradientsParams::from_grads(gr, &net))
            });
            g = got.into_iter().next().unwrap();
        }
        assert!(g.is_some(), "the input's gradient comes out of the last segment");
        for (i, l) in net.layers.iter().enumerate() {
            let id = l.weight.id;
            let expected = whole.get::<NdArray<f32>, 2>(id).unwrap();
            let got = parts.iter().find_map(|p| p.get::<NdArray<f32>, 2>(id)).unwrap();
            got.into_data().assert_approx_eq::<f32>(&expected.into_data(), burn::tensor::Tolerance::absolute(1e-6));
            assert!(parts.iter().filter(|p| p.get::<NdArray<f32>, 2>(id).is_some()).count() == 1, "layer {i} appears in one segment");
        }
    }

    #[test]
    fn frozen_parameters_do_not_train() {
        let dev = Default::default();
        let l: Linear<AB> = LinearConfig::new(2, 2).init(&dev);
        assert!(trains_any::<AB, _>(&l));
        assert!(!trains_any::<AB, _>(&l.no_grad()));
    }

    #[test]
    fn a_segment_nothing_reads_is_not_run() {
        let x = Tensor::<NdArray<f32>, 2>::ones([2, 2], &Default::default());
        let mut calls = 0;
        let got = backward_segment::<AB, 2>(
            &[x],
            |x| {
                calls += 1;
                vec![x[0].clone()]
            },
            &[None],
            &mut |_| {},
        );
        assert!(got[0].is_none());
        assert_eq!(calls, 0);
    }
}
