//! Symmetric positive-definite banded matrices with an in-place Cholesky factorisation: the O(N)
//! direct solve of the rod's equilibrium (a chain couples each node only to its two neighbours on
//! either side, so the Hessian has a half-bandwidth of 8 scalars for 3 DOF per node).

/// Half-bandwidth of the rod Hessian (two neighbouring nodes, 3 DOF each, minus one).
pub const HALF_BAND: usize = 8;
const W: usize = HALF_BAND + 1;

/// Lower band storage: `data[i * W + k]` holds A(i, i - k).
#[derive(Debug, Clone, Default)]
pub struct BandMatrix {
    n: usize,
    data: Vec<f64>,
}

impl BandMatrix {
    /// Resizes to `n × n` and zeroes.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.data.clear();
        self.data.resize(n * W, 0.0);
    }

    /// Adds `v` to A(i, j) for |i − j| ≤ HALF_BAND (the symmetric partner is implied).
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        let k = r - c;
        debug_assert!(k <= HALF_BAND && r < self.n);
        if let Some(a) = self.data.get_mut(r * W + k) {
            *a += v;
        }
    }

    /// Adds `s · I₃` to the 3×3 block of nodes (a, b).
    #[inline]
    pub fn add_block_scaled_identity(&mut self, a: usize, b: usize, s: f64) {
        for d in 0..3 {
            if a == b || 3 * a + d >= 3 * b + d {
                self.add(3 * a + d, 3 * b + d, s);
            } else {
                self.add(3 * b + d, 3 * a + d, s);
            }
        }
    }

    /// Adds a full 3×3 block `m` (row-major, symmetric when a == b) to nodes (a, b), a ≥ b.
    #[inline]
    pub fn add_block(&mut self, a: usize, b: usize, m: &[[f64; 3]; 3]) {
        for (r, row) in m.iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                let (i, j) = (3 * a + r, 3 * b + c);
                if i >= j {
                    self.add(i, j, v);
                }
            }
        }
    }

    /// Factorises `a + shift · I` into `self` (A = L Lᵀ, `a` untouched, so a failed factorisation
    /// can be retried with a larger shift without a copy); returns `false` if it is not positive
    /// definite.
    ///
    /// Row slices instead of indexed loads: the same operations in the same order as the textbook
    /// loop (so the same bits), without a bounds check per multiply-add.
    pub fn factor(&mut self, a: &BandMatrix, shift: f64) -> bool {
        let n = a.n;
        self.n = n;
        self.data.resize(n * W, 0.0);
        if a.data.len() < n * W {
            return false;
        }
        for (i, a_row) in a.data.chunks_exact(W).enumerate().take(n) {
            let j0 = i.saturating_sub(HALF_BAND);
            let (done, rest) = self.data.split_at_mut(i * W);
            let Some(row_i) = rest.get_mut(..W) else {
                return false;
            };
            for j in j0..=i {
                // Terms k in k0..j: L(i, k) = row_i[i - k], L(j, k) = row_j[j - k], k ascending.
                let k0 = j0.max(j.saturating_sub(HALF_BAND));
                let mut sum = a_row.get(i - j).copied().unwrap_or(0.0);
                if j == i {
                    sum += shift;
                    if let Some(li) = row_i.get(1..=i - k0) {
                        for &l in li.iter().rev() {
                            sum -= l * l;
                        }
                    }
                    if sum <= 0.0 || !sum.is_finite() {
                        return false;
                    }
                    if let Some(d) = row_i.first_mut() {
                        *d = sum.sqrt();
                    }
                } else {
                    let Some(row_j) = done.get(j * W..j * W + W) else {
                        return false;
                    };
                    let terms = (row_i.get(i - j + 1..=i - k0), row_j.get(1..=j - k0));
                    if let (Some(li), Some(lj)) = terms {
                        for (&x, &y) in li.iter().rev().zip(lj.iter().rev()) {
                            sum -= x * y;
                        }
                    }
                    let d = row_j.first().copied().unwrap_or(1.0);
                    if let Some(v) = row_i.get_mut(i - j) {
                        *v = sum / d;
                    }
                }
            }
        }
        true
    }

    /// Solves L Lᵀ x = b in place after [`Self::factor`], for two right-hand sides at once
    /// (one pass over the factor; each vector sees the same operations as a single solve).
    // Indexing: `b` and `c` have at least `n` entries (checked on entry) and `i < n`.
    #[allow(clippy::indexing_slicing)]
    pub fn solve2_in_place(&self, b: &mut [f64], c: &mut [f64]) {
        let n = self.n;
        if b.len() < n || c.len() < n || self.data.len() < n * W {
            return;
        }
        let rows = self.data.chunks_exact(W);
        // Forward: L z = b. Row i's band holds L(i, i - k) at k; terms k = i - lo .. 1 in order
        // of ascending column.
        for (i, row) in rows.clone().enumerate().take(n) {
            let lo = i.saturating_sub(HALF_BAND);
            let (mut s, mut t) = (b[i], c[i]);
            if let (Some(l), Some(bp), Some(cp)) = (row.get(1..=i - lo), b.get(lo..i), c.get(lo..i))
            {
                for ((&lk, &bk), &ck) in l.iter().rev().zip(bp).zip(cp) {
                    s -= lk * bk;
                    t -= lk * ck;
                }
            }
            let d = row.first().copied().unwrap_or(1.0);
            b[i] = s / d;
            c[i] = t / d;
        }
        // Backward: Lᵀ x = z. Column i of L below the diagonal is L(k, i) = data[k * W + (k - i)].
        for i in (0..n).rev() {
            let hi = n.min(i + HALF_BAND + 1);
            let (mut s, mut t) = (b[i], c[i]);
            for k in (i + 1)..hi {
                let l = self.data.get(k * W + (k - i)).copied().unwrap_or(0.0);
                let (bk, ck) = (
                    b.get(k).copied().unwrap_or(0.0),
                    c.get(k).copied().unwrap_or(0.0),
                );
                s -= l * bk;
                t -= l * ck;
            }
            let d = self.data.get(i * W).copied().unwrap_or(1.0);
            b[i] = s / d;
            c[i] = t / d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_banded_spd_system() {
        let n = 30;
        let mut m = BandMatrix::default();
        m.reset(n);
        let mut dense = vec![vec![0.0; n]; n];
        for i in 0..n {
            for k in 0..=HALF_BAND.min(i) {
                let v = if k == 0 { 20.0 } else { 1.0 / (k as f64 + 1.0) };
                m.add(i, i - k, v);
                dense[i][i - k] = v;
                dense[i - k][i] = v;
            }
        }
        let x_true: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut b: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| dense[i][j] * x_true[j]).sum())
            .collect();
        let mut c: Vec<f64> = b.iter().map(|v| 2.0 * v).collect();
        let mut l = BandMatrix::default();
        assert!(l.factor(&m, 0.0));
        l.solve2_in_place(&mut b, &mut c);
        for i in 0..n {
            assert!((b[i] - x_true[i]).abs() < 1e-10);
            assert!((c[i] - 2.0 * x_true[i]).abs() < 1e-10);
        }
    }
}
