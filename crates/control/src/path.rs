//! A path on the workpiece surface (§4.1.1): a uniform quintic B-spline (C⁴) interpolating
//! sample points and their surface normals, reparametrised by arc length, and the contact
//! frame (4.1) with its first and second derivatives along the path.

use nalgebra::{Matrix3, Point3, Vector3};

use crate::error::{ControlError, Result};
use crate::jet::Jet3;
use crate::spans::{self, SpanRow};

/// Samples of margin before and after a course built by [`Path::on_surface`].
const MARGIN: usize = 3;

/// Binomial coefficients C(6, k).
const C6: [f64; 7] = [1.0, 6.0, 15.0, 20.0, 15.0, 6.0, 1.0];

/// Course points and their surface normals, as `Path::on_surface` marches them.
type PointsAndNormals = (Vec<Point3<f64>>, Vec<Vector3<f64>>);

/// m-th derivative (m = 0..=5) of the centred uniform quintic B-spline (support [-3, 3]) at
/// `t`, from its truncated-power form `(1/120) Σ (-1)ᵏ C(6,k) (t + 3 - k)₊⁵`; right-continuous.
fn bspline5(t: f64, m: usize) -> f64 {
    let falling = [1.0, 5.0, 20.0, 60.0, 120.0, 120.0][m];
    let mut s = 0.0;
    for (k, c) in C6.iter().enumerate() {
        let x = t + 3.0 - k as f64;
        if x > 0.0 || (m == 5 && x == 0.0) {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            s += sign * c * falling * x.powi(5 - m as i32);
        }
    }
    s / 120.0
}

/// A uniform quintic spline through `values[i]` at parameter `i`, stored as Taylor
/// coefficients per segment for Horner evaluation.
#[derive(Debug, Clone)]
struct Spline3 {
    /// Per segment i: coefficients a₀..a₅ of s(i + u) = Σ aₘ uᵐ.
    segments: Vec<[Vector3<f64>; 6]>,
}

/// How a spline ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ends {
    /// Third and fourth derivative zero at the end knots.
    Natural,
    /// No jump of the fifth derivative at the second and third knot from each end: the
    /// first and last three segments are one quintic each, so the spline reproduces any
    /// quintic and its ends are as accurate as its middle (at least 6 values).
    NotAKnot,
}

impl Spline3 {
    /// Interpolates the values with the end conditions `ends`.
    fn interpolate(values: &[Vector3<f64>], ends: Ends) -> Result<Self> {
        let n = values.len();
        // Unknowns: the control points c_{-2} .. c_{n+1}, at columns 0 .. n + 4. Rows: one
        // interpolation condition per value (a band of five), then the four end conditions.
        let col = |j: i64| (j + 2) as usize;
        let mut rows = Vec::with_capacity(n + 4);
        for i in 0..n as i64 {
            let band = (i - 2..=i + 2)
                .map(|j| bspline5((i - j) as f64, 0))
                .collect();
            rows.push(SpanRow::new(col(i - 2), band));
        }
        match ends {
            Ends::Natural => {
                let conditions = [(0i64, 3usize), (0, 4), (n as i64 - 1, 3), (n as i64 - 1, 4)];
                for (knot, m) in conditions {
                    let js = (knot - 3).max(-2)..=(knot + 3).min(n as i64 + 1);
                    let first = col(*js.start());
                    rows.push(SpanRow::new(
                        first,
                        js.map(|j| bspline5((knot - j) as f64, m)).collect(),
                    ));
                }
            }
            Ends::NotAKnot => {
                // The fifth derivative of the B-spline centred at j jumps at knot i by
                // (-1)^(i-j+3) C(6, i-j+3).
                let n = n as i64;
                for knot in [1, 2, n - 3, n - 2] {
                    let jump = (knot - 3..=knot + 3)
                        .map(|j| {
                            let k = (knot - j + 3) as usize;
                            if k.is_multiple_of(2) { C6[k] } else { -C6[k] }
                        })
                        .collect();
                    rows.push(SpanRow::new(col(knot - 3), jump));
                }
            }
        }
        let mut rhs = values.to_vec();
        rhs.extend([Vector3::zeros(); 4]);
        let c = spans::solve(rows, &rhs)
            .ok_or(ControlError::Path("the spline system is singular".into()))?;
        let mut segments = Vec::with_capacity(n - 1);
        let factorial = [1.0, 1.0, 2.0, 6.0, 24.0, 120.0];
        for i in 0..n as i64 - 1 {
            let mut seg = [Vector3::zeros(); 6];
            for (m, coeff) in seg.iter_mut().enumerate() {
                for j in i - 2..=i + 3 {
                    let w = bspline5((i - j) as f64, m) / factorial[m];
                    *coeff += c[col(j)] * w;
                }
            }
            segments.push(seg);
        }
        Ok(Self { segments })
    }

    fn segments(&self) -> usize {
        self.segments.len()
    }

    /// Segment and local parameter of t ∈ [0, segments].
    #[inline]
    fn locate(&self, t: f64) -> (&[Vector3<f64>; 6], f64) {
        // `as` truncates toward zero and sends negatives and NaN to 0: floor for t >= 0
        // without the libm call `f64::floor` is on baseline x86-64.
        let i = (t as usize).min(self.segments.len() - 1);
        (&self.segments[i], t - i as f64)
    }

    /// First derivative at t (the arc-length integrand and the Newton slope need no more).
    #[inline]
    fn eval_d1(&self, t: f64) -> Vector3<f64> {
        let (a, u) = self.locate(t);
        a[1] + (a[2] * 2.0 + (a[3] * 3.0 + (a[4] * 4.0 + a[5] * 5.0 * u) * u) * u) * u
    }

    /// Value and derivatives 1..=3 at parameter t ∈ [0, segments].
    #[inline]
    fn eval(&self, t: f64) -> [Vector3<f64>; 4] {
        let (a, u) = self.locate(t);
        let p = a[0] + (a[1] + (a[2] + (a[3] + (a[4] + a[5] * u) * u) * u) * u) * u;
        let d1 = self.eval_d1(t);
        let d2 = a[2] * 2.0 + (a[3] * 6.0 + (a[4] * 12.0 + a[5] * 20.0 * u) * u) * u;
        let d3 = a[3] * 6.0 + (a[4] * 24.0 + a[5] * 60.0 * u) * u;
        [p, d1, d2, d3]
    }
}

/// Arc-length table entries per spline segment.
const SUB: usize = 8;

/// 4-point Gauss-Legendre nodes and weights on [-1, 1], for the Newton step's length of a
/// part of one table interval (exact for degree 7; with it the arc-length test on uneven
/// samples still holds to 1e-13 m).
const GAUSS4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_86),
    (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_86),
];

/// 8-point Gauss-Legendre nodes and weights on [-1, 1], for the arc-length table.
const GAUSS: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
];

/// The contact frame K at one arc length and its derivatives with respect to the arc
/// length p (4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathFrame {
    /// π(p): position in O.
    pub position: Vector3<f64>,
    /// ∂π/∂p: unit tangent (the x axis with [`Heading::Tangent`]).
    pub d_position: Vector3<f64>,
    /// ∂²π/∂p².
    pub dd_position: Vector3<f64>,
    /// ∂³π/∂p³.
    pub ddd_position: Vector3<f64>,
    /// Orientation [x, y, z]: x along the path (or the fixed heading), z the outward normal
    /// (orthogonalised), y = z × x.
    pub rotation: Matrix3<f64>,
    /// ∂R/∂p.
    pub d_rotation: Matrix3<f64>,
    /// ∂²R/∂p².
    pub dd_rotation: Matrix3<f64>,
    /// ω_p with ∂R/∂p = `[ω_p]× R` (rad/m).
    pub omega: Vector3<f64>,
    /// ∂ω_p/∂p (rad/m²).
    pub d_omega: Vector3<f64>,
}

/// An arc-length parametrised path on a surface.
#[derive(Debug, Clone)]
pub struct Path {
    position: Spline3,
    normal: Spline3,
    /// Arc length at `t = k / SUB` for k = 0 ..= SUB * segments (the knots are every SUB-th).
    cumulative: Vec<f64>,
    /// Arc length of the spline at path parameter 0 (margin samples before the start).
    origin: f64,
    /// Where the contact frame's x axis points.
    heading: Heading,
}

/// Where the contact frame's x axis points along a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Heading {
    /// Along the path's tangent (4.1): seams, where the tool turns with the course.
    Tangent,
    /// A fixed direction in O, projected onto the surface's tangent plane: rasters, where
    /// following the tangent would turn the tool half a turn at every pass end.
    Fixed(Vector3<f64>),
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

impl Path {
    /// A path through `points` (in O, at least 4, distinct, in order) with the outward
    /// surface normals `normals` at them. The spline's "natural" ends (third and fourth
    /// derivative zero) are less accurate over the first and last two samples; give a few
    /// samples of margin there ([`Path::on_surface`] does).
    pub fn new(points: &[Point3<f64>], normals: &[Vector3<f64>]) -> Result<Self> {
        Self::interpolating(points, normals, Ends::Natural)
    }

    /// As [`Path::new`] with "not-a-knot" ends: the first and last three spline segments
    /// are one quintic each, so the ends are as accurate as the middle and need no margin
    /// (a curve through waypoints, whose ends are the course's). At least 6 points.
    pub fn through(points: &[Point3<f64>], normals: &[Vector3<f64>]) -> Result<Self> {
        Self::interpolating(points, normals, Ends::NotAKnot)
    }

    fn interpolating(points: &[Point3<f64>], normals: &[Vector3<f64>], ends: Ends) -> Result<Self> {
        let least = if ends == Ends::Natural { 4 } else { 6 };
        if points.len() < least || points.len() != normals.len() {
            return Err(ControlError::Path(format!(
                "need at least {least} points with one normal each, got {} points and {} normals",
                points.len(),
                normals.len()
            )));
        }
        if let Some(i) = points
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(ControlError::Path(format!("point {i} is not finite")));
        }
        if let Some(i) = normals
            .iter()
            .position(|n| !(n.norm() > 1e-9 && n.iter().all(|c| c.is_finite())))
        {
            return Err(ControlError::Path(format!(
                "normal {i} is zero or not finite"
            )));
        }
        if let Some(i) = points.windows(2).position(|w| (w[1] - w[0]).norm() < 1e-9) {
            return Err(ControlError::Path(format!(
                "points {i} and {} coincide",
                i + 1
            )));
        }
        let coords: Vec<Vector3<f64>> = points.iter().map(|p| p.coords).collect();
        let position = Spline3::interpolate(&coords, ends)?;
        let units: Vec<Vector3<f64>> = normals.iter().map(|n| n.normalize()).collect();
        let normal = Spline3::interpolate(&units, ends)?;
        let mut cumulative = vec![0.0];
        for k in 0..position.segments() * SUB {
            let (a, b) = (k as f64 / SUB as f64, (k + 1) as f64 / SUB as f64);
            cumulative.push(cumulative[k] + segment_length(&position, a, b, &GAUSS));
        }
        Ok(Self {
            position,
            normal,
            cumulative,
            origin: 0.0,
            heading: Heading::Tangent,
        })
    }

    /// As [`Path::new`], the path starting at sample `margin` and the last `margin` samples
    /// past its end: samples of margin keep the spline's end effects off the course.
    pub fn with_margin(
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        margin: usize,
    ) -> Result<Self> {
        Self::margined(points, normals, margin, Ends::Natural)
    }

    /// As [`Path::with_margin`] with the not-a-knot ends of [`Path::through`]: a smooth
    /// continuation of the course as margin then leaves no end effect on it to speak of.
    pub fn through_with_margin(
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        margin: usize,
    ) -> Result<Self> {
        Self::margined(points, normals, margin, Ends::NotAKnot)
    }

    fn margined(
        points: &[Point3<f64>],
        normals: &[Vector3<f64>],
        margin: usize,
        ends: Ends,
    ) -> Result<Self> {
        if points.len() < 2 * margin + 2 {
            return Err(ControlError::Path(format!(
                "{} points leave no course between {margin} samples of margin at each end",
                points.len()
            )));
        }
        let mut path = Self::interpolating(points, normals, ends)?;
        path.origin = path.cumulative[margin * SUB];
        Ok(path)
    }

    /// The same path with the contact frame's x axis set by `heading`. A fixed heading
    /// must stay at least 10 degrees off the surface normal at every sample.
    pub fn with_heading(mut self, heading: Heading) -> Result<Self> {
        if let Heading::Fixed(h) = heading {
            let h = h
                .try_normalize(1e-12)
                .filter(|h| h.iter().all(|c| c.is_finite()))
                .ok_or_else(|| {
                    ControlError::Path("the fixed heading is zero or not finite".into())
                })?;
            for (k, p) in self.knot_lengths().into_iter().enumerate() {
                let n = self.normal.eval(k as f64)[0].normalize();
                if h.cross(&n).norm() < 10f64.to_radians().sin() {
                    return Err(ControlError::Path(format!(
                        "the fixed heading is within 10 degrees of the surface normal at {p:.4} m"
                    )));
                }
            }
            self.heading = Heading::Fixed(h);
        } else {
            self.heading = heading;
        }
        Ok(self)
    }

    /// Where the contact frame's x axis points.
    pub fn heading(&self) -> Heading {
        self.heading
    }

    /// Marches a course over a surface: from `start` along `direction`, in the plane spanned
    /// by the direction and the surface normal at the start, one sample every `spacing` m
    /// until `length` m are covered (plus two samples of margin). `project` maps a point to
    /// its closest point on the surface and the outward normal there (None if it cannot).
    pub fn on_surface(
        start: &Point3<f64>,
        direction: &Vector3<f64>,
        length: f64,
        spacing: f64,
        mut project: impl FnMut(&Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)>,
    ) -> Result<Self> {
        if !(length > 0.0 && spacing > 0.0 && spacing < length) {
            return Err(ControlError::Path(format!(
                "length {length} and spacing {spacing} must satisfy 0 < spacing < length"
            )));
        }
        let fail = |what: &str| ControlError::Path(format!("the course left the surface: {what}"));
        let (p0, n0) = project(start).ok_or_else(|| fail("start"))?;
        let d0 = (direction - n0 * n0.dot(direction))
            .try_normalize(1e-12)
            .ok_or_else(|| fail("direction is normal to the surface"))?;
        let plane = d0.cross(&n0).normalize();
        let onto_plane = |p: Point3<f64>| p - plane * plane.dot(&(p - p0));
        let mut march = |from: Point3<f64>,
                         dir0: Vector3<f64>,
                         count: Option<usize>,
                         reach: f64|
         -> Result<PointsAndNormals> {
            let (mut points, mut normals) = (Vec::new(), Vec::new());
            let (mut last, mut dir, mut covered) = (from, dir0, 0.0);
            while count.map_or(covered < reach, |c| points.len() < c) {
                let mut p = onto_plane(last + dir * spacing);
                let mut n = n0;
                for _ in 0..3 {
                    let (q, nq) = project(&p).ok_or_else(|| fail("projection failed"))?;
                    p = onto_plane(q);
                    n = nq;
                }
                let step = p - last;
                if step.norm() < 0.25 * spacing {
                    return Err(fail("no progress (edge of the surface?)"));
                }
                covered += step.norm();
                dir = step.normalize();
                points.push(p);
                normals.push(n);
                last = p;
            }
            Ok((points, normals))
        };
        // Three samples of margin before the start and after the end keep the spline's end
        // effects off the used length.
        let (mut before, mut before_n) = march(p0, -d0, Some(MARGIN), 0.0)?;
        let (after, after_n) = march(p0, d0, None, length + MARGIN as f64 * spacing)?;
        before.reverse();
        before_n.reverse();
        let points: Vec<Point3<f64>> = before
            .into_iter()
            .chain(std::iter::once(p0))
            .chain(after)
            .collect();
        let normals: Vec<Vector3<f64>> = before_n
            .into_iter()
            .chain(std::iter::once(n0))
            .chain(after_n)
            .collect();
        Self::with_margin(&points, &normals, MARGIN)
    }

    /// The position at arc length `p`, continued past either end of the spline along its
    /// end segment's polynomial (for samples of margin that carry the curve on smoothly).
    pub fn position_continued(&self, p: f64) -> Vector3<f64> {
        let (first, last) = (-self.origin, self.length());
        let t = if p < first {
            let speed = self.position.eval_d1(0.0).norm();
            (p - first) / speed
        } else if p > last {
            let end = self.position.segments() as f64;
            end + (p - last) / self.position.eval_d1(end).norm()
        } else {
            return self.frame(p).position;
        };
        self.position.eval(t)[0]
    }

    /// Arc length from the path start to the end of the spline (m).
    pub fn length(&self) -> f64 {
        self.cumulative[self.cumulative.len() - 1] - self.origin
    }

    /// The path parameter of each interpolated sample (knot); negative before the start.
    pub fn knot_lengths(&self) -> Vec<f64> {
        self.cumulative
            .iter()
            .step_by(SUB)
            .map(|c| c - self.origin)
            .collect()
    }

    /// Spline parameter t of arc length p: a cubic Hermite guess inside the sub-interval of
    /// the arc-length table (slopes dt/ds = 1/|π'|), then Newton on the Gauss-Legendre arc
    /// length of that sub-interval. The guess is good to ~1e-10, so one Newton step
    /// usually finishes (the error after a step of size δ is O(δ²)).
    fn parameter(&self, p: f64) -> f64 {
        let p = (p + self.origin).clamp(0.0, self.cumulative[self.cumulative.len() - 1]);
        let last = self.cumulative.len() - 2;
        let k = match self.cumulative.binary_search_by(|c| c.total_cmp(&p)) {
            Ok(k) => k.min(last),
            Err(k) => k.saturating_sub(1).min(last),
        };
        let h = 1.0 / SUB as f64;
        let (lo, hi) = (k as f64 * h, (k + 1) as f64 * h);
        let (s_lo, ds) = (
            self.cumulative[k],
            self.cumulative[k + 1] - self.cumulative[k],
        );
        let speed = |t: f64| self.position.eval_d1(t).norm();
        let u = (p - s_lo) / ds;
        let (h00, h10, h01, h11) = (
            (1.0 + 2.0 * u) * (1.0 - u) * (1.0 - u),
            u * (1.0 - u) * (1.0 - u),
            u * u * (3.0 - 2.0 * u),
            u * u * (u - 1.0),
        );
        let mut t = (lo * h00 + hi * h01 + ds * (h10 / speed(lo) + h11 / speed(hi))).clamp(lo, hi);
        for _ in 0..20 {
            let s = s_lo + segment_length(&self.position, lo, t, &GAUSS4);
            let dt = (s - p) / speed(t);
            t = (t - dt).clamp(lo, hi);
            if dt.abs() < 1e-9 * h {
                break;
            }
        }
        t
    }

    /// The contact frame at arc length `p` from the start (clamped to the spline) and its
    /// derivatives.
    /// Allocates nothing.
    pub fn frame(&self, p: f64) -> PathFrame {
        let t = self.parameter(p);
        let [pos, x1, x2, x3] = self.position.eval(t);
        // t(p): t' = 1/v, t'' = -v'/v³, t''' by differentiating once more (v = |π'|).
        let v = x1.norm();
        let v1 = x1.dot(&x2) / v;
        let v2 = (x2.dot(&x2) + x1.dot(&x3) - v1 * v1) / v;
        let (tp, tpp) = (1.0 / v, -v1 / (v * v * v));
        let tppp = (-v2 / (v * v * v) + 3.0 * v1 * v1 / (v * v * v * v)) / v;
        let d_position = x1 * tp;
        let dd_position = x2 * tp * tp + x1 * tpp;
        let ddd_position = x3 * tp * tp * tp + x2 * (3.0 * tp * tpp) + x1 * tppp;
        let [n0, n1, n2, _] = self.normal.eval(t);
        let x = Jet3 {
            v: d_position,
            d: dd_position,
            dd: ddd_position,
        };
        let n = Jet3 {
            v: n0,
            d: n1 * tp,
            dd: n2 * tp * tp + n1 * tpp,
        };
        let (x, z) = match self.heading {
            // (4.1): z = n orthogonalised against x, y = z × x.
            Heading::Tangent => {
                let z = n.sub(&x.scale(n.dot(&x))).normalize();
                (x, z)
            }
            // x the heading in the tangent plane, z the unit normal.
            Heading::Fixed(h) => {
                let z = n.normalize();
                let h = Jet3 {
                    v: h,
                    d: Vector3::zeros(),
                    dd: Vector3::zeros(),
                };
                (h.sub(&z.scale(h.dot(&z))).normalize(), z)
            }
        };
        let y = z.cross(&x);
        let rotation = Matrix3::from_columns(&[x.v, y.v, z.v]);
        let d_rotation = Matrix3::from_columns(&[x.d, y.d, z.d]);
        let dd_rotation = Matrix3::from_columns(&[x.dd, y.dd, z.dd]);
        let omega = vee(&(d_rotation * rotation.transpose()));
        let d_omega =
            vee(&((dd_rotation - omega.cross_matrix() * d_rotation) * rotation.transpose()));
        PathFrame {
            position: pos,
            d_position,
            dd_position,
            ddd_position,
            rotation,
            d_rotation,
            dd_rotation,
            omega,
            d_omega,
        }
    }
}

/// Arc length of the spline between parameters a and b by the Gauss-Legendre `rule`.
fn segment_length(spline: &Spline3, a: f64, b: f64, rule: &[(f64, f64)]) -> f64 {
    let (mid, half) = ((a + b) * 0.5, (b - a) * 0.5);
    rule.iter()
        .map(|(x, w)| w * spline.eval_d1(mid + half * x).norm())
        .sum::<f64>()
        * half
}
