//! Qwen3-VL trained with its activations recomputed per layer (HF's `gradient_checkpointing`,
//! switched by StarVLA's `framework.qwenvl.enable_gradient_checkpointing`; the method is
//! [`starvla_core::recompute`]'s).
//!
//! Kept from the forward pass without a graph: the input of every vision block and decoder
//! layer, the deepstack features, the image features and HF's hidden states, each `[tokens,
//! hidden]`, a few MB at batch 8. Then, top down: the head on the hidden states; each decoder
//! layer (its deepstack addition, and the final norm after the last); the embeddings with the
//! image features written in; each vision block (its deepstack merger, and the final merger
//! after the last); the patch embedding.

use burn::module::AutodiffModule;
use burn::tensor::{Tensor, backend::AutodiffBackend};
use starvla_core::recompute::{GradientSink, add_grads, backward_segment, leaf, trains_any};
use starvla_core::{BackboneOutput, BackboneRequest, Error, Result};

use super::text::{LayerInputs, add_deepstack};
use super::{ForwardInputs, QwenBackbone, named_positions};

type Inner<AB> = <AB as AutodiffBackend>::InnerBackend;

impl<AB: AutodiffBackend> QwenBackbone<AB> {
    /// One training pass with recomputed activations. `head` computes the head's losses on the
    /// backbone's output and returns them with the objective to minimise; every gradient of that
    /// objective (head and backbone parameters) reaches `sink`, one segment at a time. Returns
    /// what `head` returned (its losses, graphs spent).
    pub fn train_recomputed<T>(
        &self,
        request: &BackboneRequest<'_>,
        head: impl FnOnce(&BackboneOutput<AB>) -> Result<(T, Tensor<AB, 1>)>,
        sink: GradientSink<'_, AB>,
    ) -> Result<T> {
        starvla_core::example::validate_batch(request.examples)?;
        let batch = self.prepare_rendered(&self.user_turns(request)?)?;
        let named_positions = named_positions(&self.tokenizer, &batch, &request.named_tokens)?;
        let inputs = ForwardInputs::new(&self.config, &batch)?;
        let model = &self.model;
        let (lm, vm) = (&model.model.language_model, &model.model.visual);
        if lm.layers.is_empty() || (!inputs.pixels.is_empty() && vm.num_blocks() == 0) {
            return Err(Error::Unsupported("recomputed training needs at least one decoder layer and one vision block".into()));
        }
        let device = lm.embed_tokens.weight.device();
        let inner = model.valid();
        let (ilm, ivm) = (&inner.model.language_model, &inner.model.visual);
        let (b, l, h) = (inputs.batch, inputs.len, model.hidden_size());
        let grids = &inputs.grids;

        // The forward pass without a graph.
        // Vision: `vx[i]` is block i's input, `vx[n]` the last block's output.
        let mut vx: Vec<Tensor<Inner<AB>, 2>> = Vec::new();
        let mut features: Vec<Tensor<Inner<AB>, 2>> = Vec::new();
        let mut image_features = None;
        if let Some(pv) = inputs.pixels::<Inner<AB>>(&device) {
            let plan = ivm.plan(grids, &device);
            let mut x = ivm.stem(pv, &plan);
            for i in 0..ivm.num_blocks() {
                vx.push(x.clone());
                x = ivm.block(i, x, &plan);
                if let Some(level) = ivm.deepstack_level(i) {
                    features.push(ivm.deepstack(level, x.clone()));
                }
            }
            vx.push(x.clone());
            let embeds = ivm.merge(x, &plan);
            inputs.check_features(embeds.dims()[0])?;
            image_features = Some(embeds);
        }
        // Text: `xs[i]` is layer i's input (deepstack added), `xs[n]` the last layer's output.
        let n_layers = ilm.layers.len();
        let mask = inputs.mask::<Inner<AB>>(&device);
        let layer_inputs = LayerInputs::new(&ilm.rotary_emb, inputs.positions::<Inner<AB>>(&device), &mask, ilm.has_linear_layers());
        let gather = inputs.deepstack_gather::<Inner<AB>>(&device);
        let x0 = inner.embeddings(&inputs, image_features.clone());
        let mut xs = vec![x0.clone()];
        let mut hidden = vec![x0];
        for (i, layer) in ilm.layers.iter().enumerate() {
            let y = layer.forward(xs[i].clone(), &layer_inputs, None);
            if i + 1 < n_layers {
                hidden.push(y.clone());
            }
            xs.push(match features.get(i) {
                Some(f) => add_deepstack(y, &gather, f),
                None => y,
            });
        }
        hidden.push(ilm.norm.forward(xs[n_layers].clone()));
        drop(inner);

        // The head, on leaves holding HF's hidden states.
        let leaves: Vec<Tensor<AB, 3>> = hidden.iter().map(leaf::<AB, 3>).collect();
        drop(hidden);
        let out = BackboneOutput { hidden_states: leaves.clone(), attention_mask: Tensor::from_inner(mask), named_positions };
        let (value, objective) = head(&out)?;
        drop(out);
        // (The objective depends on the leaves, so it always has a graph.)
        let mut grads = objective.backward();
        let mut head_grads: Vec<Option<Tensor<Inner<AB>, 2>>> = leaves.iter().map(|t| t.grad_remove(&mut grads).map(|g| g.reshape([b * l, h]))).collect();
        sink(grads);
        drop(leaves);

        // What trains at or below each segment (frozen modules' parameters collect no gradient):
        // the chain ends where nothing below it does.
        let vision_trains = image_features.is_some() && trains_any::<AB, _>(vm);
        let embed_trains = vision_trains || trains_any::<AB, _>(&lm.embed_tokens);
        let mut needed = Vec::with_capacity(n_layers);
        let mut below = embed_trains;
        for (i, layer) in lm.layers.iter().enumerate() {
            below = below || trains_any::<AB, _>(layer) || (i + 1 == n_layers && trains_any::<AB, _>(&lm.norm));
            needed.push(below);
        }

        // Decoder layers, top down, on `[B * L, H]` rows.
        let flat = |t: Tensor<AB, 3>| t.reshape([b * l, h]);
        let rows = |t: &Tensor<AB, 2>| t.clone().reshape([b, l, h]);
        let layer_inputs = LayerInputs::new(&lm.rotary_emb, inputs.positions::<AB>(&device), &inputs.mask::<AB>(&device), lm.has_linear_layers());
        let gather = inputs.deepstack_gather::<AB>(&device);
        let mut feature_grads: Vec<Option<Tensor<Inner<AB>, 2>>> = vec![None; features.len()];
        let mut g_x = None;
        for i in (0..n_layers).rev() {
            if !needed[i] {
                return Ok(value);
            }
            let layer = &lm.layers[i];
            let last = i + 1 == n_layers;
            let feature = features.get(i);
            xs.truncate(i + 1); // layer i's output is spent: its gradient is `g_x`
            let mut ins = vec![xs[i].clone().reshape([b * l, h])];
            ins.extend(feature.cloned());
            let upstream = if last { vec![head_grads[n_layers].take()] } else { vec![g_x.take(), head_grads[i + 1].take()] };
            let got = backward_segment::<AB, 2>(
                &ins,
                |t| {
                    let y = layer.forward(rows(&t[0]), &layer_inputs, None);
                    let next = match t.get(1) {
                        Some(f) => add_deepstack(y.clone(), &gather, f),
                        None => y.clone(),
                    };
                    if last { vec![flat(lm.norm.forward(next))] } else { vec![flat(next), flat(y)] }
                },
                &upstream,
                sink,
            );
            g_x = got[0].clone();
            if feature.is_some() {
                feature_grads[i] = got[1].clone();
            }
        }

        // The embeddings with the image features written in.
        if !embed_trains {
            return Ok(value);
        }
        let g_x0 = add_grads::<AB, 2>(g_x, head_grads[0].take());
        // Without a trainable vision tower the image features enter as constants.
        let (image_in, constant) = match image_features {
            Some(f) if vision_trains => (vec![f], None),
            other => (Vec::new(), other.map(Tensor::<AB, 2>::from_inner)),
        };
        let got = backward_segment::<AB, 2>(&image_in, |t| vec![flat(model.embeddings(&inputs, t.first().cloned().or(constant)))], &[g_x0], sink);
        // (Empty when the vision tower does not train: nothing below is run.)
        let Some(mut g_image) = got.into_iter().next() else {
            return Ok(value);
        };

        // Vision blocks, top down, then the patch embedding.
        let plan = vm.plan(grids, &device);
        let n_blocks = vm.num_blocks();
        let mut level_feature = vec![None; n_blocks];
        let mut k = 0;
        for (i, slot) in level_feature.iter_mut().enumerate() {
            if let Some(level) = vm.deepstack_level(i) {
                *slot = Some((level, k));
                k += 1;
            }
        }
        let mut g_v = None;
        for i in (0..n_blocks).rev() {
            let last = i + 1 == n_blocks;
            let ds = level_feature[i];
            let mut upstream = Vec::new();
            if !last {
                upstream.push(g_v.take());
            }
            if let Some((_, k)) = ds {
                upstream.push(feature_grads.get_mut(k).and_then(Option::take));
            }
            if last {
                upstream.push(g_image.take());
            }
            let got = backward_segment::<AB, 2>(
                &vx[i..i + 1],
                |t| {
                    let x = vm.block(i, t[0].clone(), &plan);
                    let mut outs = Vec::new();
                    if !last {
                        outs.push(x.clone());
                    }
                    if let Some((level, _)) = ds {
                        outs.push(vm.deepstack(level, x.clone()));
                    }
                    if last {
                        outs.push(vm.merge(x, &plan));
                    }
                    outs
                },
                &upstream,
                sink,
            );
            g_v = got.into_iter().next().flatten();
        }
        if vm.stem_trains() {
            let pixels = inputs.pixels::<AB>(&device).expect("images were encoded");
            backward_segment::<AB, 2>(&[], |_| vec![vm.stem(pixels, &plan)], &[g_v], sink);
        }
        Ok(value)
    }
}
