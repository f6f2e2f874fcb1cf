"""PyTorch reference for `starvla-bench`: the same Qwen VLA workloads on transformers' Qwen3-VL.

Reads the JSON lines `starvla-bench` wrote (`--ours`): the Qwen3-VL config, and per framework the
exact token ids, attention masks, image grids, placeholder positions and head sizes it trained on.
Builds `Qwen3VLForConditionalGeneration` (random init, sdpa) with a PyTorch head of the same sizes
(StarVLA's GR00T / layer-wise PI flow-matching DiT or the OFT MLPResNet, written out below as
StarVLA/diffusers define them), and measures what starvla-bench measures:

- training: bf16 autocast, f32 master weights, fused AdamW with StarVLA's parameter groups,
  `clip_grad_norm_(1.0)`, median seconds per step (synchronised), samples/s, peak GPU memory
  (`nvidia-smi`, sampled every 50 ms like ours, plus torch's allocated/reserved);
- `predict_action` latency: bf16 weights, eager, VLM once + the head's Euler steps;
- the GEMM table's shapes with `torch.matmul` in bf16.

    python benches/torch_vla_bench.py --ours ours.jsonl [--out torch.jsonl] [--steps 10] [--warmup 3]

Prints one JSON line per measurement (the same keys as ours).
"""

import argparse
import json
import math
import subprocess
import threading
import time

import torch
import torch.nn.functional as F
from torch import nn


# ---------------------------------------------------------------- GPU memory, as ours samples it

class MemorySampler:
    def __init__(self):
        self.peak = 0
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    @staticmethod
    def used():
        try:
            out = subprocess.run(["nvidia-smi", "--query-gpu=memory.used", "--format=csv,noheader,nounits", "--id=0"],
                                 capture_output=True, text=True, timeout=5).stdout.strip()
            return int(out)
        except Exception:
            return 0

    def run(self):
        while not self.stop:
            self.peak = max(self.peak, self.used())
            time.sleep(0.05)

    def reset(self):
        self.peak = self.used()


# ---------------------------------------------------------------- heads (StarVLA's, sizes from ours)

class OFTHead(nn.Module):
    """OpenVLA-OFT's MLPResNet as StarVLA's QwenOFT uses it (our `heads/oft.rs`)."""

    def __init__(self, input_dim, hidden_dim, action_dim, num_blocks):
        super().__init__()
        self.layer_norm1 = nn.LayerNorm(input_dim)
        self.fc1 = nn.Linear(input_dim, hidden_dim)
        self.blocks = nn.ModuleList(nn.ModuleDict({"norm": nn.LayerNorm(hidden_dim), "fc": nn.Linear(hidden_dim, hidden_dim)})
                                    for _ in range(num_blocks))
        self.layer_norm2 = nn.LayerNorm(hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, action_dim)

    def forward(self, x):
        x = F.relu(self.fc1(self.layer_norm1(x)))
        for b in self.blocks:
            x = x + F.relu(b["fc"](b["norm"](x)))
        return self.fc2(self.layer_norm2(x))


class Attention(nn.Module):
    """diffusers' `Attention` with `AttnProcessor2_0` (sdpa), as GR00T's DiT builds it."""

    def __init__(self, dim, heads, head_dim, cross_dim=None, bias=True):
        super().__init__()
        inner = heads * head_dim
        self.heads = heads
        self.to_q = nn.Linear(dim, inner, bias=bias)
        self.to_k = nn.Linear(cross_dim or dim, inner, bias=bias)
        self.to_v = nn.Linear(cross_dim or dim, inner, bias=bias)
        self.to_out = nn.ModuleList([nn.Linear(inner, dim, bias=True), nn.Dropout(0.0)])

    def forward(self, x, enc=None, mask=None):
        b, n, _ = x.shape
        ctx = x if enc is None else enc
        q, k, v = self.to_q(x), self.to_k(ctx), self.to_v(ctx)
        split = lambda t: t.view(b, -1, self.heads, t.shape[-1] // self.heads).transpose(1, 2)
        attn_mask = None if mask is None or enc is None else mask[:, None, None, :]
        y = F.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=attn_mask)
        return self.to_out[1](self.to_out[0](y.transpose(1, 2).reshape(b, n, -1)))


class FeedForward(nn.Module):
    """diffusers' `FeedForward(activation_fn="gelu-approximate", final_dropout=True)`."""

    def __init__(self, dim, dropout):
        super().__init__()
        self.proj = nn.Linear(dim, 4 * dim)
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(4 * dim, dim)
        self.final = nn.Dropout(dropout)

    def forward(self, x):
        return self.final(self.out(self.drop(F.gelu(self.proj(x), approximate="tanh"))))


class AdaLayerNorm(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.linear = nn.Linear(dim, 2 * dim)
        self.norm = nn.LayerNorm(dim, 1e-5, elementwise_affine=False)

    def forward(self, x, temb):
        scale, shift = self.linear(F.silu(temb)).chunk(2, dim=1)
        return self.norm(x) * (1 + scale[:, None]) + shift[:, None]


class Block(nn.Module):
    def __init__(self, dim, heads, head_dim, cross_dim, dropout):
        super().__init__()
        self.norm1 = AdaLayerNorm(dim)
        self.attn1 = Attention(dim, heads, head_dim, cross_dim)
        self.norm3 = nn.LayerNorm(dim, 1e-5, elementwise_affine=False)
        self.ff = FeedForward(dim, dropout)
        self.final_dropout = nn.Dropout(dropout)

    def forward(self, x, temb, enc=None, mask=None):
        x = self.final_dropout(self.attn1(self.norm1(x, temb), enc, mask)) + x
        return self.ff(self.norm3(x)) + x


class TimestepEncoder(nn.Module):
    """diffusers' Timesteps(256, flip_sin_to_cos=True, shift=1) + TimestepEmbedding."""

    def __init__(self, dim):
        super().__init__()
        self.linear_1 = nn.Linear(256, dim)
        self.linear_2 = nn.Linear(dim, dim)

    def forward(self, t):
        half = 128
        exponent = -math.log(10000) * torch.arange(half, dtype=torch.float32, device=t.device) / (half - 1)
        emb = t.float()[:, None] * torch.exp(exponent)[None]
        emb = torch.cat([torch.cos(emb), torch.sin(emb)], dim=-1)
        return self.linear_2(F.silu(self.linear_1(emb.to(self.linear_1.weight.dtype))))


class DiT(nn.Module):
    def __init__(self, h):
        super().__init__()
        dim = h["heads"] * h["head_dim"]
        self.interleaved = h["interleaved"]
        self.timestep_encoder = TimestepEncoder(dim)
        self.transformer_blocks = nn.ModuleList(
            Block(dim, h["heads"], h["head_dim"], None if (i % 2 == 1 and self.interleaved) else h["cross_attention_dim"], h["dropout"])
            for i in range(h["layers"]))
        self.norm_out = nn.LayerNorm(dim, 1e-6, elementwise_affine=False)
        self.proj_out_1 = nn.Linear(dim, 2 * dim)
        self.proj_out_2 = nn.Linear(dim, h["output_dim"])
        self.pre_output = h["pre_output"]

    def forward(self, x, enc, t, mask):
        temb = self.timestep_encoder(t)
        for i, block in enumerate(self.transformer_blocks):
            if i % 2 == 1 and self.interleaved:
                x = block(x, temb)
            else:
                x = block(x, temb, enc[i] if isinstance(enc, list) else enc, mask)
        if self.pre_output:
            return x
        shift, scale = self.proj_out_1(F.silu(temb)).chunk(2, dim=1)
        return self.proj_out_2(self.norm_out(x) * (1 + scale[:, None]) + shift[:, None])


class FlowHead(nn.Module):
    """StarVLA's GR00T FlowmatchingActionHead / LayerwiseFlowmatchingActionHead (our `heads/flow`)."""

    def __init__(self, h):
        super().__init__()
        self.h = h
        dim = h["heads"] * h["head_dim"]
        self.model = DiT(h)
        hid, ad = h["hidden_size"], h["action_dim"]
        mlp = lambda i, o: nn.Sequential(nn.Linear(i, hid), nn.ReLU(), nn.Linear(hid, o))
        self.state_encoder = mlp(h["state_dim"], dim) if h["state_dim"] else None
        self.action_l1 = nn.Linear(ad, dim)
        self.action_l2 = nn.Linear(2 * dim, dim)
        self.action_l3 = nn.Linear(dim, dim)
        self.action_decoder = mlp(dim if h["pre_output"] else h["output_dim"], ad)
        self.future_tokens = nn.Embedding(h["future_tokens"], dim)
        self.position_embedding = nn.Embedding(h["max_seq_len"], dim)
        self.dim = dim

    def sinusoidal(self, t):
        half = self.dim // 2
        exponent = -torch.arange(half, dtype=torch.float32, device=t.device) * (math.log(10000.0) / half)
        f = t.float()[..., None] * exponent.exp()
        return torch.cat([torch.sin(f), torch.cos(f)], dim=-1)

    def velocity(self, x_t, t_bucket, enc, mask, state):
        b, T, _ = x_t.shape
        a = self.action_l1(x_t)
        tau = self.sinusoidal(t_bucket[:, None].expand(b, T)).to(a.dtype)
        a = self.action_l3(F.silu(self.action_l2(torch.cat([a, tau], -1))))
        a = a + self.position_embedding.weight[:T][None]
        tokens = [self.future_tokens.weight[None].expand(b, -1, -1), a]
        if self.state_encoder is not None:
            tokens.insert(0, self.state_encoder(state))
        out = self.model(torch.cat(tokens, 1), enc, t_bucket, mask)
        return self.action_decoder(out[:, -T:])

    def loss(self, enc, mask, actions, state):
        r = self.h["repeat"]
        enc = [e.repeat(r, 1, 1) for e in enc] if isinstance(enc, list) else enc.repeat(r, 1, 1)
        mask, actions, state = mask.repeat(r, 1), actions.repeat(r, 1, 1), state.repeat(r, 1, 1)
        n = actions.shape[0]
        alpha, beta = self.h["beta"]
        u = torch.distributions.Beta(alpha, beta).sample((n,)).to(actions.device)
        t = (self.h["noise_s"] - u.clamp(max=self.h["noise_s"])) / self.h["noise_s"]
        noise = torch.randn_like(actions)
        x_t = (1 - t[:, None, None]) * noise + t[:, None, None] * actions
        bucket = (t * self.h["buckets"]).floor()
        pred = self.velocity(x_t, bucket, enc, mask, state)
        return F.mse_loss(pred.float(), (actions - noise).float())

    @torch.no_grad()
    def sample(self, enc, mask, state, batch):
        n = self.h["inference_steps"]
        x = torch.randn(batch, self.h["horizon"], self.h["action_dim"], device=mask.device, dtype=state.dtype)
        for k in range(n):
            bucket = torch.full((batch,), math.floor(k / n * self.h["buckets"]), device=x.device)
            x = x + self.velocity(x, bucket, enc, mask, state) / n
        return x


# ---------------------------------------------------------------- the VLA

# Qwen2_5_VLVisionConfig's fields (it is strict; our nested preset adds the shared structure's keys).
QWEN2_5_VISION_KEYS = {"depth", "hidden_size", "hidden_act", "intermediate_size", "num_heads", "in_channels", "patch_size",
                       "spatial_merge_size", "temporal_patch_size", "tokens_per_second", "window_size", "out_hidden_size",
                       "fullatt_block_indexes", "initializer_range"}


def qwen2_5_config(c):
    from transformers import Qwen2_5_VLConfig
    text = {k: v for k, v in c["text_config"].items() if k not in ("model_type", "dtype", "torch_dtype", "head_dim", "vision_token_id")}
    rs = text.pop("rope_scaling", None) or text.pop("rope_parameters", {})
    rs = dict(rs, rope_theta=text.pop("rope_theta", rs.get("rope_theta", 1000000.0)), rope_type="default")
    text["rope_parameters"] = rs
    vis = {k: v for k, v in c["vision_config"].items() if k in QWEN2_5_VISION_KEYS}
    cfg = Qwen2_5_VLConfig(text_config=text, vision_config=vis, image_token_id=c["image_token_id"], video_token_id=c["video_token_id"],
                           vision_start_token_id=c["vision_start_token_id"], vision_end_token_id=c["vision_end_token_id"],
                           tie_word_embeddings=c.get("tie_word_embeddings", False))
    cfg._attn_implementation = "sdpa"
    return cfg


def qwen_config(c):
    if str(c.get("model_type", "")).startswith("qwen2_5_vl"):
        return qwen2_5_config(c)
    from transformers import Qwen3VLConfig
    text, vis = dict(c["text_config"]), dict(c["vision_config"])
    for k in ["model_type", "dtype"]:
        text.pop(k, None)
        vis.pop(k, None)
    if "rope_scaling" in text:
        rs = text.pop("rope_scaling")
        rs["rope_theta"] = text.pop("rope_theta", 5000000)
        text["rope_parameters"] = rs
    cfg = Qwen3VLConfig(text_config=text, vision_config=vis, image_token_id=c["image_token_id"], video_token_id=c["video_token_id"],
                        vision_start_token_id=c["vision_start_token_id"], vision_end_token_id=c["vision_end_token_id"],
                        tie_word_embeddings=c.get("tie_word_embeddings", False))
    cfg._attn_implementation = "sdpa"
    return cfg


class Vla(nn.Module):
    def __init__(self, qcfg, head):
        super().__init__()
        if qcfg.model_type == "qwen2_5_vl":
            from transformers import Qwen2_5_VLForConditionalGeneration as Model
        else:
            from transformers import Qwen3VLForConditionalGeneration as Model
        self.qwen_vl_interface = Model(qcfg)
        self.kind = head["type"]
        self.action_model = OFTHead(head["input_dim"], head["hidden_dim"], head["action_dim"], head["num_blocks"]) \
            if self.kind == "oft" else FlowHead(head)
        self.head = head

    def encode(self, inp, all_layers):
        out = self.qwen_vl_interface.model(input_ids=inp["ids"], attention_mask=inp["mask"], pixel_values=inp["pixels"],
                                           image_grid_thw=inp["grid"], mm_token_type_ids=inp["mm"],
                                           output_hidden_states=all_layers)
        return out

    def forward(self, inp):
        if self.kind == "oft":
            h = self.encode(inp, False).last_hidden_state
            states = h[inp["rows"], inp["cols"]].view(h.shape[0], -1, h.shape[-1])
            pred = self.action_model(states)
            return F.l1_loss(pred.float(), inp["actions"].float())
        out = self.encode(inp, self.kind == "pi")
        enc = list(out.hidden_states[-self.head["layers"]:]) if self.kind == "pi" else out.last_hidden_state
        return self.action_model.loss(enc, inp["mask"].bool(), inp["actions"], inp["state"])

    @torch.no_grad()
    def predict(self, inp):
        if self.kind == "oft":
            h = self.encode(inp, False).last_hidden_state
            return self.action_model(h[inp["rows"], inp["cols"]].view(h.shape[0], -1, h.shape[-1]))
        out = self.encode(inp, self.kind == "pi")
        enc = list(out.hidden_states[-self.head["layers"]:]) if self.kind == "pi" else out.last_hidden_state
        return self.action_model.sample(enc, inp["mask"].bool(), inp["state"], inp["ids"].shape[0])


def inputs(w, qc, head, dev, batch=None, dtype=torch.float32):
    ids = torch.tensor(w["input_ids"], device=dev)
    mask = torch.tensor(w["attention_mask"], device=dev).long()
    grid = torch.tensor(w["image_grid_thw"], device=dev)
    if batch is not None and batch != ids.shape[0]:
        # Another batch size from the same prompt (every example has the same prompt here).
        per = grid.shape[0] // ids.shape[0]
        ids, mask, grid = ids[:1].repeat(batch, 1), mask[:1].repeat(batch, 1), grid[:per].repeat(batch, 1)
    b = ids.shape[0]
    n_pix = int((grid[:, 0] * grid[:, 1] * grid[:, 2]).sum())
    pixels = (torch.rand(n_pix, w["pixel_row"], device=dev) * 2 - 1).to(dtype)
    mm = (ids == qc["image_token_id"]).long()
    d = {"ids": ids, "mask": mask, "grid": grid, "pixels": pixels, "mm": mm}
    T, A = head["horizon"], head["action_dim"]
    d["actions"] = (torch.rand(b, T, A, device=dev) * 2 - 1).to(dtype)
    d["state"] = (torch.rand(b, 1, head.get("state_dim") or 7, device=dev) * 2 - 1).to(dtype)
    if head["type"] == "oft":
        pos = next(iter(w["named_positions"].values()))
        if batch is not None and batch != len(pos):
            pos = [pos[0]] * batch
        d["rows"] = torch.tensor([[i] * len(p) for i, p in enumerate(pos)], device=dev).flatten()
        d["cols"] = torch.tensor(pos, device=dev).flatten()
    return d


def param_groups(vla, lrs):
    qwen = [p for n, p in vla.named_parameters() if n.startswith("qwen_vl_interface") and p.requires_grad]
    head = [p for n, p in vla.named_parameters() if n.startswith("action_model") and p.requires_grad]
    return [{"params": qwen, "lr": lrs.get("qwen_vl_interface", 1e-5)}, {"params": head, "lr": lrs.get("action_model", 1e-4)}]


def sync(dev):
    if dev == "cuda":
        torch.cuda.synchronize()


def phases(vla, opt, inp, runs, dev):
    """Where a step's time goes, as starvla-bench splits it (medians of `runs` after one untimed
    run): the forward pass without a graph, forward + backward without clipping and the
    optimizer, the gradient norm alone, and the optimizer step (norm, clipping, AdamW)."""
    def timed(f, queued=None):
        ts, qs = [], []
        for i in range(runs + 1):
            t = time.perf_counter()
            f()
            q = time.perf_counter() - t
            sync(dev)
            if i > 0:
                ts.append(time.perf_counter() - t)
                qs.append(q)
        ts.sort()
        qs.sort()
        if queued is not None:
            queued.append(qs[len(qs) // 2])
        return ts[len(ts) // 2]

    def forward():
        with torch.no_grad(), torch.autocast(dev, dtype=torch.bfloat16):
            vla(inp)

    def forward_backward():
        with torch.autocast(dev, dtype=torch.bfloat16):
            loss = vla(inp)
        loss.backward()
        vla.zero_grad(set_to_none=True)

    trained = [p for p in vla.parameters() if p.requires_grad]
    norm_ts, opt_ts = [], []
    for i in range(runs + 1):
        with torch.autocast(dev, dtype=torch.bfloat16):
            loss = vla(inp)
        loss.backward()
        sync(dev)
        t = time.perf_counter()
        # What clip_grad_norm_ computes before it scales (foreach norms, one stacked norm, over the
        # parameters that have a gradient: a head may leave some unused).
        torch.linalg.vector_norm(torch.stack(torch._foreach_norm([p.grad for p in trained if p.grad is not None])))
        sync(dev)
        t_opt = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(trained, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        sync(dev)
        if i > 0:
            norm_ts.append(t_opt - t)
            opt_ts.append(time.perf_counter() - t_opt)
    norm_ts.sort()
    opt_ts.sort()
    # The host's time to queue the forward (before the synchronisation), as starvla-bench reports.
    queued = []
    return {"forward_s_median": timed(forward, queued), "forward_queued_s_median": queued[0], "forward_backward_s_median": timed(forward_backward),
            "grad_norm_s_median": norm_ts[len(norm_ts) // 2], "optimizer_s_median": opt_ts[len(opt_ts) // 2]}


def profile_forward(vla, inp, dev, path):
    """The forward pass without a graph under torch.profiler: GPU time per kernel, summed over
    calls (what starvla-bench's cubecl profile gives for ours)."""
    from torch.profiler import ProfilerActivity, profile
    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if dev == "cuda" else [])
    with torch.no_grad(), torch.autocast(dev, dtype=torch.bfloat16):
        vla(inp)
        sync(dev)
        with profile(activities=acts) as prof:
            vla(inp)
            sync(dev)
    key = "self_cuda_time_total" if dev == "cuda" else "self_cpu_time_total"
    with open(path, "w") as f:
        f.write(prof.key_averages().table(sort_by=key, row_limit=60, max_name_column_width=90))


def bench_vla(row, qc, args, sampler):
    dev = args.device
    torch.manual_seed(0)
    head = row["head"]
    # Built on the device: initialising 4 B parameters on the CPU first takes minutes.
    with torch.device(dev):
        vla = Vla(qwen_config(qc), head)
    frozen = row.get("variant") == "frozen"
    if frozen:
        vla.qwen_vl_interface.requires_grad_(False)
        vla.qwen_vl_interface.to(torch.bfloat16)
    if row.get("variant") == "recompute":
        # What StarVLA's enable_gradient_checkpointing does: HF's per-layer recomputation.
        vla.qwen_vl_interface.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    params = sum(p.numel() for p in vla.parameters())
    trainable = sum(p.numel() for p in vla.parameters() if p.requires_grad)
    opt = torch.optim.AdamW(param_groups(vla, {"qwen_vl_interface": 1e-5, "action_model": 1e-4}), betas=(0.9, 0.95),
                            eps=1e-8, weight_decay=1e-8, fused=True)
    inp = inputs(row["workload"], qc, head, dev)
    vla.train()

    def step():
        with torch.autocast(dev, dtype=torch.bfloat16):
            loss = vla(inp)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for p in vla.parameters() if p.requires_grad], 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        return loss

    res = {"bench": "vla_train", "framework": row["framework"], "variant": row.get("variant"), "batch": row["batch"],
           "seq_len": inp["ids"].shape[1], "params": params, "trainable_params": trainable}
    try:
        t = time.perf_counter()
        losses = [float(step())]
        sync(dev)
        res["first_step_s"] = time.perf_counter() - t
        for _ in range(args.warmup - 1):
            step()
        sync(dev)
        if dev == "cuda":
            torch.cuda.reset_peak_memory_stats()
        sampler.reset()
        ts = []
        for _ in range(args.steps):
            t = time.perf_counter()
            loss = step()
            sync(dev)
            ts.append(time.perf_counter() - t)
        losses.append(float(loss))
        ts.sort()
        res.update(step_s_median=ts[len(ts) // 2], samples_per_s=row["batch"] / ts[len(ts) // 2], loss_first_last=losses,
                   peak_gpu_mib=sampler.peak if dev == "cuda" else None)
        if dev == "cuda":
            res.update(torch_max_allocated_mib=torch.cuda.max_memory_allocated() / 2**20,
                       torch_max_reserved_mib=torch.cuda.max_memory_reserved() / 2**20)
        res.update(phases(vla, opt, inp, args.steps, dev))
        if args.profile_forward:
            profile_forward(vla, inp, dev, args.profile_forward)
    except torch.OutOfMemoryError as e:
        res["train_error"] = "OOM: " + str(e).split("\n")[0]
    del opt
    vla.zero_grad(set_to_none=True)
    if dev == "cuda":
        torch.cuda.empty_cache()
    # Inference: bf16 weights, eager.
    vla = vla.to(torch.bfloat16).eval()
    for b in args.infer_batches:
        x = inputs(row["workload"], qc, head, dev, batch=b, dtype=torch.bfloat16)
        try:
            for _ in range(2):
                vla.predict(x)
            sync(dev)
            ts = []
            for _ in range(args.infer_runs):
                t = time.perf_counter()
                vla.predict(x)
                sync(dev)
                ts.append((time.perf_counter() - t) * 1e3)
            ts.sort()
            res[f"predict_ms_bs{b}"] = ts[len(ts) // 2]
            if b == 1:
                # The VLM's prefill alone (every layer's states for PI, as the head reads them).
                ts = []
                for i in range(args.infer_runs + 2):
                    t = time.perf_counter()
                    with torch.no_grad():
                        vla.encode(x, vla.kind == "pi")
                    sync(dev)
                    if i >= 2:
                        ts.append((time.perf_counter() - t) * 1e3)
                ts.sort()
                res["prefill_ms_bs1"] = ts[len(ts) // 2]
        except torch.OutOfMemoryError:
            res[f"predict_ms_bs{b}"] = None
    del vla
    if dev == "cuda":
        torch.cuda.empty_cache()
    return res


def bench_gemm(rows, reps, dev):
    out = []
    for r in rows:
        m, k, n = r["m"], r["k"], r["n"]
        x = torch.rand(m, k, device=dev, dtype=torch.bfloat16) * 2 - 1
        w = torch.rand(k, n, device=dev, dtype=torch.bfloat16) * 2 - 1
        dy = torch.rand(m, n, device=dev, dtype=torch.bfloat16) * 2 - 1
        f = {"forward": lambda: x @ w, "grad_input": lambda: dy @ w.t(), "grad_weight": lambda: x.t() @ dy}[r["product"]]
        for _ in range(3):
            f()
        sync(dev)
        # As starvla-bench's gemm: `reps` products back to back, one sync, the median of 5 rounds.
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(reps):
                f()
            sync(dev)
            ts.append((time.perf_counter() - t) / reps)
        ts.sort()
        s = ts[len(ts) // 2]
        out.append({"bench": "gemm", "name": r["name"], "m": m, "k": k, "n": n, "product": r["product"], "dtype": "BF16",
                    "ms": s * 1e3, "tflops": 2 * m * k * n / s / 1e12})
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ours", required=True)
    ap.add_argument("--out")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--infer-runs", type=int, default=10)
    ap.add_argument("--infer-batches", default="1,8")
    ap.add_argument("--gemm-reps", type=int, default=20)
    ap.add_argument("--frameworks", default="")
    ap.add_argument("--skip-gemm", action="store_true")
    ap.add_argument("--profile-forward", help="write the kernel profile of one forward pass without a graph to this file")
    ap.add_argument("--device", default="cuda", help="cuda, or cpu for a check of the script on the tiny model")
    args = ap.parse_args()
    args.infer_batches = [int(b) for b in args.infer_batches.split(",")]
    rows = [json.loads(l) for l in open(args.ours) if l.startswith("{")]
    env = next(r for r in rows if r["bench"] == "env")
    import transformers
    sink = open(args.out, "a") if args.out else None

    def emit(v):
        line = json.dumps(v)
        print(line, flush=True)
        if sink:
            sink.write(line + "\n")
            sink.flush()

    emit({"bench": "env", "gpu": torch.cuda.get_device_name(0) if args.device == "cuda" else "cpu", "torch": torch.__version__,
          "transformers": transformers.__version__, "size": env["size"]})
    sampler = MemorySampler()
    if not args.skip_gemm:
        gemms = {(r["name"], r["m"], r["k"], r["n"], r["product"]): r for r in rows if r["bench"] == "gemm"}
        for v in bench_gemm(list(gemms.values()), args.gemm_reps, args.device):
            emit(v)
    # NAME or NAME:variant; the last row of each (framework, variant) is the one to match.
    wanted = [tuple(f.split(":", 1)) if ":" in f else (f, None) for f in args.frameworks.split(",") if f]
    latest = {}
    # starvla-bench writes a vla_plan row before it trains (and a vla_train row after): PyTorch
    # runs even where ours failed.
    for row in rows:
        if row["bench"] in ("vla_plan", "vla_train") and "workload" in row:
            latest[(row["framework"], row.get("variant"))] = row
    for key, row in latest.items():
        if wanted and key not in wanted:
            continue
        emit(bench_vla(row, env["qwen_config"], args, sampler))
    sampler.stop = True


if __name__ == "__main__":
    main()
