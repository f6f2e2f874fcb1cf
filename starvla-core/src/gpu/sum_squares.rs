//! The sum of squares of many tensors in one f32 accumulation (the global gradient norm of
//! `starvla-train`'s optimizer). burn 0.21's `square().sum()` writes the squares out, then sums
//! them with four cubes (its `SumStrategy::OneShot(4)` without autotune) and atomics in the
//! tensor's own dtype: on Qwen3-VL-4B's ~800 bf16 gradients that took ~0.1 s a step and added
//! bf16 partial sums. Here one launch covers up to [`GROUP`] tensors of one dtype (the cubes'
//! second grid axis picks the tensor): each cube writes the f32 sum of its grid-stride share of
//! its tensor into its own slot of one buffer, and one more launch adds the slots. One launch per
//! tensor cost ~24 us of host time each, 19 ms a step for the 4B's ~800 gradients, where the bytes
//! take ~3 ms. No atomics: the result does not depend on scheduling.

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
/// Tensors per launch (the kernel is compiled once per dtype and group length).
const GROUP: usize = 16;

/// The sums of squares of a group of tensors (of the values themselves without `square`: the last
/// pass adds the partial sums as they are): cube `(x, y)` covers its grid-stride share of tensor
/// `y` and writes slot `offset + y * CUBE_COUNT_X + x` of `partials`.
#[cube(launch_unchecked)]
fn sum_squares_kernel<G: Float>(inputs: &Sequence<Array<G>>, partials: &mut Array<f32>, offset: u32, #[comptime] cube_size: u32, #[comptime] square: bool) {
    let mut shared = SharedMemory::<f32>::new(cube_size as usize);
    let stride = (CUBE_COUNT_X as usize) * (CUBE_DIM as usize);
    // `.runtime()`: a literal or comptime value is a constant the kernel cannot update.
    let mut acc = 0.0f32.runtime();
    #[unroll]
    for j in 0..inputs.len() {
        if CUBE_POS_Y == j as u32 {
            let input = inputs.index(j);
            let n = input.len();
            let mut i = (CUBE_POS_X as usize) * (CUBE_DIM as usize) + UNIT_POS as usize;
            while i < n {
                let x = f32::cast_from(input[i]);
                if square {
                    acc += x * x;
                } else {
                    acc += x;
                }
                i += stride;
            }
        }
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
        partials[(offset + CUBE_POS_Y * CUBE_COUNT_X + CUBE_POS_X) as usize] = shared[0];
    }
}

/// Cubes for a tensor of `n` elements.
fn cubes_for(n: usize) -> usize {
    n.div_ceil(CUBE_SIZE as usize * PER_UNIT).clamp(1, MAX_CUBES)
}

/// Launches the kernel over `group` (contiguous, one dtype of f32/f16/bf16) with `cubes` cubes
/// per tensor, writing `group.len() * cubes` slots of `partials` from `offset`: sums of squares,
/// or of the values themselves without `square`.
fn launch_group<R: CubeRuntime>(group: &[&CubeTensor<R>], partials: &CubeTensor<R>, offset: usize, cubes: usize, square: bool) {
    use burn::tensor::DType;
    let client = &partials.client;
    let count = CubeCount::new_2d(cubes as u32, group.len() as u32);
    let dim = CubeDim::new_1d(CUBE_SIZE);
    macro_rules! go {
        ($g:ty) => {{
            let inputs: SequenceArg<R, Array<$g>> = group.iter().map(|t| arr(t)).collect();
            unsafe { sum_squares_kernel::launch_unchecked::<$g, R>(client, count, dim, inputs, arr(partials), offset as u32, CUBE_SIZE, square) }
        }};
    }
    match group[0].dtype {
        DType::F32 => go!(f32),
        DType::BF16 => go!(half::bf16),
        DType::F16 => go!(half::f16),
        _ => unreachable!("checked by sum_of_squares"),
    }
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
    // Groups of one dtype and similar sizes (sorted by length), so a group's cube count, that of
    // its largest tensor, idles few cubes on the others.
    let mut order: Vec<&CubeTensor<R>> = tensors.iter().collect();
    let rank = |d: DType| [DType::F32, DType::BF16, DType::F16].iter().position(|&x| x == d).unwrap_or(3);
    order.sort_by_key(|t| (rank(t.dtype), t.meta.num_elements()));
    let mut groups: Vec<(Vec<&CubeTensor<R>>, usize)> = Vec::new();
    for t in order {
        match groups.last_mut() {
            Some((g, _)) if g.len() < GROUP && g[0].dtype == t.dtype => g.push(t),
            _ => groups.push((vec![t], 0)),
        }
    }
    for (g, cubes) in groups.iter_mut() {
        *cubes = g.iter().map(|t| cubes_for(t.meta.num_elements())).max().unwrap_or(1);
    }
    let slots: usize = groups.iter().map(|(g, c)| g.len() * c).sum();
    if slots > u32::MAX as usize {
        return None;
    }
    let new = |n: usize| empty(first, &[n], DType::F32);
    let partials = new(slots);
    let mut offset = 0;
    for (g, cubes) in &groups {
        // An empty tensor's cubes write 0 to their slots.
        launch_group(g, &partials, offset, *cubes, true);
        offset += g.len() * cubes;
    }
    let total = new(1);
    launch_group(&[&partials], &total, 0, 1, false);
    Some(total)
}
