//! scipy's `Rotation.from_matrix(m).as_quat()` (scalar last, not canonicalised): MetaWorld
//! observes object orientations that way.

/// Quaternion `[x, y, z, w]` of a row-major 3x3 rotation matrix, scipy's algorithm.
pub fn from_matrix(m: &[f64; 9]) -> [f64; 4] {
    let at = |i: usize, j: usize| m[3 * i + j];
    let decision = [at(0, 0), at(1, 1), at(2, 2), at(0, 0) + at(1, 1) + at(2, 2)];
    let mut choice = 0;
    for (i, d) in decision.iter().enumerate() {
        if *d > decision[choice] {
            choice = i;
        }
    }
    let mut q = [0.0f64; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - decision[3] + 2.0 * at(i, i);
        q[j] = at(j, i) + at(i, j);
        q[k] = at(k, i) + at(i, k);
        q[3] = at(k, j) - at(j, k);
    } else {
        q[0] = at(2, 1) - at(1, 2);
        q[1] = at(0, 2) - at(2, 0);
        q[2] = at(1, 0) - at(0, 1);
        q[3] = 1.0 + decision[3];
    }
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}
