//! A small deterministic RNG (SplitMix64) so that results depend only on seeds, never on threads.

/// SplitMix64: fast, tiny state, good enough for simulation noise and randomisation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// A generator whose internal state is exactly `state` (no seed mixing).
    pub fn from_state(state: u64) -> Self {
        Self(state)
    }
    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// `x` scaled by a uniform factor in `[1 - frac, 1 + frac)`.
    pub fn scale(&mut self, x: f64, frac: f64) -> f64 {
        x * self.range(1.0 - frac, 1.0 + frac)
    }
    /// `x` plus a uniform offset in `[-amp, amp)`.
    pub fn offset(&mut self, x: f64, amp: f64) -> f64 {
        x + self.range(-amp, amp)
    }
    /// A vector with components uniform in `[-amp, amp)`.
    pub fn vector(&mut self, amp: f64) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(
            self.range(-amp, amp),
            self.range(-amp, amp),
            self.range(-amp, amp),
        )
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Uniform index in 0..n (n > 0).
    pub fn index(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n.saturating_sub(1))
    }
}
