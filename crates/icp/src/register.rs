//! [`register`]: the model-based ICP of thesis §3.2.5, one iteration being
//!
//! 1. correspondences: for every point of `P_{k-1}` a point and plane on the model (3.3);
//! 2. linearisation: each pair gives a row of the point-to-plane problem (3.12)-(3.14), or
//!    the pair itself for the point-to-point fit (3.5);
//! 3. solve: the 6x6 normal equations (3.15)-(3.16), the step rebuilt as an exact rotation
//!    (3.9) and composed into the total (3.8);
//! 4. termination (3.19)-(3.21).

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion,
    Vector3, Vector6,
};

use crate::error::{IcpError, Result};
use crate::pairs::{Pair, fill_pairs};
use crate::params::{IcpParams, RobustKernel, Variant};
use crate::target::Target;

impl From<Status> for &'static str {
    fn from(status: Status) -> Self {
        status.name()
    }
}

impl TryFrom<String> for Status {
    type Error = String;
    fn try_from(name: String) -> std::result::Result<Self, String> {
        Self::from_name(&name).ok_or_else(|| format!("unknown ICP status `{name}`"))
    }
}

/// Why a registration was rejected (3.21).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RejectReason {
    /// The total translation (3.17) exceeded `max_translation`.
    Translation,
    /// The total rotation (3.18) exceeded `max_rotation`.
    Rotation,
}

/// How a registration ended. Serialised as its [`Status::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Status {
    /// A step fell below both minimum tolerances (3.19).
    Converged,
    /// k_max iterations were done (3.20); the result is the last estimate.
    MaxIterations,
    /// The total correction exceeded a maximum (3.21); the result is the initial guess.
    Rejected(RejectReason),
    /// Fewer usable correspondences than `min_points`; the result is the initial guess.
    TooFewPoints,
    /// The points do not fix all six degrees of freedom (a plane, a sphere, a straight
    /// line); the result is the initial guess and the free directions are reported.
    Degenerate,
}

impl Status {
    /// Short lower-case name (`converged`, `max_iterations`, `rejected_translation`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::MaxIterations => "max_iterations",
            Self::Rejected(RejectReason::Translation) => "rejected_translation",
            Self::Rejected(RejectReason::Rotation) => "rejected_rotation",
            Self::TooFewPoints => "too_few_points",
            Self::Degenerate => "degenerate",
        }
    }
    /// Every status, in the order of [`Status::name`]'s list.
    pub const ALL: [Status; 6] = [
        Self::Converged,
        Self::MaxIterations,
        Self::Rejected(RejectReason::Translation),
        Self::Rejected(RejectReason::Rotation),
        Self::TooFewPoints,
        Self::Degenerate,
    ];
    /// The status of a [`Status::name`], `None` for any other text.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
    /// True for `Converged` and `MaxIterations`: the transform is an estimate.
    pub fn has_estimate(&self) -> bool {
        matches!(self, Self::Converged | Self::MaxIterations)
    }
}

/// A direction of the 6x6 normal matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction {
    /// Eigenvalue relative to the largest one.
    pub relative_eigenvalue: f64,
    /// Rotation part (unit-less, about the points' centroid) in the model frame.
    pub rotation: Vector3<f64>,
    /// Translation part in the model frame.
    pub translation: Vector3<f64>,
}

impl std::fmt::Display for Direction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (r, t) = (self.rotation.norm(), self.translation.norm());
        let name = |v: &Vector3<f64>| {
            let v = v.normalize();
            let i = v.iamax();
            let axis = ["x", "y", "z"][i];
            format!("{axis} ({:+.2}, {:+.2}, {:+.2})", v.x, v.y, v.z)
        };
        if r >= t {
            write!(f, "rotation about {}", name(&self.rotation))
        } else {
            write!(f, "translation along {}", name(&self.translation))
        }
    }
}

/// The result of [`register`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// `H_icp`: maps the source points (nominal object frame O) onto the model (3.6, 3.28).
    pub transform: Isometry3<f64>,
    /// Iterations done.
    pub iterations: usize,
    /// How it ended.
    pub status: Status,
    /// RMS point-to-plane residual of the last correspondence search (m); point-to-point
    /// distance for ExPzP.
    pub rms: f64,
    /// Correspondences used in the last iteration.
    pub num_correspondences: usize,
    /// Beams cast at the whole mesh over all iterations (PrPzE; the others walked from
    /// where their beam met it at the last search).
    pub cast_beams: usize,
    /// Eigenvalues of the normal matrix of the last iteration, ascending, in coordinates
    /// where rotations are scaled by `length_scale` (so both halves are in m).
    pub eigenvalues: [f64; 6],
    /// Eigenvectors (columns, `[rotation; translation]`) matching `eigenvalues`.
    pub eigenvectors: Matrix6<f64>,
    /// Per eigenpair: weakly constrained (relative eigenvalue below `weak_ratio`).
    pub weak: [bool; 6],
    /// RMS distance of the points from their centroid (m), the scale of the rotations.
    pub length_scale: f64,
    /// The unscaled point-to-plane normal matrix Σ wᵢ jᵢ jᵢᵀ of the last iteration (3.15),
    /// `jᵢ = [(pᵢ - c) × nᵢ; nᵢ]`: the information of a small correction
    /// `p ↦ p + ω × (p - c) + t` applied after `transform` (c = `centroid`), per unit residual
    /// variance. `rms²` times its inverse is the correction's covariance for independent
    /// point noise. Zero when nothing was registered.
    pub normal_matrix: Matrix6<f64>,
    /// The centroid c of the points in the model frame at the last iteration (m).
    pub centroid: Point3<f64>,
}

impl Registration {
    /// True when any direction is weakly constrained.
    pub fn is_poorly_constrained(&self) -> bool {
        self.weak.iter().any(|w| *w)
    }
    /// The weakly constrained directions, weakest first.
    pub fn weak_directions(&self) -> impl Iterator<Item = Direction> + '_ {
        let top = self.eigenvalues[5].max(f64::MIN_POSITIVE);
        (0..6).filter(|&i| self.weak[i]).map(move |i| {
            let v = self.eigenvectors.column(i);
            Direction {
                relative_eigenvalue: self.eigenvalues[i] / top,
                rotation: Vector3::new(v[0], v[1], v[2]),
                translation: Vector3::new(v[3], v[4], v[5]),
            }
        })
    }
    fn unregistered(initial: &Isometry3<f64>, status: Status, iterations: usize) -> Self {
        Self {
            transform: *initial,
            iterations,
            status,
            rms: f64::NAN,
            num_correspondences: 0,
            cast_beams: 0,
            eigenvalues: [0.0; 6],
            eigenvectors: Matrix6::identity(),
            weak: [false; 6],
            length_scale: 0.0,
            normal_matrix: Matrix6::zeros(),
            centroid: Point3::origin(),
        }
    }
}

/// Scratch for [`register`]: sized to the largest scan seen, reused across calls.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    current: Vec<Vector3<f64>>,
    pairs: Vec<Pair>,
    /// The residuals' magnitudes, for an adaptive kernel's median.
    magnitudes: Vec<f64>,
}

impl Workspace {
    /// An empty workspace; it grows to the scan size on first use.
    pub fn new() -> Self {
        Self::default()
    }
    /// A workspace for scans of up to `n` points (no allocation for those).
    pub fn with_capacity(n: usize) -> Self {
        Self {
            current: Vec::with_capacity(n),
            pairs: Vec::with_capacity(n),
            magnitudes: Vec::with_capacity(n),
        }
    }
}

/// (3.17): translation of the point cloud's centroid `c` by `h`.
#[inline]
pub fn translation_metric(h: &Isometry3<f64>, centroid: &Point3<f64>) -> f64 {
    (h * centroid - centroid).norm()
}

/// (3.18): rotation angle of `h` (rad).
#[inline]
pub fn rotation_metric(h: &Isometry3<f64>) -> f64 {
    h.rotation.angle()
}

/// Registers `source` points (in the object's nominal frame, eq. 3.22) to `target`, starting
/// from `initial` (`H_icp^ε` of the previous run for a warm start, 3.27-3.28, or identity).
/// Returns `H_icp`, which maps the points onto the model. Allocates nothing once `ws` has
/// held a scan of this size. Errors only for invalid input (non-finite points or guess, bad
/// parameters); a scan that cannot be registered returns its [`Status`] and `initial`.
pub fn register(
    target: &Target,
    source: &[Point3<f64>],
    initial: &Isometry3<f64>,
    params: &IcpParams,
    ws: &mut Workspace,
) -> Result<Registration> {
    register_points(
        target,
        source,
        None,
        initial,
        params,
        ws,
        &mut Vector6::zeros(),
    )
}

/// [`register`] going on from an earlier call that its `max_iterations` cut short, at that
/// call's result `initial`: the prior (`params.prior`) keeps pulling toward the first
/// call's initial guess, through `prior_sum`, the sum of the steps so far (zeros before
/// the first call; updated here), instead of toward `initial`. Calls that go on this way
/// follow the path of one call with all their iterations, but that each iteration's
/// correspondences may come from new points (an anytime registration over successive
/// profiles of a resting workpiece).
pub fn register_resumed(
    target: &Target,
    source: &[Point3<f64>],
    initial: &Isometry3<f64>,
    params: &IcpParams,
    ws: &mut Workspace,
    prior_sum: &mut Vector6<f64>,
) -> Result<Registration> {
    register_points(target, source, None, initial, params, ws, prior_sum)
}

/// [`register`] for points a scanner measured along beams from `sensor_origin` (in the
/// frame of `source`), with their noise along the beams (2.43). The point-to-plane
/// Jacobian's lever arm of each point is taken where its beam meets the tangent plane of
/// its correspondence, not at the measured point: the measured point's noise along the
/// beam is in both the lever arm and the residual, and their product biases the rotation
/// by σ² per point wherever the beam meets the surface obliquely (errors in variables);
/// in the weakly constrained rotation of a line profile (§5.5.1) that bias is large. At
/// grazing incidence (|n · d| < 0.25) the measured point is used.
pub fn register_from(
    target: &Target,
    source: &[Point3<f64>],
    sensor_origin: &Point3<f64>,
    initial: &Isometry3<f64>,
    params: &IcpParams,
    ws: &mut Workspace,
) -> Result<Registration> {
    if !sensor_origin.coords.iter().all(|c| c.is_finite()) {
        return Err(IcpError::NonFiniteSensorOrigin);
    }
    register_points(
        target,
        source,
        Some(sensor_origin),
        initial,
        params,
        ws,
        &mut Vector6::zeros(),
    )
}

fn register_points(
    target: &Target,
    source: &[Point3<f64>],
    sensor_origin: Option<&Point3<f64>>,
    initial: &Isometry3<f64>,
    params: &IcpParams,
    ws: &mut Workspace,
    accumulated: &mut Vector6<f64>,
) -> Result<Registration> {
    check_input(source, sensor_origin, initial, params)?;
    let n = source.len();
    if n < params.min_points {
        return Ok(Registration::unregistered(initial, Status::TooFewPoints, 0));
    }
    // (3.27) P_0 = H^ε P_U
    ws.current.clear();
    ws.current
        .extend(source.iter().map(|p| (initial * p).coords));
    ws.pairs.resize(n, Pair::default());
    let centroid0 = centroid(&ws.current);
    let mut correction = Isometry3::identity();
    let mut last = Registration::unregistered(initial, Status::MaxIterations, 0);
    let mut system = System::default();
    // `accumulated`: the sum of the scaled steps so far, the correction the prior acts on.
    for k in 1..=params.max_iterations {
        // 1. Correspondences P_Z,k (3.3) and normals N_Z,k.
        let origin = sensor_origin.map(|o| (correction * initial * o).coords);
        find_pairs(target, params, k == 1, origin.as_ref(), ws);
        if params.variant == Variant::ProjectivePointToPlane {
            last.cast_beams += ws.pairs.iter().filter(|p| p.cast).count();
        }
        // 2.-3. Linearise around the centroid of P_{k-1} and solve.
        let c = centroid(&ws.current);
        system = accumulate(&ws.current, &ws.pairs, &c, origin.as_ref(), params.variant);
        last.iterations = k;
        last.num_correspondences = system.count;
        last.rms = system.rms;
        last.normal_matrix = system.a;
        last.centroid = Point3::from(c);
        if system.count < params.min_points {
            return Ok(last.refused(Status::TooFewPoints, initial));
        }
        // The conditioning is a property of the scan: checked once, reported at the end.
        if k == 1 && diagnose(&system, params, &mut last) {
            return Ok(last.refused(Status::Degenerate, initial));
        }
        let step = match params.variant {
            Variant::ExactPointToPoint => kabsch(&ws.current, &ws.pairs),
            _ => solve_point_to_plane(&system, &c, params.damping, params.prior, accumulated),
        };
        apply_step(&step, ws);
        correction = step * correction; // (3.8): P_k = H_{k-1}^k P_{k-1}
        // 4. Termination: (3.21) reject, (3.19) converged, (3.20) k_max.
        let total_t = translation_metric(&correction, &Point3::from(centroid0));
        let total_r = rotation_metric(&correction);
        if let Some(reason) = rejection(total_t, total_r, params) {
            return Ok(last.refused(Status::Rejected(reason), initial));
        }
        if translation_metric(&step, &Point3::from(c)) < params.min_step_translation
            && rotation_metric(&step) < params.min_step_rotation
        {
            last.status = Status::Converged;
            break;
        }
    }
    if last.iterations > 1 {
        diagnose(&system, params, &mut last);
    }
    // (3.28) H_icp = H^V H^ε
    Ok(Registration {
        transform: correction * initial,
        ..last
    })
}

/// Refuses input no registration can use: parameters out of range, a variant along the
/// beams without their origin, a point or the initial guess not finite.
fn check_input(
    source: &[Point3<f64>],
    sensor_origin: Option<&Point3<f64>>,
    initial: &Isometry3<f64>,
    params: &IcpParams,
) -> Result<()> {
    params.validate()?;
    if params.variant.needs_sensor_origin() && sensor_origin.is_none() {
        return Err(IcpError::NeedsSensorOrigin("projective_point_to_plane"));
    }
    if let Some(i) = source
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(IcpError::NonFinitePoint(i));
    }
    if !(initial
        .translation
        .vector
        .iter()
        .chain(initial.rotation.coords.iter())
        .all(|v| v.is_finite()))
    {
        return Err(IcpError::NonFiniteGuess);
    }
    Ok(())
}

/// Moves the current points by `step`, each pair's travel summed.
fn apply_step(step: &Isometry3<f64>, ws: &mut Workspace) {
    // As a matrix: 9 products a point instead of a quaternion rotation.
    let (rot, shift) = (step.rotation.to_rotation_matrix(), step.translation.vector);
    for (p, pair) in ws.current.iter_mut().zip(ws.pairs.iter_mut()) {
        let moved = rot * *p + shift;
        pair.moved += (moved - *p).norm();
        *p = moved;
    }
}

/// (3.21): the total correction `total_t` (m) / `total_r` (rad) beyond a gate rejects the
/// registration.
fn rejection(total_t: f64, total_r: f64, params: &IcpParams) -> Option<RejectReason> {
    if total_t > params.max_translation {
        Some(RejectReason::Translation)
    } else if total_r > params.max_rotation {
        Some(RejectReason::Rotation)
    } else {
        None
    }
}

impl Registration {
    /// This registration ended with `status` and no estimate: the transform is the
    /// `initial` guess.
    fn refused(self, status: Status, initial: &Isometry3<f64>) -> Self {
        Self {
            status,
            transform: *initial,
            ..self
        }
    }
}

fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64
}

/// Fills `ws.pairs` for the current points ([`fill_pairs`]), then the adaptive kernel's
/// weights.
fn find_pairs(
    target: &Target,
    params: &IcpParams,
    first: bool,
    origin: Option<&Vector3<f64>>,
    ws: &mut Workspace,
) {
    fill_pairs(target, params, first, origin, &ws.current, &mut ws.pairs);
    if params.robust.is_adaptive() {
        reweigh(&params.robust, ws);
    }
}

/// The weights of an adaptive kernel, from the median magnitude of this search's residuals
/// (the pairs not dropped by distance).
fn reweigh(kernel: &RobustKernel, ws: &mut Workspace) {
    ws.magnitudes.clear();
    ws.magnitudes
        .extend(ws.pairs.iter().filter(|p| !p.r.is_nan()).map(|p| p.r.abs()));
    if ws.magnitudes.is_empty() {
        return;
    }
    let mid = ws.magnitudes.len() / 2;
    let (_, median, _) = ws.magnitudes.select_nth_unstable_by(mid, f64::total_cmp);
    let kernel = kernel.at_scale(*median);
    for pair in ws.pairs.iter_mut().filter(|p| !p.r.is_nan()) {
        pair.w = kernel.weight(pair.r);
    }
}

/// The point-to-plane normal equations `A x = b` (3.14)-(3.15), with x = [α; d] for a
/// rotation about the centroid `c` (a change of variables of (3.10) that leaves the
/// least-squares optimum unchanged and keeps the matrix well conditioned).
#[derive(Default)]
struct System {
    a: Matrix6<f64>,
    b: Vector6<f64>,
    count: usize,
    rms: f64,
    scale: f64,
}

fn accumulate(
    points: &[Vector3<f64>],
    pairs: &[Pair],
    c: &Vector3<f64>,
    sensor_origin: Option<&Vector3<f64>>,
    variant: Variant,
) -> System {
    let mut a = Matrix6::zeros();
    let mut b = Vector6::zeros();
    let (mut count, mut sq, mut spread, mut wsum) = (0, 0.0, 0.0, 0.0);
    for (p, pair) in points.iter().zip(pairs) {
        if pair.w <= 0.0 {
            continue;
        }
        let r = pair.n.dot(&(pair.q - p));
        let rel = p - c;
        // The lever arm where the beam meets the tangent plane (see `register_from`).
        let lever = match sensor_origin {
            Some(o) if variant != Variant::ExactPointToPoint => {
                let d = (p - o).normalize();
                let nd = pair.n.dot(&d);
                if nd.abs() >= 0.25 {
                    rel + d * (r / nd)
                } else {
                    rel
                }
            }
            _ => rel,
        };
        // Row of (3.14): [(p - c) × n; n], residual n · (q - p).
        let rot = lever.cross(&pair.n);
        let j = [rot.x, rot.y, rot.z, pair.n.x, pair.n.y, pair.n.z];
        for row in 0..6 {
            let wj = j[row] * pair.w;
            for col in row..6 {
                a[(row, col)] += wj * j[col];
            }
            b[row] += wj * r;
        }
        count += 1;
        wsum += pair.w;
        sq += if variant == Variant::ExactPointToPoint {
            (pair.q - p).norm_squared()
        } else {
            r * r
        } * pair.w;
        spread += rel.norm_squared();
    }
    a.fill_lower_triangle_with_upper_triangle();
    let rms = if wsum > 0.0 {
        (sq / wsum).sqrt()
    } else {
        f64::NAN
    };
    let scale = if count > 0 {
        (spread / count as f64).sqrt()
    } else {
        0.0
    };
    System {
        a,
        b,
        count,
        rms,
        scale,
    }
}

/// S A S with S = diag(1/L, 1/L, 1/L, 1, 1, 1): rotations scaled by the points' spread, so
/// both halves of x are in metres.
fn scaled_matrix(system: &System) -> (Matrix6<f64>, Vector6<f64>) {
    let l = system.scale.max(1e-12);
    let s = Vector6::new(1.0 / l, 1.0 / l, 1.0 / l, 1.0, 1.0, 1.0);
    (Matrix6::from_fn(|i, j| system.a[(i, j)] * s[i] * s[j]), s)
}

/// Eigen-decomposes the scaled normal matrix into `out` (ascending eigenvalues, eigenvectors,
/// weakly constrained directions, §5.5.1); returns whether the problem is degenerate.
fn diagnose(system: &System, params: &IcpParams, out: &mut Registration) -> bool {
    let (scaled, _) = scaled_matrix(system);
    let eig = SymmetricEigen::new(scaled);
    let mut order = [0usize, 1, 2, 3, 4, 5];
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let top = eig.eigenvalues[order[5]].max(f64::MIN_POSITIVE);
    for (k, &i) in order.iter().enumerate() {
        out.eigenvalues[k] = eig.eigenvalues[i];
        let ratio = eig.eigenvalues[i] / top;
        out.weak[k] = ratio.is_nan() || ratio < params.weak_ratio;
        out.eigenvectors.set_column(k, &eig.eigenvectors.column(i));
    }
    out.length_scale = system.scale;
    let ratio = out.eigenvalues[0] / top;
    !out.eigenvalues.iter().all(|v| v.is_finite())
        || ratio.is_nan()
        || ratio <= params.degenerate_ratio
        || out.eigenvalues[5] <= 0.0
}

/// (3.16) and (3.9): x from the scaled, damped normal equations by Cholesky (a truncated
/// eigen-solution if that fails), the step as the exact rotation Rz Ry Rx about the
/// centroid plus the translation.
fn solve_point_to_plane(
    system: &System,
    c: &Vector3<f64>,
    damping: f64,
    prior: f64,
    accumulated: &mut Vector6<f64>,
) -> Isometry3<f64> {
    let (scaled, s) = scaled_matrix(system);
    // The trace bounds λ_max within a factor of 6: cheap, and enough for a damping scale.
    let lambda = damping * (system.rms / system.scale.max(1e-12)).powi(2) * scaled.trace();
    let lambda_prior = prior * scaled.trace();
    let bs = system.b.component_mul(&s) - *accumulated * lambda_prior;
    let damped = scaled + Matrix6::identity() * (lambda + lambda_prior);
    let xs = match damped.cholesky() {
        Some(ch) => ch.solve(&bs),
        None => {
            let eig = SymmetricEigen::new(damped);
            let top = eig.eigenvalues.amax();
            let mut x = Vector6::zeros();
            for i in 0..6 {
                if eig.eigenvalues[i] > 1e-12 * top {
                    let v = eig.eigenvectors.column(i);
                    x += v * (v.dot(&bs) / eig.eigenvalues[i]);
                }
            }
            x
        }
    };
    *accumulated += xs;
    let x = xs.component_mul(&s);
    let rot = Rotation3::from_euler_angles(x[0], x[1], x[2]); // Rz(αz) Ry(αy) Rx(αx)
    let rot = UnitQuaternion::from_rotation_matrix(&rot);
    // p' = R (p - c) + c + d
    let t = c + Vector3::new(x[3], x[4], x[5]) - rot * c;
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// The rigid transform that best maps the current points onto their pairs (weighted Kabsch:
/// SVD of the cross-covariance, reflection excluded), eq. (3.5).
fn kabsch(points: &[Vector3<f64>], pairs: &[Pair]) -> Isometry3<f64> {
    let mut wsum = 0.0;
    let (mut cp, mut cq) = (Vector3::zeros(), Vector3::zeros());
    for (p, pair) in points.iter().zip(pairs) {
        if pair.w > 0.0 {
            cp += p * pair.w;
            cq += pair.q * pair.w;
            wsum += pair.w;
        }
    }
    if wsum <= 0.0 {
        return Isometry3::identity();
    }
    cp /= wsum;
    cq /= wsum;
    let mut h = Matrix3::zeros();
    for (p, pair) in points.iter().zip(pairs) {
        if pair.w > 0.0 {
            h += (p - cp) * (pair.q - cq).transpose() * pair.w;
        }
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Isometry3::identity();
    };
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::from(cq - rot * cp), rot)
}
