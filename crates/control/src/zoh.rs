//! Zero-order-hold discretisation of continuous LTI systems `ẋ = A x + b u`:
//! `Φ = exp(A T)`, `Γ = ∫₀ᵀ exp(A t) dt b` (3.26, 4.5), both read off the matrix exponential
//! of the augmented matrix `[[A, b], [0, 0]] T` (nalgebra's `exp`: scaling and squaring
//! with a Padé approximant).

use nalgebra::{DMatrix, SMatrix, SVector};

/// A discretised single-input LTI system of order `N`: `x_{k+1} = Φ x_k + Γ u_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteLti<const N: usize> {
    /// Φ = exp(A T).
    pub phi: SMatrix<f64, N, N>,
    /// Γ = ∫ exp(A t) dt b.
    pub gamma: SVector<f64, N>,
    /// The continuous A, kept to evaluate ẋ = A x + b u.
    pub a: SMatrix<f64, N, N>,
    /// The continuous b.
    pub b: SVector<f64, N>,
    /// Sample time T (s).
    pub dt: f64,
}

impl<const N: usize> DiscreteLti<N> {
    /// Discretises `ẋ = A x + b u` by zero-order hold with sample time `dt`.
    pub fn zero_order_hold(a: SMatrix<f64, N, N>, b: SVector<f64, N>, dt: f64) -> Self {
        let mut aug = DMatrix::zeros(N + 1, N + 1);
        aug.view_mut((0, 0), (N, N)).copy_from(&(a * dt));
        aug.view_mut((0, N), (N, 1)).copy_from(&(b * dt));
        let e = aug.exp();
        let phi = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, j)]);
        let gamma = SVector::<f64, N>::from_fn(|i, _| e[(i, N)]);
        Self {
            phi,
            gamma,
            a,
            b,
            dt,
        }
    }

    /// The companion form of `x⁽ᴺ⁾ = b₀ (u - x) - b₁ ẋ - ... - b_{N-1} x⁽ᴺ⁻¹⁾` (unit DC gain),
    /// coefficients `[b₀, ..., b_{N-1}]` as in (3.23) and (4.4).
    pub fn low_pass(coefficients: [f64; N], dt: f64) -> Self {
        let mut a = SMatrix::<f64, N, N>::zeros();
        for i in 0..N - 1 {
            a[(i, i + 1)] = 1.0;
        }
        for j in 0..N {
            a[(N - 1, j)] = -coefficients[j];
        }
        let mut b = SVector::<f64, N>::zeros();
        b[N - 1] = coefficients[0];
        Self::zero_order_hold(a, b, dt)
    }

    /// One step: `Φ x + Γ u`.
    #[inline]
    pub fn step(&self, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
        self.phi * x + self.gamma * u
    }

    /// The continuous derivative `A x + b u` at a state.
    #[inline]
    pub fn derivative(&self, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
        self.a * x + self.b * u
    }
}
