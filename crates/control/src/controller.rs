//! The task-space controller of §4.2: the output "tool pose relative to the object frame"
//! (4.9)-(4.10), sensor fusion (4.14)-(4.17), inverse dynamics (4.12) with a damped right
//! pseudo-inverse, PD (4.18) / PID (4.23)-(4.24) with the quaternion-vector orientation
//! error (4.20c) and a forward-Euler integrator (4.27), and null-space control (4.28)-(4.29).

use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix, SVector, UnitQuaternion, Vector3, Vector6};
use scanservo_kinematics::{Data, FrameId, Kinematics, Model, Reference, forward_kinematics};
use serde::{Deserialize, Serialize};

use crate::error::{ControlError, Result};
use crate::filter::FilteredPose;
use crate::trajectory::Desired;

/// Where the robot, the tool and the object are (Appendix A.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setup {
    /// Pose of the robot base B in the world W.
    pub iso_w_b: Isometry3<f64>,
    /// Pose of the stationary tool T in W.
    pub iso_w_t: Isometry3<f64>,
    /// Pose of the object frame O on the flange E (identity: O = E).
    pub iso_e_o: Isometry3<f64>,
    /// The flange frame of the model.
    pub flange: FrameId,
}

/// The measured joint state the controller acts on: positions q and velocities q̇ (rad,
/// rad/s; m, m/s for prismatic joints).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState<'a> {
    /// Joint positions q.
    pub q: &'a [f64],
    /// Joint velocities q̇.
    pub qd: &'a [f64],
}

/// The system output y: pose of T in O and its derivatives (4.9)-(4.10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolOutput<const N: usize> {
    /// Pose of T in O.
    pub pose: Isometry3<f64>,
    /// J with ẏ = [ḋ; ω] = J q̇, in O (6 x N).
    pub jacobian: SMatrix<f64, 6, N>,
    /// J̇ q̇ (4.10b).
    pub bias: Vector6<f64>,
    /// ẏ = J q̇.
    pub twist: Vector6<f64>,
}

fn block_rotate(r: &Matrix3<f64>, v: &Vector6<f64>) -> Vector6<f64> {
    let a = r * Vector3::new(v[0], v[1], v[2]);
    let b = r * Vector3::new(v[3], v[4], v[5]);
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

fn split(v: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

fn join(a: Vector3<f64>, b: Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// The output of the stationary-tool kinematics (4.9)-(4.10) for joint state (q, q̇).
///
/// T is fixed in W while O moves with the flange, so with R = R_b_o and P the flange point
/// that coincides with T: ḋ = -Rᵀ v_P, ω = -Rᵀ ω_E, hence J = -diag(Rᵀ, Rᵀ) J_P and
/// J̇ q̇ = [Rᵀ (2 ω_E × v_P - a_P); -Rᵀ ω̇_E] with a_P, ω̇_E the bias accelerations at q̈ = 0.
pub fn tool_output<const N: usize>(
    model: &Model,
    data: &mut Data,
    setup: &Setup,
    q: &[f64],
    qd: &[f64],
) -> Result<ToolOutput<N>> {
    tool_output_at(&mut forward_kinematics(model, data, q)?, setup, qd)
}

/// [`tool_output`] at the configuration of `fk` (its poses are reused).
pub fn tool_output_at<const N: usize>(
    fk: &mut Kinematics<'_>,
    setup: &Setup,
    qd: &[f64],
) -> Result<ToolOutput<N>> {
    let model = fk.model();
    if model.nq() != N || qd.len() != N {
        return Err(ControlError::JointCount {
            got: if model.nq() != N {
                model.nq()
            } else {
                qd.len()
            },
            expected: N,
        });
    }
    let iso_b_t = setup.iso_w_b.inverse() * setup.iso_w_t;
    let iso_b_e = fk.frame_pose(setup.flange)?;
    let offset = (iso_b_e.inverse() * nalgebra::Point3::from(iso_b_t.translation.vector)).coords;
    // One FK serves the pose, the Jacobian and the bias acceleration.
    fk.point_jacobian(setup.flange, &offset, Reference::BaseAligned)?;
    let jp = SMatrix::<f64, 6, N>::from_fn(|i, j| fk.data().jacobian[(i, j)]);
    let bias_p = fk.point_bias_acceleration(qd, setup.flange, &offset)?;
    let iso_b_o = iso_b_e * setup.iso_e_o;
    let rt = iso_b_o.rotation.inverse().to_rotation_matrix().into_inner();
    let qd_v = SVector::<f64, N>::from_fn(|i, _| qd[i]);
    let (v_p, w) = split(&(jp * qd_v));
    let mut jacobian = SMatrix::<f64, 6, N>::zeros();
    for j in 0..N {
        let col = -block_rotate(&rt, &jp.column(j).into_owned());
        jacobian.set_column(j, &col);
    }
    let (a_p, wd) = split(&bias_p);
    let bias = join(rt * (w.cross(&v_p) * 2.0 - a_p), -(rt * wd));
    Ok(ToolOutput {
        pose: iso_b_o.inverse() * iso_b_t,
        jacobian,
        bias,
        twist: jacobian * qd_v,
    })
}

/// Sensor fusion (4.14)-(4.17): the output in the estimated object frame Ô from the nominal
/// one and the filtered ICP estimate H̄_icp (which maps O coordinates onto the model):
/// pose H̄ y, ḋ = ḋ_icp + Ṙ d + R ḋ, ω = ω_icp + R ω; J and J̇ q̇ rotated by R (the
/// Coriolis-like 2 Ṙ ḋ term is kept, the filter's own second derivatives are neglected).
pub fn fuse<const N: usize>(nominal: &ToolOutput<N>, estimate: &FilteredPose) -> ToolOutput<N> {
    let r = estimate.pose.rotation.to_rotation_matrix().into_inner();
    let w_icp = estimate.angular_velocity;
    let d = nominal.pose.translation.vector;
    let (dd, w) = split(&nominal.twist);
    let twist = join(
        estimate.velocity + w_icp.cross(&(r * d)) + r * dd,
        w_icp + r * w,
    );
    let mut jacobian = SMatrix::<f64, 6, N>::zeros();
    for j in 0..N {
        jacobian.set_column(
            j,
            &block_rotate(&r, &nominal.jacobian.column(j).into_owned()),
        );
    }
    let (b_lin, b_ang) = split(&block_rotate(&r, &nominal.bias));
    let bias = join(b_lin + w_icp.cross(&(r * dd)) * 2.0, b_ang);
    ToolOutput {
        pose: estimate.pose * nominal.pose,
        jacobian,
        bias,
        twist,
    }
}

/// PD (4.18) or PID (4.23).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlLaw {
    /// With integral action: zero static error under model errors.
    #[default]
    Pid,
    /// Without: a residual error under model errors (§5.4).
    Pd,
}

/// Gains of one part (translation or rotation), diagonal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// K_D (1/s).
    pub kd: [f64; 3],
    /// K_P (1/s²).
    pub kp: [f64; 3],
    /// K_I (1/s³); unused by PD.
    pub ki: [f64; 3],
}

impl Gains {
    /// Gains placing all poles of (s + pole)³ (PID) or (s + pole)² (PD) at -pole.
    pub fn from_pole(pole: f64, law: ControlLaw) -> Self {
        match law {
            ControlLaw::Pid => Self {
                kd: [3.0 * pole; 3],
                kp: [3.0 * pole * pole; 3],
                ki: [pole.powi(3); 3],
            },
            ControlLaw::Pd => Self {
                kd: [2.0 * pole; 3],
                kp: [pole * pole; 3],
                ki: [0.0; 3],
            },
        }
    }
}

/// Controller parameters; defaults are Table 5.1 (PID, all poles at -30).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerParams {
    /// PID or PD.
    pub law: ControlLaw,
    /// Translation gains (default K_D 90, K_P 2700, K_I 27000).
    pub translation: Gains,
    /// Rotation gains (default as translation).
    pub rotation: Gains,
    /// Null-space damping K_D,N (4.29). Default 10.
    pub null_kd: f64,
    /// Null-space stiffness K_P,N toward q = 0 (4.29). Default 25.
    pub null_kp: f64,
    /// Largest damping λ₀ of the pseudo-inverse `Jᵀ (J Jᵀ + λ² 1)⁻¹`. Default 0.02.
    pub max_damping: f64,
    /// Manipulability √det(J Jᵀ) below which damping starts: λ² = λ₀² (1 - w / w₀)².
    /// Default 1e-3.
    pub manipulability_threshold: f64,
    /// Sample time T_R (s). Default 125e-6.
    pub dt: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self::pid()
    }
}

impl ControllerParams {
    /// PID with poles at -30 (Table 5.1).
    pub fn pid() -> Self {
        let g = Gains::from_pole(30.0, ControlLaw::Pid);
        Self {
            law: ControlLaw::Pid,
            translation: g,
            rotation: g,
            null_kd: 10.0,
            null_kp: 25.0,
            max_damping: 0.02,
            manipulability_threshold: 1e-3,
            dt: 125e-6,
        }
    }
    /// PD with poles at -30 (§5.4).
    pub fn pd() -> Self {
        let g = Gains::from_pole(30.0, ControlLaw::Pd);
        Self {
            law: ControlLaw::Pd,
            translation: g,
            rotation: g,
            ..Self::pid()
        }
    }
}

/// Errors of the last step, for metrics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlErrors {
    /// e_t = d - d_d (m).
    pub translation: Vector3<f64>,
    /// e_o: vector part of the quaternion of R R_dᵀ (4.20c).
    pub orientation: Vector3<f64>,
}

/// The controller state: integrator and the last torques. `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct Controller<const N: usize> {
    params: ControllerParams,
    /// Posture the null-space controller pulls toward (q = 0 in (4.29)).
    q_ref: SVector<f64, N>,
    integral: Vector6<f64>,
    tau: SVector<f64, N>,
    tau_feedforward: SVector<f64, N>,
    errors: ControlErrors,
}

/// e_o = f_ε(R R_dᵀ), the quaternion's vector part with a non-negative scalar part.
pub fn orientation_error(r: &UnitQuaternion<f64>, r_d: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = r * r_d.inverse();
    let v = q.quaternion().vector().into_owned();
    if q.w < 0.0 { -v } else { v }
}

impl<const N: usize> Controller<N> {
    /// A controller with the integrator at zero.
    pub fn new(params: ControllerParams) -> Result<Self> {
        if !(params.dt.is_finite() && params.dt > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "dt",
                value: params.dt,
                reason: "must be positive",
            });
        }
        for g in [params.translation, params.rotation] {
            if g.kd
                .iter()
                .chain(&g.kp)
                .chain(&g.ki)
                .any(|k| !(k.is_finite() && *k >= 0.0))
            {
                return Err(ControlError::InvalidParameter {
                    name: "gains",
                    value: f64::NAN,
                    reason: "gains must be finite and non-negative",
                });
            }
        }
        Ok(Self {
            params,
            q_ref: SVector::zeros(),
            integral: Vector6::zeros(),
            tau: SVector::zeros(),
            tau_feedforward: SVector::zeros(),
            errors: ControlErrors::default(),
        })
    }

    /// The posture the null-space controller pulls toward: `u_N = -K_D,N q̇ - K_P,N (q - q_ref)`.
    /// (4.29) uses q_ref = 0, the default.
    pub fn set_null_space_target(&mut self, q_ref: &[f64]) -> Result<()> {
        if q_ref.len() != N || !q_ref.iter().all(|v| v.is_finite()) {
            return Err(ControlError::NonFinite(
                "null-space target (length or value)",
            ));
        }
        self.q_ref = SVector::<f64, N>::from_fn(|i, _| q_ref[i]);
        Ok(())
    }

    /// Parameters.
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// The inverse dynamics of the last step's desired motion alone: (4.12) with
    /// u = [ẍ_d; ω̇_d], no feedback and no null-space torque. What the joints carry
    /// while the arm follows without error; unlike the torques commanded, it does not
    /// respond to the arm's own vibration. Zero before the first step.
    pub fn feedforward_torques(&self) -> &SVector<f64, N> {
        &self.tau_feedforward
    }

    /// The errors of the last step.
    pub fn errors(&self) -> &ControlErrors {
        &self.errors
    }

    /// The null-space torque (4.29) of a redundant arm at (q, q̇): the PD pull toward the
    /// null-space target through the dynamically consistent projector.
    fn null_space_torque(
        &self,
        q: &[f64],
        qd: &[f64],
        m: &SMatrix<f64, N, N>,
        jt: &SMatrix<f64, N, 6>,
    ) -> Result<SVector<f64, N>> {
        let q_v = SVector::<f64, N>::from_fn(|i, _| q[i]);
        let qd_v = SVector::<f64, N>::from_fn(|i, _| qd[i]);
        let u_n = -(qd_v * self.params.null_kd) - (q_v - self.q_ref) * self.params.null_kp;
        let m_chol = m.cholesky().ok_or(ControlError::NonFinite("mass matrix"))?;
        let minv_jt: SMatrix<f64, N, 6> = m_chol.solve(jt);
        let lambda_chol = (jt.transpose() * minv_jt)
            .cholesky()
            .ok_or(ControlError::NonFinite("J M⁻¹ Jᵀ"))?;
        Ok(u_n - jt * lambda_chol.solve(&(minv_jt.transpose() * u_n)))
    }

    /// One controller period: joint torques for the state (q, q̇), the desired output and,
    /// with pose estimation, the filtered ICP estimate (fusion 4.15-4.17). Uses the model
    /// (nominal) for everything. Allocates nothing.
    pub fn step(
        &mut self,
        model: &Model,
        data: &mut Data,
        setup: &Setup,
        state: JointState<'_>,
        desired: &Desired,
        estimate: Option<&FilteredPose>,
    ) -> Result<&SVector<f64, N>> {
        let mut fk = forward_kinematics(model, data, state.q)?;
        self.step_at(&mut fk, setup, state.qd, desired, estimate)
    }

    /// The task-space command u (4.23) of the output `y` against `desired`, PID or PD
    /// with the errors (4.19)-(4.20), (4.25)-(4.26); the integrator steps (4.27).
    fn command(&mut self, y: &ToolOutput<N>, desired: &Desired) -> Vector6<f64> {
        // Errors (4.19)-(4.20), (4.25)-(4.26).
        let e_t = y.pose.translation.vector - desired.pose.translation.vector;
        let e_o = orientation_error(&y.pose.rotation, &desired.pose.rotation);
        let (v, w) = split(&y.twist);
        let (v_d, w_d) = split(&desired.twist);
        let (a_d, wd_d) = split(&desired.acceleration);
        let (gt, gr) = (&self.params.translation, &self.params.rotation);
        let pid = self.params.law == ControlLaw::Pid;
        let mut u = Vector6::zeros();
        for k in 0..3 {
            let it = if pid {
                gt.ki[k] * self.integral[k]
            } else {
                0.0
            };
            let ir = if pid {
                gr.ki[k] * self.integral[k + 3]
            } else {
                0.0
            };
            u[k] = a_d[k] - gt.kd[k] * (v[k] - v_d[k]) - gt.kp[k] * e_t[k] - it; // (4.23)
            u[k + 3] = wd_d[k] - gr.kd[k] * (w[k] - w_d[k]) - gr.kp[k] * e_o[k] - ir;
        }
        // Forward-Euler integrator (4.27).
        self.integral += join(e_t, e_o) * self.params.dt;
        self.errors = ControlErrors {
            translation: e_t,
            orientation: e_o,
        };
        u
    }

    /// The Cholesky factor of J Jᵀ, damped near a singularity: the damped pseudo-inverse
    /// J⁺ = Jᵀ (J Jᵀ + λ² 1)⁻¹ applied to a vector by one solve; √det(J Jᵀ) is the
    /// product of the factor's diagonal.
    fn damped_jjt(
        &self,
        j: &SMatrix<f64, 6, N>,
        jt: &SMatrix<f64, N, 6>,
    ) -> Result<nalgebra::Cholesky<f64, nalgebra::U6>> {
        let jjt: Matrix6<f64> = j * jt;
        let w0 = self.params.manipulability_threshold;
        let undamped = jjt.cholesky();
        let manip = undamped
            .as_ref()
            .map_or(0.0, |c| c.l_dirty().diagonal().product());
        let chol = match undamped {
            Some(c) if manip >= w0 => c,
            _ => {
                let lambda = self.params.max_damping * (1.0 - manip / w0);
                (jjt + Matrix6::identity() * (lambda * lambda))
                    .cholesky()
                    .ok_or(ControlError::NonFinite("J Jᵀ (singular configuration)"))?
            }
        };
        Ok(chol)
    }

    /// [`Controller::step`] at the configuration of `fk`, with joint velocities `qd` (the
    /// loop needs the nominal flange pose for the scan anyway; one FK then serves both).
    pub fn step_at(
        &mut self,
        fk: &mut Kinematics<'_>,
        setup: &Setup,
        qd: &[f64],
        desired: &Desired,
        estimate: Option<&FilteredPose>,
    ) -> Result<&SVector<f64, N>> {
        if fk.q().len() != N {
            return Err(ControlError::JointCount {
                got: fk.q().len(),
                expected: N,
            });
        }
        let nominal = tool_output_at::<N>(fk, setup, qd)?;
        let y = match estimate {
            Some(e) => fuse(&nominal, e),
            None => nominal,
        };
        let u = self.command(&y, desired);
        // Inverse dynamics (4.12): τ_R = C q̇ + g + M J⁺ (u - J̇ q̇).
        // NLE and CRBA reuse the transforms of the forward kinematics.
        fk.crba_and_nle(qd)?;
        let (nle, m) = (&fk.data().nle, &fk.data().mass_matrix);
        let nle = SVector::<f64, N>::from_fn(|i, _| nle[i]);
        let m = SMatrix::<f64, N, N>::from_fn(|i, j| m[(i, j)]);
        let j = &y.jacobian;
        let jt: SMatrix<f64, N, 6> = j.transpose();
        let chol = self.damped_jjt(j, &jt)?;
        let tau_r = nle + m * (jt * chol.solve(&(u - y.bias)));
        let (a_d, wd_d) = split(&desired.acceleration);
        let u_d = join(a_d, wd_d);
        self.tau_feedforward = nle + m * (jt * chol.solve(&(u_d - y.bias)));
        // Null space (4.28)-(4.29) with the dynamically consistent projector
        // (1 - Jᵀ J̄ᵀ), J̄ = M⁻¹ Jᵀ Λ, Λ = (J M⁻¹ Jᵀ)⁻¹, so τ_N adds no task-space acceleration
        // (the kinematic projector of (4.28) would leak into it through M⁻¹). With M
        // symmetric, J̄ᵀ u_N = Λ J M⁻¹ u_N: two Cholesky solves, no inverse.
        // A 6-joint arm has no null space: its projector is zero, the term is skipped.
        self.tau = if N > 6 {
            tau_r + self.null_space_torque(fk.q(), qd, &m, &jt)?
        } else {
            tau_r
        };
        if !self.tau.iter().all(|t| t.is_finite()) {
            return Err(ControlError::NonFinite("controller torque"));
        }
        Ok(&self.tau)
    }

    /// Resets the integrator.
    pub fn reset(&mut self) {
        self.integral = Vector6::zeros();
    }
}
