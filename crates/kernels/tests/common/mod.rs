//! A seeded generator of test values, shared by the kernel tests.
#![allow(dead_code)] // each test binary uses part of it

/// A linear congruential generator of values in [-1, 1).
pub struct Lcg(pub u64);

impl Lcg {
    /// The next value in [-1, 1).
    pub fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    /// `n` values in [-1, 1).
    pub fn vec(&mut self, n: usize) -> Vec<f32> {
        self.scaled(n, 1.0)
    }

    /// `n` values in [-scale, scale).
    pub fn scaled(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| scale * self.next()).collect()
    }

    /// A value in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next() + 1.0) * 0.5 * n as f32) as usize).min(n - 1)
    }
}
