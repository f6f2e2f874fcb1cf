//! The shared modules' GPU kernels ([`crate::gpu`]: RMSNorm, LayerNorm, tanh-GELU, SwiGLU's
//! `silu(gate) * up`) reached from generic code. On a CubeCL backend the kernel runs directly; on
//! `Autodiff<X, C>` over one it is one autodiff node whose forward is the kernel and whose
//! backward is the kernel's backward half, plus tensor ops for the parameters' gradients (a sum
//! over rows). burn's autodiff would otherwise keep and differentiate every link of the
//! tensor-op chains. Anywhere else (the CPU backend, burn's fusion, layouts the kernels do not
//! take) the caller gets its inputs back and runs the tensor ops, so the arithmetic is the
//! modules' own either way.
// Built without a GPU backend (feature `cuda` or `wgpu`), no node is ever made.
#![cfg_attr(not(any(feature = "cuda", feature = "wgpu")), allow(dead_code))]
// The nodes' signatures spell out `Autodiff<X, C>` tensor types in full.
#![allow(clippy::type_complexity)]

use std::any::Any;

use burn::backend::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::tensor::backend::{Backend, BackendTypes};
use burn::tensor::{DType, Tensor, TensorPrimitive};

use crate::gpu;

/// `x` as type `T` when it is one (a type test, no conversion); `x` back otherwise.
pub(crate) fn cast<A: 'static, T: 'static>(x: A) -> Result<T, A> {
    let boxed: Box<dyn Any> = Box::new(x);
    match boxed.downcast::<T>() {
        Ok(t) => Ok(*t),
        Err(b) => Err(*b.downcast::<A>().expect("the value just boxed")),
    }
}

/// An operation with a kernel on backend `B` itself and a node on `Autodiff<X, C>`.
trait FusedOp {
    type Args<B: Backend>: 'static;
    type Out<B: Backend>: 'static;
    /// On `B` itself (no autodiff): the kernel, or the arguments back.
    fn direct<B: Backend>(args: Self::Args<B>) -> Result<Self::Out<B>, Self::Args<B>>;
    /// On `Autodiff<X, C>`: the node, or the arguments back.
    fn node<X: Backend, C: CheckpointStrategy>(args: Self::Args<Autodiff<X, C>>) -> Result<Self::Out<Autodiff<X, C>>, Self::Args<Autodiff<X, C>>>;
}

/// [`FusedOp::direct`] on `B`, or [`FusedOp::node`] when `B` is `Autodiff<X, C>` for a CubeCL
/// backend `X` of this build and the checkpointing strategies burn has.
fn dispatch<Op: FusedOp, B: Backend>(args: Op::Args<B>) -> Result<Op::Out<B>, Op::Args<B>> {
    let args = match Op::direct::<B>(args) {
        Ok(out) => return Ok(out),
        Err(args) => args,
    };
    #[allow(unused_macros)]
    macro_rules! try_backend {
        ($x:ty, $c:ty) => {
            if std::any::TypeId::of::<B>() == std::any::TypeId::of::<Autodiff<$x, $c>>() {
                let a = cast::<_, Op::Args<Autodiff<$x, $c>>>(args).ok().expect("same type");
                return match Op::node::<$x, $c>(a) {
                    Ok(out) => Ok(cast(out).ok().expect("same type")),
                    Err(a) => Err(cast(a).ok().expect("same type")),
                };
            }
        };
    }
    #[allow(unused_macros)]
    macro_rules! try_strategies {
        ($x:ty) => {
            try_backend!($x, burn::backend::autodiff::checkpoint::strategy::NoCheckpointing);
            try_backend!($x, burn::backend::autodiff::checkpoint::strategy::BalancedCheckpointing);
        };
    }
    #[cfg(feature = "cuda")]
    try_strategies!(burn::backend::Cuda);
    #[cfg(feature = "wgpu")]
    try_strategies!(burn::backend::Wgpu);
    Err(args)
}

fn wrap<B: Backend, const D: usize>(p: B::FloatTensorPrimitive) -> Tensor<B, D> {
    Tensor::from_primitive(TensorPrimitive::Float(p))
}

fn unwrap<B: Backend, const D: usize>(t: Tensor<B, D>) -> B::FloatTensorPrimitive {
    t.into_primitive().tensor()
}

type Prim<B> = <B as BackendTypes>::FloatTensorPrimitive;

/// `grad` in `dtype` (autodiff hands a node its output's dtype; this only guards the kernels).
fn in_dtype<B: Backend, const D: usize>(grad: Tensor<B, D>, dtype: DType) -> Tensor<B, D> {
    if grad.dtype() == dtype { grad } else { grad.cast(dtype) }
}

/// `t` in f32.
fn f32_of<B: Backend, const D: usize>(t: Tensor<B, D>) -> Tensor<B, D> {
    if t.dtype() == DType::F32 { t } else { t.cast(DType::F32) }
}

// ---------------------------------------------------------------- RMSNorm

/// `weight * (x / rms(x))` over the last axis of `x` `[rows, width]` with one kernel (see the
/// module docs); the inputs back where there is none.
pub fn rms_norm<B: Backend>(x: Tensor<B, 2>, weight: Tensor<B, 1>, eps: f64) -> Result<Tensor<B, 2>, (Tensor<B, 2>, Tensor<B, 1>)> {
    dispatch::<RmsNormOp, B>((x, weight, eps)).map_err(|(x, w, _)| (x, w))
}

struct RmsNormOp;

impl FusedOp for RmsNormOp {
    type Args<B: Backend> = (Tensor<B, 2>, Tensor<B, 1>, f64);
    type Out<B: Backend> = Tensor<B, 2>;

    fn direct<B: Backend>((x, w, eps): Self::Args<B>) -> Result<Tensor<B, 2>, Self::Args<B>> {
        match gpu::rms_norm(&x, &w, eps) {
            Some((y, _)) => Ok(y),
            None => Err((x, w, eps)),
        }
    }

    fn node<X: Backend, C: CheckpointStrategy>((x, w, eps): Self::Args<Autodiff<X, C>>) -> Result<Tensor<Autodiff<X, C>, 2>, Self::Args<Autodiff<X, C>>> {
        let (xa, wa) = (unwrap(x), unwrap(w));
        let (xi, wi): (Tensor<X, 2>, Tensor<X, 1>) = (wrap(xa.primitive.clone()), wrap(wa.primitive.clone()));
        let Some((y, rstd)) = gpu::rms_norm(&xi, &wi, eps) else {
            return Err((wrap(xa), wrap(wa), eps));
        };
        Ok(wrap(match RmsNormBackward.prepare::<C>([xa.node.clone(), wa.node.clone()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((unwrap(xi), unwrap(wi), unwrap(rstd)), unwrap(y)),
            OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
        }))
    }
}

#[derive(Debug)]
struct RmsNormBackward;

impl<B: Backend> Backward<B, 2> for RmsNormBackward {
    /// `x`, `weight`, `1 / rms` per row.
    type State = (Prim<B>, Prim<B>, Prim<B>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let (x, w, rstd): (Tensor<B, 2>, Tensor<B, 1>, Tensor<B, 1>) = (wrap(ops.state.0), wrap(ops.state.1), wrap(ops.state.2));
        let dtype = x.dtype();
        let dy = in_dtype(wrap::<B, 2>(grads.consume::<B>(&ops.node)), dtype);
        let [rows, width] = x.dims();
        let r = rstd.clone().reshape([rows, 1]);
        if let Some(node) = node_w {
            // `y = w * round(x r)`: dw sums dy times the rounded normalised input over rows.
            let dw = match gpu::norm_affine_grads(&x, None, &rstd, &dy) {
                Some((dw, _)) => dw,
                None => {
                    let normed = f32_of((f32_of(x.clone()) * r.clone()).cast(dtype));
                    (f32_of(dy.clone()) * normed).sum_dim(0).reshape([width])
                }
            };
            grads.register::<B>(node.id, unwrap(dw.cast(w.dtype())));
        }
        if let Some(node) = node_x {
            let dx = gpu::rms_norm_backward(&x, &w, &rstd, &dy).unwrap_or_else(|| {
                let n = f32_of(x.clone()) * r.clone();
                let g = f32_of(dy.clone()) * f32_of(w.clone()).reshape([1, width]);
                let mean_gn = (g.clone() * n.clone()).mean_dim(1);
                ((g - n * mean_gn) * r).cast(dtype)
            });
            grads.register::<B>(node.id, unwrap(dx));
        }
    }
}

// ---------------------------------------------------------------- LayerNorm

/// LayerNorm over the last axis of `x` `[rows, width]`, with both `weight` and `bias` or neither
/// (the layouts of the models here), in one kernel; the inputs back where there is none.
pub fn layer_norm<B: Backend>(
    x: Tensor<B, 2>,
    affine: Option<(Tensor<B, 1>, Tensor<B, 1>)>,
    eps: f64,
) -> Result<Tensor<B, 2>, (Tensor<B, 2>, Option<(Tensor<B, 1>, Tensor<B, 1>)>)> {
    dispatch::<LayerNormOp, B>((x, affine, eps)).map_err(|(x, a, _)| (x, a))
}

struct LayerNormOp;

impl FusedOp for LayerNormOp {
    type Args<B: Backend> = (Tensor<B, 2>, Option<(Tensor<B, 1>, Tensor<B, 1>)>, f64);
    type Out<B: Backend> = Tensor<B, 2>;

    fn direct<B: Backend>((x, affine, eps): Self::Args<B>) -> Result<Tensor<B, 2>, Self::Args<B>> {
        let (w, b) = (affine.as_ref().map(|a| &a.0), affine.as_ref().map(|a| &a.1));
        match gpu::layer_norm(&x, w, b, eps) {
            Some((y, _, _)) => Ok(y),
            None => Err((x, affine, eps)),
        }
    }

    fn node<X: Backend, C: CheckpointStrategy>((x, affine, eps): Self::Args<Autodiff<X, C>>) -> Result<Tensor<Autodiff<X, C>, 2>, Self::Args<Autodiff<X, C>>> {
        let xa = unwrap(x);
        let xi: Tensor<X, 2> = wrap(xa.primitive.clone());
        let Some((w, b)) = affine else {
            let Some((y, mean, rstd)) = gpu::layer_norm(&xi, None, None, eps) else {
                return Err((wrap(xa), None, eps));
            };
            return Ok(wrap(match LayerNormBackward.prepare::<C>([xa.node.clone()]).compute_bound().stateful() {
                OpsKind::Tracked(prep) => prep.finish((unwrap(xi), None, unwrap(mean), unwrap(rstd)), unwrap(y)),
                OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
            }));
        };
        let (wa, ba) = (unwrap(w), unwrap(b));
        let (wi, bi): (Tensor<X, 1>, Tensor<X, 1>) = (wrap(wa.primitive.clone()), wrap(ba.primitive.clone()));
        let Some((y, mean, rstd)) = gpu::layer_norm(&xi, Some(&wi), Some(&bi), eps) else {
            return Err((wrap(xa), Some((wrap(wa), wrap(ba))), eps));
        };
        Ok(wrap(match LayerNormBackward.prepare::<C>([xa.node.clone(), wa.node.clone(), ba.node.clone()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((unwrap(xi), Some(unwrap(wi)), unwrap(mean), unwrap(rstd)), unwrap(y)),
            OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
        }))
    }
}

#[derive(Debug)]
struct LayerNormBackward;

/// `x`, `weight` (when affine), mean and `1 / std` per row.
type LayerNormState<B> = (Prim<B>, Option<Prim<B>>, Prim<B>, Prim<B>);

impl LayerNormBackward {
    /// The gradients of `x` and, when affine, of the weight and bias.
    fn grads<B: Backend>(
        state: LayerNormState<B>,
        dy: Tensor<B, 2>,
        want_x: bool,
        want_affine: bool,
    ) -> (Option<Tensor<B, 2>>, Option<(Tensor<B, 1>, Tensor<B, 1>)>) {
        let (x, w, mean, rstd): (Tensor<B, 2>, Option<Tensor<B, 1>>, Tensor<B, 1>, Tensor<B, 1>) =
            (wrap(state.0), state.1.map(wrap), wrap(state.2), wrap(state.3));
        let dtype = x.dtype();
        let dy = in_dtype(dy, dtype);
        let [rows, width] = x.dims();
        let (m, r) = (mean.clone().reshape([rows, 1]), rstd.clone().reshape([rows, 1]));
        let xhat = || (f32_of(x.clone()) - m.clone()) * r.clone();
        let affine_grads = match (&w, want_affine) {
            (Some(w), true) => {
                let (dw, db) = match gpu::norm_affine_grads(&x, Some(&mean), &rstd, &dy) {
                    Some((dw, Some(db))) => (dw, db),
                    _ => {
                        let dyf = f32_of(dy.clone());
                        ((dyf.clone() * xhat()).sum_dim(0).reshape([width]), dyf.sum_dim(0).reshape([width]))
                    }
                };
                Some((dw.cast(w.dtype()), db.cast(w.dtype())))
            }
            _ => None,
        };
        let dx = want_x.then(|| {
            gpu::layer_norm_backward(&x, w.as_ref(), &mean, &rstd, &dy).unwrap_or_else(|| {
                let g = match &w {
                    Some(w) => f32_of(dy.clone()) * f32_of(w.clone()).reshape([1, width]),
                    None => f32_of(dy.clone()),
                };
                let h = xhat();
                let mean_g = g.clone().mean_dim(1);
                let mean_gh = (g.clone() * h.clone()).mean_dim(1);
                ((g - mean_g - h * mean_gh) * r.clone()).cast(dtype)
            })
        });
        (dx, affine_grads)
    }
}

impl<B: Backend> Backward<B, 1> for LayerNormBackward {
    type State = LayerNormState<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let dy = wrap::<B, 2>(grads.consume::<B>(&ops.node));
        if let (Some(node), (Some(dx), _)) = (node_x.as_ref(), Self::grads(ops.state, dy, true, false)) {
            grads.register::<B>(node.id, unwrap(dx));
        }
    }
}

impl<B: Backend> Backward<B, 3> for LayerNormBackward {
    type State = LayerNormState<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = wrap::<B, 2>(grads.consume::<B>(&ops.node));
        let (dx, affine) = Self::grads(ops.state, dy, node_x.is_some(), node_w.is_some() || node_b.is_some());
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<B>(node.id, unwrap(dx));
        }
        if let Some((dw, db)) = affine {
            if let Some(node) = node_w {
                grads.register::<B>(node.id, unwrap(dw));
            }
            if let Some(node) = node_b {
                grads.register::<B>(node.id, unwrap(db));
            }
        }
    }
}

// ---------------------------------------------------------------- tanh-GELU

/// `gelu(x, approximate="tanh")` in one kernel; `x` back where there is none.
pub fn gelu_tanh<B: Backend, const D: usize>(x: Tensor<B, D>) -> Result<Tensor<B, D>, Tensor<B, D>> {
    dispatch::<GeluOp<D>, B>(x)
}

struct GeluOp<const D: usize>;

impl<const D: usize> FusedOp for GeluOp<D> {
    type Args<B: Backend> = Tensor<B, D>;
    type Out<B: Backend> = Tensor<B, D>;

    fn direct<B: Backend>(x: Tensor<B, D>) -> Result<Tensor<B, D>, Tensor<B, D>> {
        gpu::gelu_tanh(&x).ok_or(x)
    }

    fn node<X: Backend, C: CheckpointStrategy>(x: Tensor<Autodiff<X, C>, D>) -> Result<Tensor<Autodiff<X, C>, D>, Tensor<Autodiff<X, C>, D>> {
        let xa = unwrap(x);
        let xi: Tensor<X, D> = wrap(xa.primitive.clone());
        let Some(y) = gpu::gelu_tanh(&xi) else { return Err(wrap(xa)) };
        Ok(wrap(match GeluBackward::<D>.prepare::<C>([xa.node.clone()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(unwrap(xi), unwrap(y)),
            OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
        }))
    }
}

#[derive(Debug)]
struct GeluBackward<const D: usize>;

impl<B: Backend, const D: usize> Backward<B, 1> for GeluBackward<D> {
    type State = Prim<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let x: Tensor<B, D> = wrap(ops.state);
        let dy = in_dtype(wrap::<B, D>(grads.consume::<B>(&ops.node)), x.dtype());
        let Some(node) = node_x else { return };
        let dx = gpu::gelu_tanh_backward(&x, &dy).unwrap_or_else(|| {
            const BETA: f64 = 0.797_884_560_802_865_4;
            const KAPPA: f64 = 0.044715;
            let xf = f32_of(x.clone());
            let x2 = xf.clone().powi_scalar(2);
            let t = ((x2.clone() * KAPPA + 1.0) * xf.clone() * BETA).tanh();
            let d = (t.clone() + 1.0) * 0.5 + xf * 0.5 * (t.powi_scalar(2).neg() + 1.0) * BETA * (x2 * (3.0 * KAPPA) + 1.0);
            (f32_of(dy) * d).cast(x.dtype())
        });
        grads.register::<B>(node.id, unwrap(dx));
    }
}

// ---------------------------------------------------------------- SwiGLU's product

/// `silu(gate) * up` in one kernel; the inputs back where there is none.
pub fn silu_mul<B: Backend, const D: usize>(gate: Tensor<B, D>, up: Tensor<B, D>) -> Result<Tensor<B, D>, (Tensor<B, D>, Tensor<B, D>)> {
    dispatch::<SiluMulOp<D>, B>((gate, up))
}

struct SiluMulOp<const D: usize>;

impl<const D: usize> FusedOp for SiluMulOp<D> {
    type Args<B: Backend> = (Tensor<B, D>, Tensor<B, D>);
    type Out<B: Backend> = Tensor<B, D>;

    fn direct<B: Backend>((gate, up): Self::Args<B>) -> Result<Tensor<B, D>, Self::Args<B>> {
        gpu::silu_mul(&gate, &up).ok_or((gate, up))
    }

    fn node<X: Backend, C: CheckpointStrategy>((gate, up): Self::Args<Autodiff<X, C>>) -> Result<Tensor<Autodiff<X, C>, D>, Self::Args<Autodiff<X, C>>> {
        let (ga, ua) = (unwrap(gate), unwrap(up));
        let (gi, ui): (Tensor<X, D>, Tensor<X, D>) = (wrap(ga.primitive.clone()), wrap(ua.primitive.clone()));
        let Some(y) = gpu::silu_mul(&gi, &ui) else { return Err((wrap(ga), wrap(ua))) };
        Ok(wrap(match SiluMulBackward::<D>.prepare::<C>([ga.node.clone(), ua.node.clone()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((unwrap(gi), unwrap(ui)), unwrap(y)),
            OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
        }))
    }
}

#[derive(Debug)]
struct SiluMulBackward<const D: usize>;

impl<B: Backend, const D: usize> Backward<B, 2> for SiluMulBackward<D> {
    /// `gate`, `up`.
    type State = (Prim<B>, Prim<B>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_g, node_u] = ops.parents;
        let (gate, up): (Tensor<B, D>, Tensor<B, D>) = (wrap(ops.state.0), wrap(ops.state.1));
        let dtype = gate.dtype();
        let dy = in_dtype(wrap::<B, D>(grads.consume::<B>(&ops.node)), dtype);
        let (dg, du) = gpu::silu_mul_backward(&gate, &up, &dy).unwrap_or_else(|| {
            let g = f32_of(gate.clone());
            let sig = burn::tensor::activation::sigmoid(g.clone());
            let s = f32_of((g.clone() * sig.clone()).cast(dtype));
            let dyf = f32_of(dy.clone());
            let du = (dyf.clone() * s).cast(dtype);
            let dg = (dyf * f32_of(up.clone()) * sig.clone() * ((sig.neg() + 1.0) * g + 1.0)).cast(dtype);
            (dg, du)
        });
        if let Some(node) = node_g {
            grads.register::<B>(node.id, unwrap(dg));
        }
        if let Some(node) = node_u {
            grads.register::<B>(node.id, unwrap(du));
        }
    }
}

// ---------------------------------------------------------------- rotary embeddings

/// HF's rotate-half rotation of `x` `[B, H, L, D]` by f32 `cos`, `sin` `[B or 1, L, D]` in one
/// kernel, computed in f32 and rounded once to `x`'s dtype; `x` back where there is none.
/// `cos`/`sin` carry no gradient (they come from positions).
pub fn rotary<B: Backend>(x: Tensor<B, 4>, cos: &Tensor<B, 3>, sin: &Tensor<B, 3>) -> Result<Tensor<B, 4>, Tensor<B, 4>> {
    dispatch::<RotaryOp, B>((x, cos.clone(), sin.clone())).map_err(|(x, _, _)| x)
}

struct RotaryOp;

impl FusedOp for RotaryOp {
    type Args<B: Backend> = (Tensor<B, 4>, Tensor<B, 3>, Tensor<B, 3>);
    type Out<B: Backend> = Tensor<B, 4>;

    fn direct<B: Backend>((x, cos, sin): Self::Args<B>) -> Result<Tensor<B, 4>, Self::Args<B>> {
        gpu::rotate(&x, &cos, &sin, false).ok_or((x, cos, sin))
    }

    fn node<X: Backend, C: CheckpointStrategy>((x, cos, sin): Self::Args<Autodiff<X, C>>) -> Result<Tensor<Autodiff<X, C>, 4>, Self::Args<Autodiff<X, C>>> {
        let xa = unwrap(x);
        let xi: Tensor<X, 4> = wrap(xa.primitive.clone());
        let (ci, si) = (cos.clone().inner(), sin.clone().inner());
        let Some(y) = gpu::rotate(&xi, &ci, &si, false) else { return Err((wrap(xa), cos, sin)) };
        Ok(wrap(match RotaryBackward.prepare::<C>([xa.node.clone()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((unwrap(ci), unwrap(si)), unwrap(y)),
            OpsKind::UnTracked(prep) => prep.finish(unwrap(y)),
        }))
    }
}

#[derive(Debug)]
struct RotaryBackward;

impl<B: Backend> Backward<B, 1> for RotaryBackward {
    /// `cos`, `sin`.
    type State = (Prim<B>, Prim<B>);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let (cos, sin): (Tensor<B, 3>, Tensor<B, 3>) = (wrap(ops.state.0), wrap(ops.state.1));
        let dy = wrap::<B, 4>(grads.consume::<B>(&ops.node));
        let Some(node) = node_x else { return };
        let dx = gpu::rotate(&dy, &cos, &sin, true).unwrap_or_else(|| {
            // The transpose of `x cos + rotate_half(x) sin`: `dy cos + rotate_half^T(dy sin)`,
            // where rotate_half^T([a, b]) = [b, -a].
            let dtype = dy.dtype();
            let (c, s) = (cos.unsqueeze_dim::<4>(1), sin.unsqueeze_dim::<4>(1));
            let dys = f32_of(dy.clone()) * s;
            let d = dys.dims()[3];
            let (a, b) = (dys.clone().narrow(3, 0, d / 2), dys.narrow(3, d / 2, d - d / 2));
            (f32_of(dy) * c + Tensor::cat(vec![b, a.neg()], 3)).cast(dtype)
        });
        grads.register::<B>(node.id, unwrap(dx));
    }
}
