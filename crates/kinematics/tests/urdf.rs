//! URDF loading: a hand-written planar 2R arm with fixed joints, rpy origins and a rotated
//! inertial frame against its hand-derived M(q) and g(q); every malformed case returns the
//! error that names its culprit.

use scanservo_kinematics::*;

const L1: f64 = 0.4;
const C1: f64 = 0.15;
const C2: f64 = 0.2;
const M1: f64 = 2.0;
const ME: f64 = 0.5;
const M2: f64 = 1.5;
const I1: f64 = 0.01;
const IE: f64 = 0.002;
const I2B: f64 = 0.03; // the inertia that ends up about link 2's joint axis

/// world --fixed(z 0.5, Rx 90deg)--> base --j1--> link1 --fixed(l1, Rz 90)--> elbow
/// --j2(Rz -90)--> link2 --fixed--> tool. Both axes are horizontal (world -y), so the arm
/// moves in the x-z plane: a positive angle lifts it.
fn planar_urdf() -> String {
    format!(
        r#"<robot name="planar">
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0 0 0.5" rpy="1.5707963267948966 0 0"/></joint>
  <link name="base"><inertial><mass value="10"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <link name="link1"><inertial><origin xyz="{C1} 0 0"/><mass value="{M1}"/>
    <inertia ixx="{I1}" ixy="0" ixz="0" iyy="{I1}" iyz="0" izz="{I1}"/></inertial></link>
  <joint name="elbow_mount" type="fixed"><parent link="link1"/><child link="elbow"/>
    <origin xyz="{L1} 0 0" rpy="0 0 1.5707963267948966"/></joint>
  <link name="elbow"><inertial><mass value="{ME}"/><inertia ixx="{IE}" ixy="0" ixz="0" iyy="{IE}" iyz="0" izz="{IE}"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="elbow"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="0 0 -1.5707963267948966"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <link name="link2"><inertial><origin xyz="{C2} 0 0" rpy="1.5707963267948966 0 0"/><mass value="{M2}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="{I2B}" iyz="0" izz="0.05"/></inertial></link>
  <joint name="tool_mount" type="fixed"><parent link="link2"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
  <link name="tool"/>
</robot>"#
    )
}

#[test]
fn planar_arm_matches_hand_derived_mass_matrix_and_gravity() {
    let m = Model::from_urdf_str(&planar_urdf(), "world", "tool").unwrap();
    assert_eq!(m.nq(), 2);
    let mut d = Data::new(&m);
    let g = STANDARD_GRAVITY;
    for (q1, q2) in [(0.0, 0.0), (0.3, -0.7), (1.2, 2.0), (-2.5, 0.4)] {
        let q = [q1, q2];
        let mm = crba(&m, &mut d, &q).unwrap().clone();
        let (c2c, m11) = (q2.cos(), I1 + M1 * C1 * C1 + IE + ME * L1 * L1);
        let e11 = m11 + I2B + M2 * (L1 * L1 + C2 * C2 + 2.0 * L1 * C2 * c2c);
        let e12 = I2B + M2 * (C2 * C2 + L1 * C2 * c2c);
        let e22 = I2B + M2 * C2 * C2;
        assert!(
            (mm[(0, 0)] - e11).abs() < 1e-12
                && (mm[(0, 1)] - e12).abs() < 1e-12
                && (mm[(1, 1)] - e22).abs() < 1e-12,
            "{mm}"
        );
        let gv = gravity(&m, &mut d, &q).unwrap();
        let e1 = g * ((M1 * C1 + ME * L1 + M2 * L1) * q1.cos() + M2 * C2 * (q1 + q2).cos());
        let e2 = g * M2 * C2 * (q1 + q2).cos();
        assert!(
            (gv[0] - e1).abs() < 1e-12 && (gv[1] - e2).abs() < 1e-12,
            "{gv} vs {e1} {e2}"
        );
        // The tool frame (fixed child of link 2) lies 0.3 m along link 2.
        let tip = tip_pose(&m, &mut d, &q).unwrap();
        let ex = L1 * q1.cos() + 0.3 * (q1 + q2).cos();
        let ez = 0.5 + L1 * q1.sin() + 0.3 * (q1 + q2).sin();
        assert!(
            (tip.translation.x - ex).abs() < 1e-12
                && (tip.translation.z - ez).abs() < 1e-12
                && tip.translation.y.abs() < 1e-12
        );
    }
    // The merged links stay available as frames.
    assert!(m.frame_id("elbow").is_ok() && m.frame_id("base").is_ok());
}

#[test]
fn bundled_iiwa_has_datasheet_limits() {
    let m = Model::iiwa14();
    let pos: [f64; 7] = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0];
    let eff = [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0];
    for (j, (p, e)) in m.joints().iter().zip(pos.iter().zip(eff)) {
        assert!(
            (j.upper - p.to_radians()).abs() < 1e-12 && (j.lower + p.to_radians()).abs() < 1e-12
        );
        assert_eq!(j.effort_limit, e);
    }
    let total: f64 = m.inertias().iter().map(|b| b.mass).sum();
    assert!((total - 25.61).abs() < 1e-9, "moving mass {total}");
}

fn err(text: &str, base: &str, tip: &str) -> KinematicsError {
    Model::from_urdf_str(text, base, tip).unwrap_err()
}

fn two_links(joint_type: &str, mass: &str, inertia: &str) -> String {
    format!(
        r#"<robot name="r"><link name="a"/>
  <joint name="j" type="{joint_type}"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="b"><inertial><mass value="{mass}"/><inertia {inertia}/></inertial></link></robot>"#
    )
}

const GOOD_INERTIA: &str = r#"ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1""#;

#[test]
fn malformed_urdfs_name_their_culprit() {
    assert!(matches!(
        err("<robot", "a", "b"),
        KinematicsError::Urdf { .. }
    ));
    let ok = two_links("revolute", "1", GOOD_INERTIA);
    assert!(Model::from_urdf_str(&ok, "a", "b").is_ok());
    assert_eq!(
        err(&ok, "a", "zz"),
        KinematicsError::MissingLink("zz".into())
    );
    assert!(matches!(
        err(&ok, "b", "a"),
        KinematicsError::NotAChain { .. }
    ));
    assert!(
        matches!(err(&two_links("floating", "1", GOOD_INERTIA), "a", "b"), KinematicsError::UnsupportedJoint { ref joint, .. } if joint == "j")
    );
    assert!(matches!(
        err(&two_links("planar", "1", GOOD_INERTIA), "a", "b"),
        KinematicsError::UnsupportedJoint { .. }
    ));
    assert!(
        matches!(err(&two_links("revolute", "-1", GOOD_INERTIA), "a", "b"), KinematicsError::NonPositiveMass { ref link, .. } if link == "b")
    );
    assert!(matches!(
        err(&two_links("revolute", "0", GOOD_INERTIA), "a", "b"),
        KinematicsError::NonPositiveMass { .. }
    ));
    let bad = r#"ixx="1" ixy="0" ixz="0" iyy="-1" iyz="0" izz="1""#;
    assert!(
        matches!(err(&two_links("revolute", "1", bad), "a", "b"), KinematicsError::InertiaNotPositiveDefinite { ref link, .. } if link == "b")
    );
    let nan = r#"ixx="nan" ixy="0" ixz="0" iyy="1" iyz="0" izz="1""#;
    assert!(matches!(
        err(&two_links("revolute", "1", nan), "a", "b"),
        KinematicsError::NonFinite { .. }
    ));
    let fixed_only = two_links("fixed", "1", GOOD_INERTIA);
    assert!(matches!(
        err(&fixed_only, "a", "b"),
        KinematicsError::NoJoints { .. }
    ));
    let zero_axis = ok.replace(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#);
    assert!(matches!(
        err(&zero_axis, "a", "b"),
        KinematicsError::InvalidAxis { .. }
    ));
    let no_limit = ok.replace(
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
        "",
    );
    assert!(matches!(
        err(&no_limit, "a", "b"),
        KinematicsError::InvalidLimit { .. }
    ));
    let dangling = ok.replace(r#"<child link="b"/>"#, r#"<child link="c"/>"#);
    assert!(matches!(
        err(&dangling, "a", "b"),
        KinematicsError::NotAChain { .. }
    ));
    assert!(matches!(
        Model::from_urdf_file("/nonexistent/robot.urdf", "a", "b"),
        Err(KinematicsError::Urdf { .. })
    ));
}

#[test]
fn continuous_and_prismatic_joints_load() {
    let cont = two_links("continuous", "1", GOOD_INERTIA);
    let m = Model::from_urdf_str(&cont, "a", "b").unwrap();
    assert!(m.joints()[0].upper.is_infinite());
    let pri = two_links("prismatic", "1", GOOD_INERTIA);
    let m = Model::from_urdf_str(&pri, "a", "b").unwrap();
    assert_eq!(m.joints()[0].kind, JointType::Prismatic);
    let mut d = Data::new(&m);
    // A prismatic joint pushing 1 kg straight up holds it with exactly m g.
    assert!((gravity(&m, &mut d, &[0.3]).unwrap()[0] - STANDARD_GRAVITY).abs() < 1e-12);
    assert!((crba(&m, &mut d, &[0.3]).unwrap()[(0, 0)] - 1.0).abs() < 1e-12);
}
