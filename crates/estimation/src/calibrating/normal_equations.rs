//! The normal equations of one measurement of the correction, block by block.

use std::ops::Range;

use nalgebra::{DMatrix, DVector, Matrix6, Matrix6xX, Vector6};

/// Adds a measurement's normal equations at r = log(H C⁻¹), r(θ + δ) ≈ r - J δ: Jᵀ W J to
/// `matrix` and Jᵀ g to `rhs` (g = W r + b). Only the first `blocks` 6-column blocks of
/// `jac` are nonzero, and its columns `tail` after the twists' (the compliances', and the
/// slip's for a measurement before it); block by block, each off-diagonal block of the
/// symmetric Jᵀ W J is computed once (a general GEMM of the whole 6 x 6N Jacobian computed
/// both), the weighted blocks W Jⱼ kept in `weighted`.
#[allow(clippy::too_many_arguments)]
pub(super) fn add_normal_equations(
    jac: &Matrix6xX<f64>,
    blocks: usize,
    tail: Range<usize>,
    w: &Matrix6<f64>,
    g: &Vector6<f64>,
    weighted: &mut Matrix6xX<f64>,
    matrix: &mut DMatrix<f64>,
    rhs: &mut DVector<f64>,
) {
    for j in 0..blocks {
        let wj = w * jac.fixed_view::<6, 6>(0, 6 * j);
        weighted.fixed_view_mut::<6, 6>(0, 6 * j).copy_from(&wj);
        let mut r = rhs.fixed_rows_mut::<6>(6 * j);
        r += jac.fixed_view::<6, 6>(0, 6 * j).tr_mul(g);
    }
    for j in 0..blocks {
        let wj = weighted.fixed_view::<6, 6>(0, 6 * j);
        for i in 0..=j {
            let block = jac.fixed_view::<6, 6>(0, 6 * i).tr_mul(&wj);
            let mut m = matrix.fixed_view_mut::<6, 6>(6 * i, 6 * j);
            m += block;
            if i != j {
                let mut m = matrix.fixed_view_mut::<6, 6>(6 * j, 6 * i);
                m += block.transpose();
            }
        }
    }
    let (c0, n) = (tail.start, tail.len());
    if n == 0 {
        return;
    }
    let jc = jac.columns(c0, n);
    let mut wc = weighted.columns_mut(c0, n);
    wc.gemm(1.0, w, &jc, 0.0);
    rhs.rows_mut(c0, n).gemv_tr(1.0, &jc, g, 1.0);
    for i in 0..blocks {
        let ji = jac.fixed_view::<6, 6>(0, 6 * i);
        // Jᵢᵀ W J_c and its transpose (W J_c)ᵀ Jᵢ, W symmetric.
        matrix
            .view_mut((6 * i, c0), (6, n))
            .gemm_tr(1.0, &ji, &wc, 1.0);
        matrix
            .view_mut((c0, 6 * i), (n, 6))
            .gemm_tr(1.0, &wc, &ji, 1.0);
    }
    matrix
        .view_mut((c0, c0), (n, n))
        .gemm_tr(1.0, &jc, &wc, 1.0);
}
