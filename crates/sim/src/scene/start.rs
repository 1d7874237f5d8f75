//! The initial configuration: the tool on the course's start, on the branch of the arm's
//! redundancy that can follow the whole course.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use scanservo_control::{Path, Setup};
use scanservo_kinematics::{Data, IkParams, Model, inverse_kinematics};

use super::course::Course;
use crate::error::{Result, SimError};

/// Seeds of the IK search for the start: a fixed spread over ±1.2 rad per joint, enough to
/// find every branch of a 7-joint arm's redundancy at one tool pose.
const SEEDS: usize = 48;

/// Iterations of each IK solve (its default is for warm starts along a course).
const IK_ITERATIONS: usize = 500;

/// Two IK solutions closer than this (rad, every joint) are the same branch.
const SAME_BRANCH: f64 = 1e-3;

/// The course is checked at flange targets about this far apart (m).
const CHECK_SPACING: f64 = 0.005;

/// The margin to the joint limits (a fraction of each joint's range) a branch keeps along
/// the whole course: 95 % of the range at most.
const MIN_MARGIN: f64 = 0.05;

/// The initial configuration of `nominal` for the course `path` in the cell `setup`: the
/// tool on the path start, null space pulled toward q = 0. The arm's redundancy leaves
/// several branches. Of those that can follow the whole path (each distinct solution is
/// followed by warm-started IK with the null space holding it, as the controller's does)
/// within 95 % of every joint's range, the one farthest from the joint limits at the start
/// is kept.
pub(super) fn initial_configuration(
    nominal: &Model,
    course: &Course,
    setup: &Setup,
) -> Result<Vec<f64>> {
    let path = &course.path;
    let search = Search {
        nominal,
        path,
        iso_b_t: setup.iso_w_b.inverse() * setup.iso_w_t,
        params: IkParams {
            max_iterations: IK_ITERATIONS,
            ..IkParams::default()
        },
    };
    let mut data = Data::new(nominal);
    let mut candidates = search.branches(&mut data);
    if candidates.is_empty() {
        return Err(SimError::Setup(
            "inverse kinematics found no configuration that puts the tool on the path start".into(),
        ));
    }
    // Flange targets every 5 mm or so along the course, shared by all candidates.
    let length = course.length;
    let samples = ((length / CHECK_SPACING).ceil() as usize).max(1);
    let at = |i: usize| length * i as f64 / samples as f64;
    let targets: Vec<Isometry3<f64>> = (1..=samples).map(|i| search.flange_at(at(i))).collect();
    // Largest start margin first (a stable sort keeps the search order among ties): the
    // first branch that follows the course is the one kept, and the rest need no check.
    candidates.sort_by(|a, b| search.margin(b).total_cmp(&search.margin(a)));
    let mut farthest: Option<Stuck> = None;
    for q_start in candidates {
        match search.follows(&q_start, &targets, &mut data) {
            Ok(()) => return Ok(q_start),
            Err(stuck) if farthest.as_ref().is_none_or(|f| stuck.target > f.target) => {
                farthest = Some(stuck);
            }
            Err(_) => {}
        }
    }
    let Some(stuck) = farthest else {
        return Err(SimError::Setup(
            "no inverse-kinematics branch to check".into(),
        ));
    };
    let p = at(stuck.target + 1);
    let why = match stuck.joint {
        Some((j, q)) => format!(
            "joint {} would reach {:.1} deg, beyond 95 % of its range (±{:.1} deg)",
            j + 1,
            q.to_degrees(),
            nominal.joints()[j].upper.to_degrees()
        ),
        None => "inverse kinematics finds no configuration there".into(),
    };
    Err(SimError::Setup(format!(
        "the arm cannot follow the course: every inverse-kinematics branch from its start \
         stops by {p:.3} m ({}): {why}",
        course.section_at(p).name
    )))
}

/// Where a branch stopped following the course: the target it could not reach, and the
/// joint that would leave the margin there (None: IK found no solution).
struct Stuck {
    target: usize,
    joint: Option<(usize, f64)>,
}

/// What the search for the start needs.
struct Search<'a> {
    nominal: &'a Model,
    path: &'a Path,
    /// The tool in the base.
    iso_b_t: Isometry3<f64>,
    params: IkParams,
}

impl Search<'_> {
    /// The flange pose in the base that puts the tool on the path at arc length `p`.
    fn flange_at(&self, p: f64) -> Isometry3<f64> {
        let f = self.path.frame(p);
        let iso_o_k = Isometry3::from_parts(
            Translation3::from(f.position),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.rotation)),
        );
        self.iso_b_t * iso_o_k.inverse()
    }

    /// The smallest margin of `q` to the joint limits (a fraction of each range).
    fn margin(&self, q: &[f64]) -> f64 {
        self.nominal
            .joints()
            .iter()
            .zip(q)
            .map(|(j, q)| 1.0 - (q / j.upper).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// The distinct IK solutions at the path start from the fixed seeds, null space pulled
    /// toward q = 0.
    fn branches(&self, data: &mut Data) -> Vec<Vec<f64>> {
        let nq = self.nominal.nq();
        let start = self.flange_at(0.0);
        let mut candidates: Vec<Vec<f64>> = Vec::new();
        for k in 0..SEEDS {
            let g: Vec<f64> = (0..nq)
                .map(|j| ((k * 7 + j * 3) % 11) as f64 / 10.0 * 2.4 - 1.2)
                .collect();
            let tip = self.nominal.tip();
            let rest = vec![0.0; nq];
            let found = inverse_kinematics(
                self.nominal,
                data,
                tip,
                &start,
                &g,
                Some(&rest),
                &self.params,
            );
            let Ok(q) = found else {
                continue;
            };
            let q = q.as_slice().to_vec();
            let distinct = |c: &Vec<f64>| {
                let far = c.iter().zip(&q).map(|(a, b)| (a - b).abs());
                far.fold(0.0, f64::max) > SAME_BRANCH
            };
            if candidates.iter().all(distinct) {
                candidates.push(q);
            }
        }
        candidates
    }

    /// Whether warm-started IK from `q_start`, its null space held there, reaches every
    /// flange target of `targets` in turn within the margin; else where it stops.
    fn follows(
        &self,
        q_start: &[f64],
        targets: &[Isometry3<f64>],
        data: &mut Data,
    ) -> std::result::Result<(), Stuck> {
        let mut q = q_start.to_vec();
        let tip = self.nominal.tip();
        for (target, iso_b_e) in targets.iter().enumerate() {
            let next = inverse_kinematics(
                self.nominal,
                data,
                tip,
                iso_b_e,
                &q,
                Some(q_start),
                &self.params,
            )
            .map_err(|_| Stuck {
                target,
                joint: None,
            })?;
            if self.margin(next.as_slice()) <= MIN_MARGIN {
                let joints = self.nominal.joints().iter().zip(next.iter());
                let (j, q) = joints
                    .enumerate()
                    .map(|(j, (limit, q))| (j, *q, 1.0 - (q / limit.upper).abs()))
                    .min_by(|a, b| a.2.total_cmp(&b.2))
                    .map(|(j, q, _)| (j, q))
                    .unwrap_or((0, 0.0));
                return Err(Stuck {
                    target,
                    joint: Some((j, q)),
                });
            }
            q.copy_from_slice(next.as_slice());
        }
        Ok(())
    }
}
