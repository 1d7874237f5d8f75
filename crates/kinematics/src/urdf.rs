//! Loading a [`Model`] from URDF with `urdf-rs`.
//!
//! The chain between a base and a tip link becomes the model. Fixed joints are merged into
//! their parent body (inertia lumped with the parallel-axis theorem, the link kept as a
//! frame), so does any subtree hanging off the chain by fixed joints only. Branches that
//! start with a movable joint off the chain are not part of a serial model and are left out.

use std::collections::HashMap;

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Translation3, Vector3};
use urdf_rs::{JointType as UJointType, Robot};

use crate::error::{KinematicsError, Result};
use crate::inertia::Inertia;
use crate::model::{Frame, Joint, JointType, Model, link_frame, rpy_matrix};

/// The bundled iiwa 14 R820 URDF (Table 2.1 frames).
pub const IIWA14_URDF: &str = include_str!("../data/iiwa14.urdf");

impl Model {
    /// Loads the chain `base` → `tip` from a URDF file.
    pub fn from_urdf_file(
        path: impl AsRef<std::path::Path>,
        base: &str,
        tip: &str,
    ) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| KinematicsError::Urdf {
            source_name: path.display().to_string(),
            message: e.to_string(),
        })?;
        from_text(&text, &path.display().to_string(), base, tip)
    }

    /// Loads the chain `base` → `tip` from URDF text.
    pub fn from_urdf_str(text: &str, base: &str, tip: &str) -> Result<Self> {
        from_text(text, "<string>", base, tip)
    }

    /// The KUKA LBR iiwa 14 R820 with the thesis's Table 2.1 frames, base `iiwa_link_0`,
    /// tip (flange E) `iiwa_link_ee`.
    pub fn iiwa14() -> Self {
        // The bundled file is checked by the tests; failing here is a build defect.
        Self::from_urdf_str(IIWA14_URDF, "iiwa_link_0", "iiwa_link_ee")
            .expect("bundled iiwa14.urdf is valid")
    }
}

fn from_text(text: &str, source_name: &str, base: &str, tip: &str) -> Result<Model> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| KinematicsError::Urdf {
        source_name: source_name.to_string(),
        message: e.to_string(),
    })?;
    build(&robot, base, tip)
}

fn pose(what: &str, p: &urdf_rs::Pose) -> Result<IsometryMatrix3<f64>> {
    if p.xyz.iter().chain(p.rpy.iter()).any(|v| !v.is_finite()) {
        return Err(KinematicsError::NonFinite {
            what: format!("origin of {what}"),
        });
    }
    Ok(IsometryMatrix3::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        Rotation3::from_matrix_unchecked(rpy_matrix(*p.rpy)),
    ))
}

/// The inertia of a link in its own frame, validated.
fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia> {
    let ui = &link.inertial;
    let m = ui.mass.value;
    let i = &ui.inertia;
    let tensor = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    if !m.is_finite() || tensor.iter().any(|v| !v.is_finite()) {
        return Err(KinematicsError::NonFinite {
            what: format!("inertial of link `{}`", link.name),
        });
    }
    if m == 0.0 && tensor.iter().all(|v| *v == 0.0) {
        return Ok(Inertia::zero()); // a massless frame (no <inertial> element)
    }
    if m <= 0.0 {
        return Err(KinematicsError::NonPositiveMass {
            link: link.name.clone(),
            mass: m,
        });
    }
    let origin = pose(&format!("inertial of link `{}`", link.name), &ui.origin)?;
    let local = Inertia::new(m, Vector3::zeros(), tensor);
    if !local.is_positive_definite() {
        let mut flat = [0.0; 9];
        flat.copy_from_slice(tensor.transpose().as_slice());
        return Err(KinematicsError::InertiaNotPositiveDefinite {
            link: link.name.clone(),
            inertia: flat,
        });
    }
    Ok(local.transformed(origin.rotation.matrix(), &origin.translation.vector))
}

/// The joints from `base` down to `tip`, in order: each link the child of one joint, the
/// tip below the base, no cycle.
fn chain<'r>(
    robot: &'r Robot,
    links: &HashMap<&str, &urdf_rs::Link>,
    base: &str,
    tip: &str,
) -> Result<Vec<&'r urdf_rs::Joint>> {
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &robot.joints {
        for end in [&j.parent.link, &j.child.link] {
            if !links.contains_key(end.as_str()) {
                return Err(KinematicsError::NotAChain {
                    base: base.into(),
                    tip: tip.into(),
                    reason: format!("joint `{}` refers to missing link `{}`", j.name, end),
                });
            }
        }
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return Err(KinematicsError::NotAChain {
                base: base.into(),
                tip: tip.into(),
                reason: format!(
                    "link `{}` is the child of more than one joint",
                    j.child.link
                ),
            });
        }
    }
    // Walk from the tip up to the base.
    let mut chain: Vec<&urdf_rs::Joint> = Vec::new();
    let mut link = tip;
    while link != base {
        let j = parent_joint
            .get(link)
            .ok_or_else(|| KinematicsError::NotAChain {
                base: base.into(),
                tip: tip.into(),
                reason: format!(
                    "link `{link}` has no parent joint, and `{base}` is not above `{tip}`"
                ),
            })?;
        chain.push(j);
        link = j.parent.link.as_str();
        if chain.len() > robot.joints.len() {
            return Err(KinematicsError::NotAChain {
                base: base.into(),
                tip: tip.into(),
                reason: "the joints form a cycle".into(),
            });
        }
    }
    chain.reverse();
    Ok(chain)
}

fn build(robot: &Robot, base: &str, tip: &str) -> Result<Model> {
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for name in [base, tip] {
        if !links.contains_key(name) {
            return Err(KinematicsError::MissingLink(name.to_string()));
        }
    }
    let chain = chain(robot, &links, base, tip)?;

    let mut joints = Vec::new();
    let mut bodies: Vec<Inertia> = Vec::new();
    let mut frames = vec![link_frame(base, None, IsometryMatrix3::identity())];
    let on_chain: std::collections::HashSet<&str> = chain
        .iter()
        .map(|j| j.child.link.as_str())
        .chain(std::iter::once(base))
        .collect();
    // Pose of the current link in the current body frame (identity right after a movable joint).
    let mut link_in_body = IsometryMatrix3::identity();
    let mut body: Option<usize> = None;
    for j in &chain {
        let origin = pose(&format!("joint `{}`", j.name), &j.origin)?;
        let placed = link_in_body * origin;
        match movable_joint(j, placed)? {
            None => link_in_body = placed,
            Some(joint) => {
                joints.push(joint);
                bodies.push(Inertia::zero());
                body = Some(bodies.len() - 1);
                link_in_body = IsometryMatrix3::identity();
            }
        }
        let child = j.child.link.as_str();
        frames.push(link_frame(child, body, link_in_body));
        if let Some(b) = body {
            let inertia = link_inertia(links[child])?;
            add_inertia(&mut bodies[b], &inertia, &link_in_body);
        } else {
            link_inertia(links[child])?;
        }
        // Subtrees fixed to this link (off the chain, or beyond the tip) are lumped in.
        let tree = Tree {
            robot,
            links: &links,
            on_chain: &on_chain,
        };
        lump_fixed_subtree(&tree, child, body, link_in_body, &mut bodies, &mut frames)?;
    }
    if joints.is_empty() {
        return Err(KinematicsError::NoJoints {
            base: base.into(),
            tip: tip.into(),
        });
    }
    let tip_id = frames
        .iter()
        .position(|f| f.name == tip)
        .unwrap_or(frames.len() - 1);
    Ok(Model::new(
        robot.name.clone(),
        joints,
        bodies,
        frames,
        tip_id,
    ))
}

/// The joint of URDF joint `j` placed at `placement` in its parent body: None for a fixed
/// one (merged into the body), an error naming it for a kind the model has not.
fn movable_joint(j: &urdf_rs::Joint, placement: IsometryMatrix3<f64>) -> Result<Option<Joint>> {
    let kind = match j.joint_type {
        UJointType::Fixed => return Ok(None),
        UJointType::Revolute | UJointType::Continuous => JointType::Revolute,
        UJointType::Prismatic => JointType::Prismatic,
        _ => {
            return Err(KinematicsError::UnsupportedJoint {
                joint: j.name.clone(),
                kind: format!("{:?}", j.joint_type).to_lowercase(),
            });
        }
    };
    let axis = Vector3::from(*j.axis.xyz);
    let mut joint = Joint::new(j.name.clone(), kind, axis, placement)?;
    set_limits(&mut joint, j)?;
    Ok(Some(joint))
}

fn add_inertia(body: &mut Inertia, link: &Inertia, link_in_body: &IsometryMatrix3<f64>) {
    if link.mass > 0.0 {
        let moved = link.transformed(
            link_in_body.rotation.matrix(),
            &link_in_body.translation.vector,
        );
        *body = body.combined(&moved);
    }
}

/// The URDF's links by name and the links on the base-tip chain.
struct Tree<'a> {
    robot: &'a Robot,
    links: &'a HashMap<&'a str, &'a urdf_rs::Link>,
    on_chain: &'a std::collections::HashSet<&'a str>,
}

fn lump_fixed_subtree(
    tree: &Tree<'_>,
    link: &str,
    body: Option<usize>,
    link_in_body: IsometryMatrix3<f64>,
    bodies: &mut [Inertia],
    frames: &mut Vec<Frame>,
) -> Result<()> {
    for j in tree
        .robot
        .joints
        .iter()
        .filter(|j| j.parent.link == link && j.joint_type == UJointType::Fixed)
    {
        let child = j.child.link.as_str();
        if tree.on_chain.contains(child) {
            continue;
        }
        let iso = link_in_body * pose(&format!("joint `{}`", j.name), &j.origin)?;
        frames.push(link_frame(child, body, iso));
        let inertia = link_inertia(tree.links[child])?;
        if let Some(b) = body {
            add_inertia(&mut bodies[b], &inertia, &iso);
        }
        lump_fixed_subtree(tree, child, body, iso, bodies, frames)?;
    }
    Ok(())
}

fn set_limits(joint: &mut Joint, j: &urdf_rs::Joint) -> Result<()> {
    let l = &j.limit;
    if [l.lower, l.upper, l.effort, l.velocity]
        .iter()
        .any(|v| v.is_nan())
    {
        return Err(KinematicsError::NonFinite {
            what: format!("limit of joint `{}`", j.name),
        });
    }
    if l.effort < 0.0 || l.velocity < 0.0 {
        return Err(KinematicsError::InvalidLimit {
            joint: j.name.clone(),
            reason: "negative effort or velocity limit".into(),
        });
    }
    let positive_or_inf = |v: f64| if v > 0.0 { v } else { f64::INFINITY };
    joint.effort_limit = positive_or_inf(l.effort);
    joint.velocity_limit = positive_or_inf(l.velocity);
    if j.joint_type == UJointType::Continuous {
        return Ok(());
    }
    let missing = l.lower == 0.0 && l.upper == 0.0 && l.effort == 0.0 && l.velocity == 0.0;
    if missing {
        return Err(KinematicsError::InvalidLimit {
            joint: j.name.clone(),
            reason: "revolute and prismatic joints need a <limit> element with lower < upper"
                .into(),
        });
    }
    if l.lower > l.upper {
        return Err(KinematicsError::InvalidLimit {
            joint: j.name.clone(),
            reason: format!("lower {} > upper {}", l.lower, l.upper),
        });
    }
    joint.lower = l.lower;
    joint.upper = l.upper;
    Ok(())
}
