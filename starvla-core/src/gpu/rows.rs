//! What the row kernels share (norms, softmax): one cube per row of a contiguous `[rows, width]`
//! buffer, its units striding over the row, and sums and maxima over the cube in shared memory.
//! A tree in shared memory rather than plane (warp) operations, so the same kernels run on every
//! wgpu adapter, Mesa's lavapipe (the tests) included.

use burn_cubecl::cubecl;
use burn_cubecl::cubecl::prelude::*;

/// Units per cube for a row of `width` elements: a power of two from 32 to 256.
pub fn cube_size_for(width: usize) -> u32 {
    (width.next_power_of_two() as u32).clamp(32, 256)
}

/// At most this many cubes along x (wgpu's limit per dimension); more rows go along y.
const MAX_X: usize = 65_535;

/// One cube per row: `rows` cubes over x, then y.
pub fn row_count(rows: usize) -> CubeCount {
    let x = rows.clamp(1, MAX_X);
    CubeCount::new_2d(x as u32, rows.div_ceil(x).max(1) as u32)
}

/// The row this cube works on (see [`row_count`]).
#[cube]
pub fn row_index() -> usize {
    (CUBE_POS_Y * CUBE_COUNT_X + CUBE_POS_X) as usize
}

/// The sum of `value` over the cube's `cube_size` units; every unit gets it.
#[cube]
pub fn cube_sum(shared: &mut SharedMemory<f32>, value: f32, #[comptime] cube_size: u32) -> f32 {
    let unit = UNIT_POS as usize;
    shared[unit] = value;
    sync_cube();
    let mut active = (cube_size / 2).runtime();
    while active > 0 {
        if UNIT_POS < active {
            let other = shared[unit + active as usize];
            shared[unit] += other;
        }
        sync_cube();
        active /= 2;
    }
    let total = shared[0];
    // The next reduction may write the memory again only once every unit has read it.
    sync_cube();
    total
}

/// The maximum of `value` over the cube's units; every unit gets it.
#[cube]
pub fn cube_max(shared: &mut SharedMemory<f32>, value: f32, #[comptime] cube_size: u32) -> f32 {
    let unit = UNIT_POS as usize;
    shared[unit] = value;
    sync_cube();
    let mut active = (cube_size / 2).runtime();
    while active > 0 {
        if UNIT_POS < active {
            let other = shared[unit + active as usize];
            shared[unit] = f32::max(shared[unit], other);
        }
        sync_cube();
        active /= 2;
    }
    let total = shared[0];
    sync_cube();
    total
}
