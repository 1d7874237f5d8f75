#![allow(dead_code)]
use rand::{RngExt, SeedableRng};
use scanservo_kinematics::Model;

pub fn rng(seed: u64) -> rand::rngs::Xoshiro256PlusPlus {
    rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// A random configuration inside 90 % of the joint limits.
pub fn random_q(model: &Model, rng: &mut impl rand::Rng) -> Vec<f64> {
    model
        .joints()
        .iter()
        .map(|j| {
            let (lo, hi) = if j.lower.is_finite() {
                (j.lower * 0.9, j.upper * 0.9)
            } else {
                (-3.0, 3.0)
            };
            rng.random_range(lo..hi)
        })
        .collect()
}

pub fn random_vec(n: usize, scale: f64, rng: &mut impl rand::Rng) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}
