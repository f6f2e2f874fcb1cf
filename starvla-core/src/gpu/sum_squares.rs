//! The sum of squares of many tensors in one f32 accumulation (the global gradient norm of
//! `starvla-train`'s optimizer). burn 0.21's `square().sum()` writes the squares out, then sums
//! them with four cubes (its `SumStrategy::OneShot(4)` without autotune) and atomics in the
//! tensor's own dtype: on Qwen3-VL-4B's ~800 bf16 gradients that took ~0.1 s a step and added
//! bf16 partial sums. Here each tensor gets one launch whose cubes each write the f32 sum of
//! their grid-stride share into their own slot of one buffer; one more launch adds the slots.
//! No atomics: the result does not depend on scheduling.

use burn_cubecl::CubeRuntime;
use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;
use burn_cubecl::tensor::CubeTensor;

use super::launch::{arr, empty};

/// Units per cube (a power of two: the tree reduction halves it).
const CUBE_SIZE: u32 = 256;
/// Elements each unit covers at least before another cube is added.
const PER_UNIT: usize = 16;
/// At most this many cubes per tensor (~4 per SM of an H100 at 256 units: enough to keep
/// memory busy, few slots to add).
const MAX_CUBES: usize = 512;

#[cube(launch_unchecked)]
fn sum_squares_kernel<G: Float>(input: &Array<G>, partials: &mut Array<f32>, offset: u32, #[comptime] cube_size: u32, #[comptime] square: bool) {
    let mut shared = SharedMemory::<f32>::new(cube_size as usize);
    let n = input.len();
    let stride = CUBE_COUNT * (CUBE_DIM as usize);
    // `.runtime()`: a literal or comptime value is a constant the kernel cannot update.
    let mut acc = 0.0f32.runtime();
    let mut i = ABSOLUTE_POS;
    while i < n {
        let x = f32::cast_from(input[i]);
        // The last pass adds the partial sums as they are.
        if square {
            acc += x * x;
        } else {
            acc += x;
        }
        i += stride;
    }
    shared[UNIT_POS as usize] = acc;
    sync_cube();
    let mut active = (cube_size / 2).runtime();
    while active > 0 {
        if UNIT_POS < active {
            let other = shared[(UNIT_POS + active) as usize];
            shared[UNIT_POS as usize] += other;
        }
        sync_cube();
        active /= 2;
    }
    if UNIT_POS == 0 {
        partials[offset as usize + CUBE_POS] = shared[0];
    }
}

/// Cubes for a tensor of `n` elements.
fn cubes_for(n: usize) -> usize {
    n.div_ceil(CUBE_SIZE as usize * PER_UNIT).clamp(1, MAX_CUBES)
}

/// Launches the kernel over `input` (contiguous, f32/f16/bf16), writing `cubes` slots of
/// `partials` from `offset`: sums of squares, or of the values themselves without `square`.
/// `false`: a dtype the kernel does not take (nothing launched).
fn launch<R: CubeRuntime>(input: &CubeTensor<R>, partials: &CubeTensor<R>, offset: usize, cubes: usize, square: bool) -> bool {
    use burn::tensor::DType;
    let client = &input.client;
    let count = CubeCount::new_1d(cubes as u32);
    let dim = CubeDim::new_1d(CUBE_SIZE);
    macro_rules! go {
        ($g:ty) => {
            unsafe { sum_squares_kernel::launch_unchecked::<$g, R>(client, count, dim, arr(input), arr(partials), offset as u32, CUBE_SIZE, square) }
        };
    }
    match input.dtype {
        DType::F32 => go!(f32),
        DType::BF16 => go!(half::bf16),
        DType::F16 => go!(half::f16),
        _ => return false,
    }
    true
}

/// `sum_i sum_j t_i[j]^2` over `tensors`, accumulated in f32, into a new f32 `[1]` tensor.
/// `None` (nothing launched) when a tensor is not contiguous or not f32/f16/bf16, or there are
/// none.
pub fn sum_of_squares<R: CubeRuntime>(tensors: &[CubeTensor<R>]) -> Option<CubeTensor<R>> {
    use burn::tensor::DType;
    let first = tensors.first()?;
    let fits = |t: &CubeTensor<R>| t.is_contiguous() && matches!(t.dtype, DType::F32 | DType::BF16 | DType::F16);
    if !tensors.iter().all(fits) {
        return None;
    }
    let cubes: Vec<usize> = tensors.iter().map(|t| cubes_for(t.meta.num_elements())).collect();
    let slots: usize = cubes.iter().sum();
    if slots > u32::MAX as usize {
        return None;
    }
    let new = |n: usize| empty(first, &[n], DType::F32);
    let partials = new(slots);
    let mut offset = 0;
    for (t, &c) in tensors.iter().zip(&cubes) {
        // An empty tensor's one cube writes 0 to its slot.
        launch(t, &partials, offset, c, true);
        offset += c;
    }
    let total = new(1);
    launch(&partials, &total, 0, 1, false);
    Some(total)
}
