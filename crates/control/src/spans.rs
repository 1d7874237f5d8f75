//! A square linear system whose rows each keep their nonzeros in one span of columns (the
//! spline's banded rows and its end conditions), solved by Gaussian elimination with
//! partial pivoting in O(n · span) instead of a dense LU's O(n³).
//!
//! The pivots and every floating-point operation are those of a dense LU with partial
//! pivoting (nalgebra's `LU`: the first row of largest magnitude pivots, the multipliers
//! scale by the pivot's reciprocal, the triangular solves run in the same order): the
//! entries a dense LU would compute outside the spans are exact zeros and change nothing.
//! A course solved here is the course the dense solve gave, to the bit.

use nalgebra::Vector3;

/// One row: its values in columns `start .. start + values.len()`, zero elsewhere.
#[derive(Debug, Clone)]
pub(crate) struct SpanRow {
    start: usize,
    values: Vec<f64>,
}

impl SpanRow {
    /// A row with `values` in columns `start ..`.
    pub(crate) fn new(start: usize, values: Vec<f64>) -> Self {
        Self { start, values }
    }

    fn end(&self) -> usize {
        self.start + self.values.len()
    }

    fn get(&self, col: usize) -> f64 {
        if col >= self.start && col < self.end() {
            self.values[col - self.start]
        } else {
            0.0
        }
    }

    /// Extends the span to `end` with zeros.
    fn reach(&mut self, end: usize) {
        if end > self.end() {
            self.values.resize(end - self.start, 0.0);
        }
    }
}

/// Solves `A x = b` for the rows of `A` and the right-hand sides `b` (one per row); None if
/// `A` is singular.
pub(crate) fn solve(mut rows: Vec<SpanRow>, b: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
    let n = rows.len();
    debug_assert_eq!(b.len(), n);
    // at[pos]: the row (by its index in `rows`) at position pos after the swaps so far.
    let mut at: Vec<usize> = (0..n).collect();
    let mut pos: Vec<usize> = (0..n).collect();
    // active[c]: the rows not yet pivoted whose first column still to eliminate is c.
    let mut active: Vec<Vec<usize>> = vec![Vec::new(); n + 1];
    for (r, row) in rows.iter().enumerate() {
        if row.values.is_empty() || row.end() > n {
            return None;
        }
        active[row.start].push(r);
    }
    for i in 0..n {
        let mut candidates = std::mem::take(&mut active[i]);
        candidates.sort_unstable_by_key(|&r| pos[r]);
        // The first candidate of largest magnitude, in position order, as a dense LU picks.
        let mut pivot = None;
        let mut largest = 0.0;
        for &r in &candidates {
            let v = rows[r].get(i).abs();
            if v > largest {
                (largest, pivot) = (v, Some(r));
            }
        }
        let pivot = pivot?;
        let displaced = at[i];
        at.swap(i, pos[pivot]);
        pos.swap(displaced, pivot);
        let inv_diag = 1.0 / rows[pivot].get(i);
        let pivot_row = rows[pivot].clone();
        for &r in candidates.iter().filter(|&&r| r != pivot) {
            let row = &mut rows[r];
            row.reach(pivot_row.end().max(i + 2).min(n));
            let l = row.values[i - row.start] * inv_diag;
            row.values[i - row.start] = l;
            for k in i + 1..pivot_row.end() {
                let y = &mut row.values[k - row.start];
                *y += -pivot_row.values[k - pivot_row.start] * l;
            }
            if i + 1 < n {
                active[i + 1].push(r);
            }
        }
    }
    substitute(&rows, &at, b)
}

/// The triangular solves on the factored rows at their final positions `at`: forward with
/// the unit lower factor, then back with the upper one, each in the dense solve's order.
fn substitute(rows: &[SpanRow], at: &[usize], b: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
    let n = rows.len();
    let mut x: Vec<Vector3<f64>> = at.iter().map(|&r| b[r]).collect();
    for j in 0..n {
        let row = &rows[at[j]];
        for c in row.start..j {
            let (l, xc) = (row.values[c - row.start], x[c]);
            x[j] += -xc * l;
        }
    }
    for i in (0..n).rev() {
        let row = &rows[at[i]];
        for c in (i + 1..row.end()).rev() {
            let (u, xc) = (row.values[c - row.start], x[c]);
            x[i] += -xc * u;
        }
        let diag = row.get(i);
        if diag == 0.0 {
            return None;
        }
        x[i] /= diag;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A small deterministic generator, so the test needs no dependency.
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Random banded rows with a few long rows at the bottom, as the spline's end
    /// conditions are.
    fn system(n: usize, seed: u64) -> (Vec<SpanRow>, Vec<Vector3<f64>>) {
        let mut s = seed;
        let mut rows = Vec::new();
        for i in 0..n {
            let (start, end) = if i + 4 >= n {
                let start = if i % 2 == 0 { 0 } else { n.saturating_sub(7) };
                (start, (start + 7).min(n))
            } else {
                (i.saturating_sub(2), (i + 3).min(n))
            };
            rows.push(SpanRow::new(
                start,
                (start..end).map(|_| lcg(&mut s)).collect(),
            ));
        }
        let b = (0..n)
            .map(|_| Vector3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)))
            .collect();
        (rows, b)
    }

    #[test]
    fn the_same_bits_as_a_dense_lu() {
        let mut solved = 0;
        for n in [5, 8, 13, 40, 97] {
            for seed in 0..20 {
                let (rows, b) = system(n, seed);
                let mut a = DMatrix::zeros(n, n);
                let mut rhs = DMatrix::zeros(n, 3);
                for (i, row) in rows.iter().enumerate() {
                    for c in row.start..row.end() {
                        a[(i, c)] = row.get(c);
                    }
                    for k in 0..3 {
                        rhs[(i, k)] = b[i][k];
                    }
                }
                let dense = a.lu().solve(&rhs);
                let ours = solve(rows, &b);
                let (dense, ours) = match (dense, ours) {
                    (Some(dense), Some(ours)) => (dense, ours),
                    (None, None) => continue,
                    (d, o) => panic!(
                        "n {n} seed {seed}: dense solved {}, ours {}",
                        d.is_some(),
                        o.is_some()
                    ),
                };
                solved += 1;
                for (i, x) in ours.iter().enumerate() {
                    for k in 0..3 {
                        assert_eq!(
                            x[k].to_bits(),
                            dense[(i, k)].to_bits(),
                            "n {n} seed {seed} row {i}"
                        );
                    }
                }
            }
        }
        assert!(solved > 80, "only {solved} of 100 systems solved");
    }

    #[test]
    fn a_singular_system_is_refused() {
        let rows = vec![
            SpanRow::new(0, vec![1.0, 2.0]),
            SpanRow::new(0, vec![2.0, 4.0]),
        ];
        assert!(solve(rows, &[Vector3::zeros(), Vector3::zeros()]).is_none());
    }
}
