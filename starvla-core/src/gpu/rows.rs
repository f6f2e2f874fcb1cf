//! What the row kernels share (norms, softmax): rows of a contiguous `[rows, width]` buffer, each
//! covered by a group of a cube's units striding over it, and sums and maxima over the group in
//! shared memory.
//! A tree in shared memory rather than plane (warp) operations, so the same kernels run on every
//! wgpu adapter, Mesa's lavapipe (the tests) included.

use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;

/// Units of a cube: `units` per row times `rows` rows.
const CUBE_UNITS: u32 = 256;

/// How a row kernel covers a row of `width` elements: `units` (a power of two from 32 to 256,
/// about one per 8 elements) side by side along x, and `256 / units` rows per cube along y, so a
/// short row (Qwen3's 128-wide heads, attention's few hundred keys) does not leave most of a
/// 256-unit cube idle.
#[derive(Debug, Clone, Copy)]
pub struct RowLayout {
    pub units: u32,
    pub rows_per_cube: u32,
}

pub fn row_layout(width: usize) -> RowLayout {
    let units = (width.div_ceil(8).next_power_of_two() as u32).clamp(32, CUBE_UNITS);
    RowLayout { units, rows_per_cube: CUBE_UNITS / units }
}

impl RowLayout {
    pub fn dim(&self) -> CubeDim {
        CubeDim::new_2d(self.units, self.rows_per_cube)
    }

    /// Enough cubes for `rows` rows: over x, then y.
    pub fn count(&self, rows: usize) -> CubeCount {
        let cubes = rows.div_ceil(self.rows_per_cube as usize).max(1);
        let x = cubes.min(MAX_X);
        CubeCount::new_2d(x as u32, cubes.div_ceil(x) as u32)
    }
}

/// At most this many cubes along x (wgpu's limit per dimension); more go along y.
const MAX_X: usize = 65_535;

/// The row this unit works on (see [`RowLayout`]); it may be past the last row in the last cube,
/// whose units must still take part in [`row_sum`] and [`row_max`].
#[cube]
pub fn row_index(#[comptime] rows_per_cube: u32) -> usize {
    ((CUBE_POS_Y * CUBE_COUNT_X + CUBE_POS_X) * rows_per_cube + UNIT_POS_Y) as usize
}

/// The sum (or with `max` the maximum) of `value` over the `units` units of this unit's row;
/// every unit of the row gets it. Every unit of the cube must call it (it synchronises the cube).
#[cube]
fn row_reduce(shared: &mut SharedMemory<f32>, value: f32, #[comptime] units: u32, #[comptime] max: bool) -> f32 {
    let base = (UNIT_POS_Y * units) as usize;
    let slot = base + UNIT_POS_X as usize;
    shared[slot] = value;
    sync_cube();
    let mut active = (units / 2).runtime();
    while active > 0 {
        if UNIT_POS_X < active {
            let other = shared[slot + active as usize];
            if max {
                shared[slot] = f32::max(shared[slot], other);
            } else {
                shared[slot] += other;
            }
        }
        sync_cube();
        active /= 2;
    }
    let total = shared[base];
    // The next reduction may write the memory again only once every unit has read it.
    sync_cube();
    total
}

/// The sum of `value` over the units of this unit's row (see [`row_reduce`]).
#[cube]
pub fn row_sum(shared: &mut SharedMemory<f32>, value: f32, #[comptime] units: u32) -> f32 {
    row_reduce(shared, value, units, false)
}

/// The maximum of `value` over the units of this unit's row (see [`row_reduce`]).
#[cube]
pub fn row_max(shared: &mut SharedMemory<f32>, value: f32, #[comptime] units: u32) -> f32 {
    row_reduce(shared, value, units, true)
}
