//! The cell's fixed frames in a bag's `/tf_static` against the config's. A replay takes the
//! sensor pose, the base and the workpiece's mounting from the config; where the bag's
//! static transforms say otherwise, every profile would be registered against the wrong
//! place, so each of those frames the bag has is compared and the offset reported.

use std::collections::HashMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use scanservo_ros2::msg::{TFMessage, Transform};
use serde::Serialize;

use crate::ros2_out::{BASE, WORKPIECE, WORLD};
use crate::scene::CellModel;

/// Offsets up to these count as agreeing (mm, deg): a pose written in float64 comes back
/// to 1e-12; one typed to the micrometre still agrees.
const AGREE_MM: f64 = 1e-3;
const AGREE_DEG: f64 = 1e-3;

/// One of the config's fixed frames, found in the bag's `/tf_static`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameCheck {
    /// The frame the pose is in.
    pub parent: String,
    /// The frame whose pose it is.
    pub child: String,
    /// How far the bag's pose of `child` in `parent` is from the config's: its
    /// translation (mm) and rotation angle (deg).
    pub offset_mm: f64,
    /// As `offset_mm` (deg).
    pub offset_deg: f64,
}

impl FrameCheck {
    /// Whether the bag and the config agree on the frame (to a micrometre and a
    /// thousandth of a degree).
    pub fn agrees(&self) -> bool {
        self.offset_mm <= AGREE_MM && self.offset_deg <= AGREE_DEG
    }
}

/// A bag's static transforms: for each child frame, its parent and its pose there (the
/// last one given per child, as tf2 keeps them).
#[derive(Debug, Default)]
pub(super) struct StaticFrames {
    parent_of: HashMap<String, (String, Isometry3<f64>)>,
}

impl StaticFrames {
    /// Takes the transforms of one `/tf_static` message (a quaternion that is not finite or
    /// zero leaves its transform out: it is no pose).
    pub(super) fn add(&mut self, message: &TFMessage) {
        for t in &message.transforms {
            if let Some(iso) = isometry(&t.transform) {
                let parent = t.header.frame_id.trim_start_matches('/').to_string();
                let child = t.child_frame_id.trim_start_matches('/').to_string();
                self.parent_of.insert(child, (parent, iso));
            }
        }
    }

    /// The pose of `frame` in `ancestor`, where `ancestor` is up the tree from `frame`.
    fn pose_in(&self, frame: &str, ancestor: &str) -> Option<Isometry3<f64>> {
        let mut pose = Isometry3::identity();
        let mut at = frame;
        // A tree has no longer chain than it has transforms; a loop ends there.
        for _ in 0..=self.parent_of.len() {
            if at == ancestor {
                return Some(pose);
            }
            let (parent, iso) = self.parent_of.get(at)?;
            pose = iso * pose;
            at = parent;
        }
        None
    }

    /// The config's fixed frames the bag has, each against the config: the base (as
    /// `base_link` and as the URDF's base link) in `world`; the sensor frame `sensor_frame`
    /// in `world`, or in the base where the tree has no `world`; the workpiece on the
    /// flange (`workpiece` in the flange's link).
    pub(super) fn check(&self, cell: &CellModel, sensor_frame: &str) -> Vec<FrameCheck> {
        let frames = cell.nominal.frames();
        let (iso_w_b, iso_w_s) = (cell.setup.iso_w_b, cell.iso_w_s);
        let mut bases = vec![BASE.to_string()];
        if frames[0].name != bases[0] {
            bases.push(frames[0].name.clone());
        }
        let mut expected: Vec<(&str, &str, Isometry3<f64>)> =
            bases.iter().map(|b| (WORLD, b.as_str(), iso_w_b)).collect();
        if !sensor_frame.is_empty() {
            let in_base = bases
                .iter()
                .find(|b| self.pose_in(sensor_frame, b).is_some());
            match in_base {
                Some(b) if self.pose_in(sensor_frame, WORLD).is_none() => {
                    expected.push((b, sensor_frame, iso_w_b.inverse() * iso_w_s));
                }
                _ => expected.push((WORLD, sensor_frame, iso_w_s)),
            }
        }
        let flange = &frames[cell.setup.flange].name;
        expected.push((flange, WORKPIECE, cell.setup.iso_e_o));
        expected
            .into_iter()
            .filter_map(|(parent, child, config)| {
                let bag = self.pose_in(child, parent)?;
                let d = config.inverse() * bag;
                Some(FrameCheck {
                    parent: parent.into(),
                    child: child.into(),
                    offset_mm: d.translation.vector.norm() * 1e3,
                    offset_deg: d.rotation.angle().to_degrees(),
                })
            })
            .collect()
    }
}

/// A transform message's pose; none where its quaternion is not finite or zero.
fn isometry(t: &Transform) -> Option<Isometry3<f64>> {
    let (v, r) = (&t.translation, &t.rotation);
    let q = Quaternion::new(r.w, r.x, r.y, r.z);
    let finite = [v.x, v.y, v.z].iter().all(|c| c.is_finite());
    (finite && q.norm().is_finite() && q.norm() > 0.0).then(|| {
        Isometry3::from_parts(
            Translation3::new(v.x, v.y, v.z),
            UnitQuaternion::from_quaternion(q),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use scanservo_ros2::msg::{Header, TransformStamped, Vector3};

    fn stamped(parent: &str, child: &str, x: f64, yaw: f64) -> TransformStamped {
        let iso = Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        stamped_at(parent, child, &iso)
    }

    fn stamped_at(parent: &str, child: &str, iso: &Isometry3<f64>) -> TransformStamped {
        let (t, q) = (iso.translation.vector, iso.rotation);
        TransformStamped {
            header: Header {
                frame_id: parent.into(),
                ..Header::default()
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                },
                rotation: scanservo_ros2::msg::Quaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                },
            },
        }
    }

    #[test]
    fn a_chain_composes_and_a_loop_or_a_stranger_resolves_to_none() {
        let mut frames = StaticFrames::default();
        frames.add(&TFMessage {
            transforms: vec![
                stamped("world", "a", 1.0, std::f64::consts::FRAC_PI_2),
                stamped("/a", "b", 2.0, 0.0),
                stamped("c", "d", 0.0, 0.0),
                stamped("d", "c", 0.0, 0.0),
            ],
        });
        // b is 2 m along a's x, which is world's y.
        let b = frames.pose_in("b", "world").unwrap();
        assert!((b.translation.vector - nalgebra::Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12);
        assert_eq!(frames.pose_in("b", "b"), Some(Isometry3::identity()));
        assert_eq!(frames.pose_in("c", "world"), None);
        assert_eq!(frames.pose_in("e", "world"), None);
        // The last transform given for a child is the one kept.
        frames.add(&TFMessage {
            transforms: vec![stamped("world", "a", 5.0, 0.0)],
        });
        let b = frames.pose_in("b", "world").unwrap();
        assert!((b.translation.vector - nalgebra::Vector3::new(7.0, 0.0, 0.0)).norm() < 1e-12);
    }

    /// A tree without `world`, the sensor on the robot's base: compared in the base, the
    /// config's sensor in W taken there; a millimetre off along the base's z is reported as
    /// one, and the base itself, not in the tree's `world`, is not compared.
    #[test]
    fn a_sensor_in_a_tree_without_world_is_compared_in_the_base() {
        let cell = CellModel::new(&crate::Scenario::preset("precision").unwrap()).unwrap();
        let iso_b_s = cell.setup.iso_w_b.inverse() * cell.iso_w_s;
        let mut frames = StaticFrames::default();
        frames.add(&TFMessage {
            transforms: vec![stamped_at(BASE, "scancontrol", &iso_b_s)],
        });
        let checks = frames.check(&cell, "scancontrol");
        assert_eq!(checks.len(), 1, "{checks:?}");
        assert_eq!(
            (checks[0].parent.as_str(), checks[0].child.as_str()),
            (BASE, "scancontrol")
        );
        assert!(
            checks[0].offset_mm < 1e-9 && checks[0].agrees(),
            "{checks:?}"
        );
        let moved = Isometry3::translation(0.0, 0.0, 1e-3) * iso_b_s;
        frames.add(&TFMessage {
            transforms: vec![stamped_at(BASE, "scancontrol", &moved)],
        });
        let checks = frames.check(&cell, "scancontrol");
        assert!(
            (checks[0].offset_mm - 1.0).abs() < 1e-9 && !checks[0].agrees(),
            "{checks:?}"
        );
    }
}
