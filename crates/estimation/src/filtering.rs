//! [`FilteringEstimator`], the thesis's estimator: each profile registered by the ICP
//! warm-started from the last result (3.27)-(3.28), the results smoothed by the
//! second-order pose filter of Table 3.2 (3.23)-(3.26).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Isometry3, Point3};
use scanservo_control::{PoseFilter, PoseFilterParams};
use scanservo_icp::{IcpParams, Target, Workspace, register};
use scanservo_kinematics::Kinematics;

use crate::cost::{CostModel, Work};
use crate::error::{EstimationError, Result};
use crate::estimator::{Estimator, Output, Registrar, Split, measure_at_once};
use crate::measurement::{Estimate, IcpRecord, JointTorques, ProfileMeasurement, RegistrationMode};

/// The thesis's estimator: ApPzE (or any variant) warm-started from the last result, and
/// the pose filter of Table 3.2 on the results.
pub struct FilteringEstimator {
    registrar: WarmStartedIcp,
    output: FilteredOutput,
    update: Option<Isometry3<f64>>,
}

/// The registrar of [`FilteringEstimator`]: the ICP from the last estimate (3.27).
pub struct WarmStartedIcp {
    target: Arc<Target>,
    icp: IcpParams,
    ws: Workspace,
    points: Vec<Point3<f64>>,
    /// The warm start (3.27): the last registration with an estimate.
    h_icp: Isometry3<f64>,
    /// The prices of its work (its records' `cost_us`).
    cost: CostModel,
}

/// The output of [`FilteringEstimator`]: the pose filter (3.23)-(3.26) on the registrations
/// applied so far.
pub struct FilteredOutput {
    params: PoseFilterParams,
    filter: PoseFilter,
    started: bool,
}

impl FilteringEstimator {
    /// The estimator of the workpiece `target` with the ICP's settings `icp` and the pose
    /// filter's `filter`; `profile_points` the most valid points a profile has (its buffers
    /// are sized for them).
    pub fn new(
        target: Arc<Target>,
        icp: IcpParams,
        filter: PoseFilterParams,
        profile_points: usize,
    ) -> Self {
        Self {
            registrar: WarmStartedIcp {
                target,
                icp,
                ws: Workspace::with_capacity(profile_points),
                points: Vec::with_capacity(profile_points),
                h_icp: Isometry3::identity(),
                cost: CostModel::default(),
            },
            output: FilteredOutput {
                params: filter,
                filter: PoseFilter::new(&filter, &Isometry3::identity()),
                started: false,
            },
            update: None,
        }
    }
}

impl FilteringEstimator {
    /// Prices its work with `cost` (its records' `cost_us`; the default prices otherwise).
    /// The thesis's estimator has no budget: each registration runs its iterations (3.20).
    pub fn set_cost_model(&mut self, cost: CostModel) {
        self.registrar.cost = cost;
    }
}

impl Registrar<Option<Isometry3<f64>>> for WarmStartedIcp {
    fn register(
        &mut self,
        m: &ProfileMeasurement<'_>,
        update: &mut Option<Isometry3<f64>>,
    ) -> Result<IcpRecord> {
        m.points_in_o(&mut self.points);
        let started = Instant::now();
        let reg = register(
            &self.target,
            &self.points,
            &self.h_icp,
            &self.icp,
            &mut self.ws,
        )
        .map_err(|source| EstimationError::Registration {
            time: m.time,
            source,
        })?;
        let accepted = reg.status.has_estimate();
        if accepted {
            self.h_icp = reg.transform;
        }
        *update = accepted.then_some(reg.transform);
        let compute = started.elapsed().as_secs_f64();
        let mut work = Work::default();
        work.add_registration(&reg, self.points.len(), &self.icp);
        Ok(IcpRecord::of(
            m.time,
            self.points.len(),
            &reg,
            compute,
            accepted,
            None,
            RegistrationMode::Tracking,
        )
        .priced(work, &self.cost))
    }
}

impl Output<Option<Isometry3<f64>>> for FilteredOutput {
    fn new_update(&self) -> Option<Isometry3<f64>> {
        None
    }

    /// (3.23d): the filter starts at rest at its first input; later inputs are steps.
    fn apply(&mut self, update: &Option<Isometry3<f64>>) {
        let Some(pose) = update else {
            return;
        };
        if self.started {
            self.filter.set_input(pose);
        } else {
            self.filter = PoseFilter::new(&self.params, pose);
            self.started = true;
        }
    }

    fn tick(&mut self, _: f64, _: &Kinematics<'_>, _: JointTorques<'_>) -> Estimate {
        self.filter.step();
        Estimate {
            correction: self.filter.output(),
            covariance: None,
            residual: None,
        }
    }

    fn calibrated_model(&self) -> Option<&scanservo_kinematics::Model> {
        None
    }
}

impl Split for FilteringEstimator {
    type Update = Option<Isometry3<f64>>;

    fn halves(
        &mut self,
    ) -> (
        &mut dyn Registrar<Self::Update>,
        &mut dyn Output<Self::Update>,
    ) {
        (&mut self.registrar, &mut self.output)
    }
}

impl Estimator for FilteringEstimator {
    fn measure(&mut self, m: &ProfileMeasurement<'_>) -> Result<IcpRecord> {
        measure_at_once(&mut self.registrar, &mut self.output, &mut self.update, m)
    }

    fn tick(&mut self, time: f64, nominal: &Kinematics<'_>, torques: JointTorques<'_>) -> Estimate {
        self.output.tick(time, nominal, torques)
    }
}
