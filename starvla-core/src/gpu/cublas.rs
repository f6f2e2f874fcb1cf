//! Matrix products of burn's CUDA backend through NVIDIA cuBLASLt.
//!
//! burn 0.21's own matmul kernels reach 12-28% of cuBLAS on the Qwen3-VL-4B shapes
//! (`../shared/GPU-NOTES.md`). [`install`] registers [`matmul`] as burn-cubecl's matmul hook
//! (`patches/burn-cubecl-0.21.0.patch`), so every `float_matmul` of `Cuda` tensors -- each
//! `nn::Linear` forward, both of its backward products, attention's batched products -- runs as
//! one cuBLASLt call on burn's own CUDA stream (`patches/cubecl-cuda-0.10.0.patch` exposes it):
//! no host synchronisation, no copies of transposed views.
//!
//! A product is taken when both operands have the same float dtype (bf16, f16 or f32, accumulated
//! in f32), their last two dimensions are row- or column-major, and their batch dimensions either
//! fold into the rows (a weight shared by the whole batch, as in every `Linear`) or are one
//! uniformly strided or broadcast run (attention). Anything else is declined and burn's kernel
//! runs it. The plan of each distinct problem (descriptors, layouts, the heuristic's algorithm) is
//! made once per thread and reused. The call itself runs on CubeCL's server thread
//! (`patches/cubecl-runtime-0.10.0.patch`: `ComputeClient::submit_to_server`), queued like a
//! kernel, so the caller never waits. A `Linear` with a bias ([`linear_bias`], burn-cubecl's
//! `linear` hook) adds the bias in the product's epilogue: one call where burn launches a product
//! and an add (`STARVLA_CUBLAS_BIAS=0` keeps the add).

use std::cell::RefCell;
use std::collections::HashMap;
use std::ffi::c_void;
use std::sync::atomic::{AtomicU64, Ordering};

use burn::tensor::DType;
use burn_cubecl::cubecl::cuda::CudaRuntime;
use burn_cubecl::cubecl::server::ComputeServer;
use burn_cubecl::ops::numeric::empty_device_contiguous_dtype;
use burn_cubecl::tensor::CubeTensor;
use cudarc::cublaslt::{result as lt, sys};
use cudarc::driver::result as drv;

/// cuBLASLt workspace per thread (what PyTorch gives cuBLASLt on Hopper is 32 MiB).
const WORKSPACE_BYTES: usize = 32 << 20;

static TAKEN: AtomicU64 = AtomicU64::new(0);
static DECLINED: AtomicU64 = AtomicU64::new(0);
static FAILED: AtomicU64 = AtomicU64::new(0);

/// Registers the cuBLASLt matmul for burn's CUDA runtime. `STARVLA_CUBLAS=0` leaves burn's own
/// kernels in place (for comparisons). Returns whether the hook is active.
pub fn install() -> bool {
    let on = std::env::var("STARVLA_CUBLAS").map_or(true, |v| v != "0");
    let bias = on && std::env::var("STARVLA_CUBLAS_BIAS").map_or(true, |v| v != "0");
    burn_cubecl::ops::extern_matmul::set_matmul_hook::<CudaRuntime>(on.then_some(matmul as _));
    burn_cubecl::ops::extern_matmul::set_linear_bias_hook::<CudaRuntime>(bias.then_some(linear_bias as _));
    on
}

/// Removes the hooks again (burn's kernels run every product, and a Linear's bias is an add).
pub fn uninstall() {
    burn_cubecl::ops::extern_matmul::set_matmul_hook::<CudaRuntime>(None);
    burn_cubecl::ops::extern_matmul::set_linear_bias_hook::<CudaRuntime>(None);
}

/// How many products cuBLASLt ran and how many it declined, since the start.
pub fn counts() -> (u64, u64) {
    (TAKEN.load(Ordering::Relaxed), DECLINED.load(Ordering::Relaxed))
}

/// How many accepted products then failed to launch on CubeCL's server thread (their outputs
/// hold garbage: any non-zero count is an error to report).
pub fn failures() -> u64 {
    FAILED.load(Ordering::Relaxed)
}

/// One operand's last two dimensions as cuBLASLt sees them (column-major).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct MatrixView {
    /// Row-major in burn's terms (`[rows, cols]` with unit column stride).
    row_major: bool,
    ld: i64,
    /// Element stride between consecutive batch entries (0: broadcast).
    batch_stride: i64,
}

/// Where a row-major `[rows, cols]` view with strides `[sr, sc]` sits in memory.
fn matrix_view(rows: usize, cols: usize, sr: usize, sc: usize) -> Option<(bool, i64)> {
    if sc == 1 || cols == 1 {
        let ld = if rows == 1 { cols } else { sr };
        (ld >= cols).then_some((true, ld.max(1) as i64))
    } else if sr == 1 || rows == 1 {
        let ld = if cols == 1 { rows } else { sc };
        (ld >= rows).then_some((false, ld.max(1) as i64))
    } else {
        None
    }
}

/// The single element stride of `strides[..n]` over batch shape `shape[..n]` (dims of size 1 are
/// free), or `None` when the batch does not walk memory in one uniform step. `Some(0)` when every
/// batch dimension is broadcast.
fn uniform_batch_stride(shape: &[usize], strides: &[usize], out_batch: &[usize]) -> Option<i64> {
    let n = out_batch.len();
    let broadcast = (0..n).all(|i| shape[i] == 1 || strides[i] == 0);
    if broadcast {
        return Some(0);
    }
    // Every batch dim must be full size (no partial broadcast) and nested row-major.
    if (0..n).any(|i| shape[i] != out_batch[i]) {
        return None;
    }
    let dims: Vec<usize> = (0..n).filter(|&i| shape[i] > 1).collect();
    let last = *dims.last()?;
    for w in dims.windows(2) {
        if strides[w[0]] != strides[w[1]] * shape[w[1]] {
            return None;
        }
    }
    Some(strides[last] as i64)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct PlanKey {
    dtype: u8,
    m: u64,
    n: u64,
    k: u64,
    batch: i32,
    a: MatrixView,
    b: MatrixView,
    align: [u8; 3],
    /// A bias per output column added in the epilogue (one unbatched product only).
    bias: bool,
}

struct Plan {
    desc: sys::cublasLtMatmulDesc_t,
    a: sys::cublasLtMatrixLayout_t,
    b: sys::cublasLtMatrixLayout_t,
    d: sys::cublasLtMatrixLayout_t,
    algo: sys::cublasLtMatmulAlgo_t,
}

struct ThreadState {
    handle: sys::cublasLtHandle_t,
    workspace: u64,
    plans: HashMap<PlanKey, Option<Plan>>,
}

thread_local! {
    static STATE: RefCell<Option<ThreadState>> = const { RefCell::new(None) };
}

fn data_type(dtype: DType) -> Option<(sys::cudaDataType, u8)> {
    match dtype {
        DType::BF16 => Some((sys::cudaDataType::CUDA_R_16BF, 0)),
        DType::F16 => Some((sys::cudaDataType::CUDA_R_16F, 1)),
        DType::F32 => Some((sys::cudaDataType::CUDA_R_32F, 2)),
        _ => None,
    }
}

fn alignment(ptr: u64) -> u8 {
    // Largest power of two dividing the address, capped at 256 bytes (what cuBLASLt asks about).
    (ptr.trailing_zeros().min(8)) as u8
}

/// `lhs @ rhs` on cuBLASLt, or `None` when the product is declined (see the module docs).
pub fn matmul(lhs: &CubeTensor<CudaRuntime>, rhs: &CubeTensor<CudaRuntime>) -> Option<CubeTensor<CudaRuntime>> {
    counted(try_matmul(lhs, rhs, None))
}

/// Counts a product as taken or declined (see [`counts`]).
fn counted(out: Option<CubeTensor<CudaRuntime>>) -> Option<CubeTensor<CudaRuntime>> {
    match out {
        Some(_) => TAKEN.fetch_add(1, Ordering::Relaxed),
        None => DECLINED.fetch_add(1, Ordering::Relaxed),
    };
    out
}

/// A Linear's `x @ weight + bias` as one cuBLASLt call with the bias in its epilogue, or `None`
/// (burn then runs the product and the add): the bias must be a contiguous `[out]` vector of the
/// same dtype, and the product one that folds into a single unbatched GEMM (every `Linear` on a
/// row-major input).
pub fn linear_bias(x: &CubeTensor<CudaRuntime>, weight: &CubeTensor<CudaRuntime>, bias: &CubeTensor<CudaRuntime>) -> Option<CubeTensor<CudaRuntime>> {
    let n = *weight.meta.shape().last()?;
    let (bs, bst) = (bias.meta.shape(), bias.meta.strides());
    let usable = bias.dtype == x.dtype
        && bias.qparams.is_none()
        && bs.len() == 1
        && bs[0] == n
        && (n == 1 || bst[0] == 1)
        // cuBLASLt's epilogue reads the bias vectorised: keep it 16-byte aligned (cubecl's
        // allocations are 512-byte aligned; only an offset view could break it).
        && bias.handle.offset_start.unwrap_or(0).is_multiple_of(16);
    counted(if usable { try_matmul(x, weight, Some(bias)) } else { None })
}

fn try_matmul(lhs: &CubeTensor<CudaRuntime>, rhs: &CubeTensor<CudaRuntime>, bias: Option<&CubeTensor<CudaRuntime>>) -> Option<CubeTensor<CudaRuntime>> {
    if lhs.dtype != rhs.dtype || lhs.qparams.is_some() || rhs.qparams.is_some() {
        return None;
    }
    let (dt, dt_code) = data_type(lhs.dtype)?;
    let (ls, lst) = (lhs.meta.shape(), lhs.meta.strides());
    let (rs, rst) = (rhs.meta.shape(), rhs.meta.strides());
    let r = ls.len();
    if r < 2 || rs.len() != r {
        return None;
    }
    let (m, k, n) = (ls[r - 2], ls[r - 1], rs[r - 1]);
    if rs[r - 2] != k || m == 0 || n == 0 || k == 0 {
        return None;
    }
    let nb = r - 2;
    let mut out_batch = Vec::with_capacity(nb);
    for i in 0..nb {
        let (a, b) = (ls[i], rs[i]);
        out_batch.push(match (a, b) {
            _ if a == b => a,
            (1, b) => b,
            (a, 1) => a,
            _ => return None,
        });
    }
    let count: usize = out_batch.iter().product();
    if count == 0 {
        return None;
    }
    let rhs_broadcast = (0..nb).all(|i| rs[i] == 1 || rst[i] == 0);

    // The weight is shared by every batch entry and the input is row-major with batch dims
    // nested over its rows: one [count * m, k] x [k, n] product (every Linear).
    let (lhs_view, rows, batch) = {
        let folded = rhs_broadcast && count > 1 && (lst[r - 1] == 1 || k == 1) && (0..nb).all(|i| ls[i] == out_batch[i]) && {
            let mut expect = lst[r - 2] * m;
            let mut ok = true;
            for i in (0..nb).rev() {
                if ls[i] > 1 && lst[i] != expect {
                    ok = false;
                    break;
                }
                expect *= ls[i];
            }
            ok
        };
        if folded {
            let (row_major, ld) = matrix_view(count * m, k, lst[r - 2], 1)?;
            (MatrixView { row_major, ld, batch_stride: 0 }, count * m, 1usize)
        } else {
            let (row_major, ld) = matrix_view(m, k, lst[r - 2], lst[r - 1])?;
            let batch_stride = if count == 1 { 0 } else { uniform_batch_stride(ls, lst, &out_batch)? };
            (MatrixView { row_major, ld, batch_stride }, m, count)
        }
    };
    let rhs_view = {
        let (row_major, ld) = matrix_view(k, n, rst[r - 2], rst[r - 1])?;
        let batch_stride = if batch == 1 { 0 } else { uniform_batch_stride(rs, rst, &out_batch)? };
        MatrixView { row_major, ld, batch_stride }
    };
    let batch_i32 = i32::try_from(batch).ok()?;
    if bias.is_some() && batch != 1 {
        return None;
    }
    let key = PlanKey {
        dtype: dt_code,
        m: rows as u64,
        n: n as u64,
        k: k as u64,
        batch: batch_i32,
        a: lhs_view,
        b: rhs_view,
        // Any address is aligned to its element size: the plan every address can use.
        align: [elem_align(dt_code); 3],
        bias: bias.is_some(),
    };
    // Decline here, while burn can still run the product, if cuBLASLt has no algorithm for it.
    let supported = STATE.with(|cell| {
        let mut st = cell.borrow_mut();
        let st = state(&mut st, lhs.device.index)?;
        let handle = st.handle;
        st.plans.entry(key).or_insert_with(|| Plan::new(handle, &key, dt, WORKSPACE_BYTES).ok()).as_ref().map(|_| ())
    });
    supported?;

    let mut shape = out_batch.clone();
    shape.extend([m, n]);
    let out = empty_device_contiguous_dtype::<CudaRuntime>(lhs.client.clone(), lhs.device.clone(), shape.into(), lhs.dtype);
    let device = lhs.device.index;
    if synchronous() {
        let a_res = lhs.client.get_resource(lhs.handle.clone()).ok()?;
        let b_res = rhs.client.get_resource(rhs.handle.clone()).ok()?;
        let d_res = out.client.get_resource(out.handle.clone()).ok()?;
        let bias_res = match bias {
            Some(b) => Some(b.client.get_resource(b.handle.clone()).ok()?),
            None => None,
        };
        let ptrs = [a_res.resource().ptr, b_res.resource().ptr, d_res.resource().ptr];
        let launched = launch(device, key, dt, ptrs, bias_res.as_ref().map(|r| r.resource().ptr), d_res.resource().stream);
        drop((a_res, b_res, d_res, bias_res));
        return launched.is_ok().then_some(out);
    }
    // The call runs on CubeCL's server thread, in order with its kernels: the caller does not wait
    // for three resource lookups there (one blocking round trip each).
    let bindings = [lhs.handle.clone().binding(), rhs.handle.clone().binding(), out.handle.clone().binding()];
    let bias_binding = bias.map(|b| b.handle.clone().binding());
    lhs.client.submit_to_server(move |server, stream_id| {
        let [a, b, d] = bindings;
        let result = (|| {
            let a = server.get_resource(a, stream_id).map_err(|e| format!("{e:?}"))?;
            let b = server.get_resource(b, stream_id).map_err(|e| format!("{e:?}"))?;
            let d = server.get_resource(d, stream_id).map_err(|e| format!("{e:?}"))?;
            let bias = match bias_binding {
                Some(binding) => Some(server.get_resource(binding, stream_id).map_err(|e| format!("{e:?}"))?),
                None => None,
            };
            let ptrs = [a.resource().ptr, b.resource().ptr, d.resource().ptr];
            launch(device, key, dt, ptrs, bias.as_ref().map(|r| r.resource().ptr), d.resource().stream)
        })();
        if let Err(e) = result {
            // The output was handed out already: never silently. `counts()` reports these and
            // `starvla-bench check` fails on any.
            FAILED.fetch_add(1, Ordering::Relaxed);
            eprintln!("starvla: cuBLASLt product {}x{}x{} failed on the server thread: {e}", key.m, key.k, key.n);
        }
    });
    Some(out)
}

/// `STARVLA_CUBLAS_SYNC=1`: the calling thread looks the buffers up and launches (the first
/// version, kept for comparisons).
fn synchronous() -> bool {
    static SYNC: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *SYNC.get_or_init(|| std::env::var("STARVLA_CUBLAS_SYNC").is_ok_and(|v| v == "1"))
}

/// log2 of the element size in bytes of dtype code `dt_code` (see [`data_type`]).
fn elem_align(dt_code: u8) -> u8 {
    if dt_code == 2 { 2 } else { 1 }
}

fn state(st: &mut Option<ThreadState>, device: usize) -> Option<&mut ThreadState> {
    if st.is_none() {
        *st = ThreadState::new(device).ok();
    }
    st.as_mut()
}

/// One cuBLASLt call on `stream` with this thread's handle and workspace: the plan made for the
/// operands' actual alignment, else the element-aligned one `key` names.
fn launch(device: usize, key: PlanKey, dt: sys::cudaDataType, ptrs: [u64; 3], bias: Option<u64>, stream: cudarc::driver::sys::CUstream) -> Result<(), String> {
    if stream.is_null() {
        return Err("the memory resource names no CUDA stream".into());
    }
    if key.bias != bias.is_some() {
        return Err("the plan and the call disagree on the bias".into());
    }
    let [a_ptr, b_ptr, d_ptr] = ptrs;
    STATE.with(|cell| {
        let mut st = cell.borrow_mut();
        let st = state(&mut st, device).ok_or("no cuBLASLt handle on this thread")?;
        let handle = st.handle;
        let aligned = PlanKey { align: [alignment(a_ptr), alignment(b_ptr), alignment(d_ptr)], ..key };
        let have = st.plans.entry(aligned).or_insert_with(|| Plan::new(handle, &aligned, dt, WORKSPACE_BYTES).ok()).is_some();
        let use_key = if have { aligned } else { key };
        let plan = st
            .plans
            .entry(use_key)
            .or_insert_with(|| Plan::new(handle, &use_key, dt, WORKSPACE_BYTES).ok())
            .as_ref()
            .ok_or("cuBLASLt has no algorithm for this product")?;
        if let Some(bias) = bias {
            // The plans are this thread's and each call sets its own vector before it runs.
            set_desc(plan.desc, sys::cublasLtMatmulDescAttributes_t::CUBLASLT_MATMUL_DESC_BIAS_POINTER, &(bias as *const c_void))
                .map_err(|e| format!("{e:?}"))?;
        }
        let (alpha, beta) = (1.0f32, 0.0f32);
        // Row-major C[m, n] = A[m, k] B[k, n] is column-major C^T = B^T A^T: cuBLASLt's first
        // operand is rhs, its second lhs.
        unsafe {
            lt::matmul(
                st.handle,
                plan.desc,
                &alpha as *const f32 as *const c_void,
                &beta as *const f32 as *const c_void,
                b_ptr as *const c_void,
                plan.a,
                a_ptr as *const c_void,
                plan.b,
                d_ptr as *const c_void,
                plan.d,
                d_ptr as *mut c_void,
                plan.d,
                &plan.algo,
                st.workspace as *mut c_void,
                WORKSPACE_BYTES,
                stream as sys::cudaStream_t,
            )
        }
        .map_err(|e| format!("{e:?}"))
    })
}

impl ThreadState {
    fn new(device: usize) -> Result<Self, String> {
        unsafe {
            let dev = drv::device::get(device as i32).map_err(|e| format!("{e:?}"))?;
            let ctx = drv::primary_ctx::retain(dev).map_err(|e| format!("{e:?}"))?;
            drv::ctx::set_current(ctx).map_err(|e| format!("{e:?}"))?;
            let workspace = drv::malloc_sync(WORKSPACE_BYTES).map_err(|e| format!("{e:?}"))?;
            let handle = lt::create_handle().map_err(|e| format!("{e:?}"))?;
            Ok(Self { handle, workspace, plans: HashMap::new() })
        }
    }
}

/// Sets one attribute of a matmul descriptor to `value` (of the attribute's own type).
fn set_desc<T>(desc: sys::cublasLtMatmulDesc_t, attr: sys::cublasLtMatmulDescAttributes_t, value: &T) -> Result<(), lt::CublasError> {
    // SAFETY: `value` is a live `T` and its size is passed with it; cuBLASLt copies the bytes.
    unsafe { lt::set_matmul_desc_attribute(desc, attr, value as *const T as *const c_void, size_of::<T>()) }
}

fn layout(dt: sys::cudaDataType, rows: u64, cols: u64, ld: i64, batch: i32, stride: i64) -> Result<sys::cublasLtMatrixLayout_t, lt::CublasError> {
    let l = lt::create_matrix_layout(dt, rows, cols, ld)?;
    if batch > 1 {
        unsafe {
            lt::set_matrix_layout_attribute(
                l,
                sys::cublasLtMatrixLayoutAttribute_t::CUBLASLT_MATRIX_LAYOUT_BATCH_COUNT,
                &batch as *const i32 as *const c_void,
                size_of::<i32>(),
            )?;
            lt::set_matrix_layout_attribute(
                l,
                sys::cublasLtMatrixLayoutAttribute_t::CUBLASLT_MATRIX_LAYOUT_STRIDED_BATCH_OFFSET,
                &stride as *const i64 as *const c_void,
                size_of::<i64>(),
            )?;
        }
    }
    Ok(l)
}

impl Plan {
    fn new(handle: sys::cublasLtHandle_t, key: &PlanKey, dt: sys::cudaDataType, workspace: usize) -> Result<Self, lt::CublasError> {
        let (m, n, k) = (key.m, key.n, key.k);
        // cublasOperation_t (an int32): CUBLAS_OP_N = 0, CUBLAS_OP_T = 1.
        let op = |row_major: bool| -> i32 { if row_major { 0 } else { 1 } };
        let desc = lt::create_matmul_desc(sys::cublasComputeType_t::CUBLAS_COMPUTE_32F, sys::cudaDataType::CUDA_R_32F)?;
        // cuBLASLt operand A = rhs (n x k after op), operand B = lhs (k x m after op).
        use sys::cublasLtMatmulDescAttributes_t as D;
        set_desc(desc, D::CUBLASLT_MATMUL_DESC_TRANSA, &op(key.b.row_major))?;
        set_desc(desc, D::CUBLASLT_MATMUL_DESC_TRANSB, &op(key.a.row_major))?;
        if key.bias {
            // D is column-major `n x m` (the output's transpose): its rows are the output
            // features, so the epilogue's bias vector (one value per row of D) is the Linear's.
            set_desc(desc, D::CUBLASLT_MATMUL_DESC_EPILOGUE, &sys::cublasLtEpilogue_t::CUBLASLT_EPILOGUE_BIAS)?;
            set_desc(desc, D::CUBLASLT_MATMUL_DESC_BIAS_DATA_TYPE, &dt)?;
        }
        // Stored shapes (before op): a row-major [k, n] is column-major n x k; a column-major one
        // is k x n. Likewise lhs [m, k]: k x m or m x k.
        let (a_rows, a_cols) = if key.b.row_major { (n, k) } else { (k, n) };
        let (b_rows, b_cols) = if key.a.row_major { (k, m) } else { (m, k) };
        let a = layout(dt, a_rows, a_cols, key.b.ld, key.batch, key.b.batch_stride)?;
        let b = layout(dt, b_rows, b_cols, key.a.ld, key.batch, key.a.batch_stride)?;
        let d = layout(dt, n, m, n as i64, key.batch, (m * n) as i64)?;
        let pref = lt::create_matmul_pref()?;
        use sys::cublasLtMatmulPreferenceAttributes_t as P;
        let ws = workspace as u64;
        unsafe {
            lt::set_matmul_pref_attribute(pref, P::CUBLASLT_MATMUL_PREF_MAX_WORKSPACE_BYTES, &ws as *const u64 as *const c_void, size_of::<u64>())?;
        }
        // The alignment attributes are uint32_t.
        for (attr, bits) in [
            (P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_A_BYTES, key.align[1]),
            (P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_B_BYTES, key.align[0]),
            (P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_C_BYTES, key.align[2]),
            (P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_D_BYTES, key.align[2]),
        ] {
            let v = 1u32 << bits;
            unsafe {
                lt::set_matmul_pref_attribute(pref, attr, &v as *const u32 as *const c_void, size_of::<u32>())?;
            }
        }
        let heuristic = unsafe { lt::get_matmul_algo_heuristic(handle, desc, a, b, d, d, pref) };
        unsafe {
            let _ = lt::destroy_matmul_pref(pref);
        }
        let heuristic = heuristic?;
        Ok(Self { desc, a, b, d, algo: heuristic.algo })
    }
}
