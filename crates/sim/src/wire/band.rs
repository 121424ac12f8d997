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

    /// Adds `s` to every diagonal entry (a Levenberg–Marquardt shift).
    pub fn add_diagonal(&mut self, s: f64) {
        // `data` has `n * W` entries: every W-th is a diagonal one.
        for d in self.data.iter_mut().step_by(W) {
            *d += s;
        }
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

    /// Factorises in place (A = L Lᵀ); returns `false` if the matrix is not positive definite.
    // Indexing: `data` has `n * W` entries and every offset is `row * W + (row - col)` with
    // `row < n` and `row - col <= HALF_BAND < W`; the solver's per-step factorisation.
    #[allow(clippy::indexing_slicing)]
    pub fn cholesky(&mut self) -> bool {
        let n = self.n;
        for i in 0..n {
            let j0 = i.saturating_sub(HALF_BAND);
            for j in j0..=i {
                let mut sum = self.data[i * W + (i - j)];
                let k0 = j0.max(j.saturating_sub(HALF_BAND));
                for k in k0..j {
                    sum -= self.data[i * W + (i - k)] * self.data[j * W + (j - k)];
                }
                if i == j {
                    if sum <= 0.0 || !sum.is_finite() {
                        return false;
                    }
                    self.data[i * W] = sum.sqrt();
                } else {
                    self.data[i * W + (i - j)] = sum / self.data[j * W];
                }
            }
        }
        true
    }

    /// Solves L Lᵀ x = b in place after [`Self::cholesky`].
    // Indexing: as in `cholesky`; `b` has `n` entries (checked on entry).
    #[allow(clippy::needless_range_loop)] // banded index arithmetic reads clearer as ranges
    #[allow(clippy::indexing_slicing)]
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let n = self.n;
        if b.len() < n || self.data.len() < n * W {
            return;
        }
        for i in 0..n {
            let mut s = b[i];
            for k in i.saturating_sub(HALF_BAND)..i {
                s -= self.data[i * W + (i - k)] * b[k];
            }
            b[i] = s / self.data[i * W];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in (i + 1)..n.min(i + HALF_BAND + 1) {
                s -= self.data[k * W + (k - i)] * b[k];
            }
            b[i] = s / self.data[i * W];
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
        assert!(m.cholesky());
        m.solve_in_place(&mut b);
        for i in 0..n {
            assert!((b[i] - x_true[i]).abs() < 1e-10);
        }
    }
}
