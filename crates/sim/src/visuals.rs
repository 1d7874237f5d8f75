//! The robot's URDF `<visual>` elements as Foxglove scene entities, each fixed in the `/tf`
//! frame of the body its link belongs to (a link merged into its parent by a fixed joint is
//! drawn in the parent's frame at its placement). Boxes, cylinders, capsules and spheres
//! become primitives; a mesh file is embedded when it can be found (`package://NAME/...`
//! in the directories of `ROS_PACKAGE_PATH` or above the URDF, `file://...`, or a path
//! relative to the URDF), else its URL is left to the Foxglove app to resolve.

use std::path::{Path, PathBuf};

use foxglove::bytes::Bytes;
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, ModelPrimitive, SceneEntity, SpherePrimitive,
    Vector3 as FgVector3,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use scanservo_kinematics::Model;

use crate::foxglove_msgs::{entity, pose};

/// What a URDF's visuals give: an entity per drawn link, and what could not be drawn.
#[derive(Debug, Default)]
pub struct Visuals {
    /// One entity per link with visuals, frame-locked in its body's frame.
    pub entities: Vec<SceneEntity>,
    /// A sentence per visual that is drawn differently than the URDF says, or not at all.
    pub warnings: Vec<String>,
    /// Mesh files not found, left to the Foxglove app to load from their URLs.
    pub missing: Vec<String>,
}

impl Visuals {
    /// The warnings, the missing files summed up in one.
    pub fn report(&self) -> Vec<String> {
        let mut lines = self.warnings.clone();
        if let Some(first) = self.missing.first() {
            lines.push(format!(
                "robot visuals: {} mesh file(s) not found in ROS_PACKAGE_PATH or above or \
                 beside the URDF (`{first}`{}); the Foxglove app is left to load them from \
                 their URLs",
                self.missing.len(),
                if self.missing.len() > 1 { ", ..." } else { "" }
            ));
        }
        lines
    }
}

/// The default colour of a visual without a material (the skeleton's is orange).
const GREY: Color = Color {
    r: 0.75,
    g: 0.75,
    b: 0.78,
    a: 1.0,
};

/// The visuals of the URDF `text` (read from `urdf_path`) for `model`'s links, whose bodies
/// are named `body_frames` in `/tf` (the base is `B`). `package_paths` are searched for
/// `package://` meshes.
pub fn robot_visuals(
    text: &str,
    urdf_path: &Path,
    model: &Model,
    body_frames: &[String],
    package_paths: &[PathBuf],
) -> Visuals {
    let mut out = Visuals::default();
    let robot = match urdf_rs::read_from_string(text) {
        Ok(robot) => robot,
        Err(e) => {
            out.warnings.push(format!("{}: {e}", urdf_path.display()));
            return out;
        }
    };
    let paths = MeshPaths {
        urdf_dir: urdf_path.parent().unwrap_or(Path::new(".")),
        package_paths,
    };
    for link in &robot.links {
        let Some(frame) = model.frames().iter().find(|f| f.name == link.name) else {
            continue; // not part of the serial chain
        };
        let frame_id = match frame.body {
            None => "B",
            Some(b) => match body_frames.get(b) {
                Some(name) => name.as_str(),
                None => continue,
            },
        };
        let placement = Isometry3::from_parts(
            Translation3::from(frame.placement.translation.vector),
            UnitQuaternion::from_rotation_matrix(&frame.placement.rotation),
        );
        let mut e = entity(0.0, frame_id, &format!("visual/{}", link.name), true);
        for (k, visual) in link.visual.iter().enumerate() {
            let what = format!("visual {k} of link `{}`", link.name);
            let o = &visual.origin;
            if o.xyz.iter().chain(o.rpy.iter()).any(|v| !v.is_finite()) {
                out.warnings
                    .push(format!("{what}: its origin is not finite; not drawn"));
                continue;
            }
            let origin = Isometry3::from_parts(
                Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
                UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
            );
            let color = material_color(&robot, visual.material.as_ref());
            let at = placement * origin;
            match add_geometry(&mut e, &visual.geometry, &at, color, &paths) {
                Ok(Drawn::Yes) => {}
                Ok(Drawn::FromUrl(file)) => out.missing.push(file),
                Err(warning) => out.warnings.push(format!("{what}: {warning}")),
            }
        }
        let drawn = e.cubes.len() + e.cylinders.len() + e.spheres.len() + e.models.len();
        if drawn > 0 {
            out.entities.push(e);
        }
    }
    out
}

/// The colour of a visual: its material's, or the robot-level material of that name.
fn material_color(robot: &urdf_rs::Robot, material: Option<&urdf_rs::Material>) -> Color {
    let rgba = material.and_then(|m| {
        m.color.as_ref().map(|c| c.rgba.0).or_else(|| {
            robot
                .materials
                .iter()
                .find(|r| r.name == m.name)
                .and_then(|r| r.color.as_ref().map(|c| c.rgba.0))
        })
    });
    match rgba {
        Some([r, g, b, a]) if [r, g, b, a].iter().all(|v| v.is_finite()) => Color { r, g, b, a },
        _ => GREY,
    }
}

fn size(x: f64, y: f64, z: f64) -> Option<FgVector3> {
    Some(FgVector3 { x, y, z })
}

/// Where mesh files are looked for.
struct MeshPaths<'a> {
    urdf_dir: &'a Path,
    package_paths: &'a [PathBuf],
}

/// How a visual was drawn.
enum Drawn {
    Yes,
    /// A mesh that was not found: its URL is left to the app.
    FromUrl(String),
}

/// Adds the primitive of `geometry` at `at` (in the entity's frame); a sentence if it is
/// drawn differently than asked or not at all.
fn add_geometry(
    e: &mut SceneEntity,
    geometry: &urdf_rs::Geometry,
    at: &Isometry3<f64>,
    color: Color,
    paths: &MeshPaths<'_>,
) -> std::result::Result<Drawn, String> {
    use urdf_rs::Geometry as G;
    let finite = |vs: &[f64]| vs.iter().all(|v| v.is_finite() && *v >= 0.0);
    match geometry {
        G::Box { size: s } if finite(&s.0) => e.cubes.push(CubePrimitive {
            pose: Some(pose(at)),
            size: size(s[0], s[1], s[2]),
            color: Some(color),
        }),
        G::Cylinder { radius, length } | G::Capsule { radius, length }
            if finite(&[*radius, *length]) =>
        {
            let d = 2.0 * radius;
            e.cylinders.push(CylinderPrimitive {
                pose: Some(pose(at)),
                size: size(d, d, *length),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(color),
            });
            if matches!(geometry, G::Capsule { .. }) {
                for z in [-0.5 * length, 0.5 * length] {
                    e.spheres.push(SpherePrimitive {
                        pose: Some(pose(&(at * Isometry3::translation(0.0, 0.0, z)))),
                        size: size(d, d, d),
                        color: Some(color),
                    });
                }
            }
        }
        G::Sphere { radius } if finite(&[*radius]) => e.spheres.push(SpherePrimitive {
            pose: Some(pose(at)),
            size: size(2.0 * radius, 2.0 * radius, 2.0 * radius),
            color: Some(color),
        }),
        G::Mesh { filename, scale } => {
            let scale = scale.as_ref().map_or([1.0; 3], |s| s.0);
            let media_type = media_type(filename).ok_or_else(|| {
                format!("`{filename}`: not a mesh format Foxglove draws (STL, DAE, glTF, OBJ)")
            })?;
            let mut model = ModelPrimitive {
                pose: Some(pose(at)),
                scale: size(scale[0], scale[1], scale[2]),
                color: Some(color),
                override_color: false,
                url: String::new(),
                media_type: media_type.into(),
                data: Bytes::new(),
            };
            let found = resolve_mesh(filename, paths).and_then(|p| std::fs::read(&p).ok());
            let drawn = match found {
                Some(bytes) => {
                    model.data = Bytes::from(bytes);
                    Drawn::Yes
                }
                None => {
                    model.url = filename.clone();
                    Drawn::FromUrl(filename.clone())
                }
            };
            e.models.push(model);
            return Ok(drawn);
        }
        _ => return Err(format!("{geometry:?} has a negative or non-finite size")),
    }
    Ok(Drawn::Yes)
}

/// The media type Foxglove's 3D panel wants for a mesh file, by its extension.
fn media_type(filename: &str) -> Option<&'static str> {
    let ext = Path::new(filename)
        .extension()?
        .to_str()?
        .to_ascii_lowercase();
    Some(match ext.as_str() {
        "stl" => "model/stl",
        "dae" => "model/vnd.collada+xml",
        "glb" => "model/gltf-binary",
        "gltf" => "model/gltf+json",
        "obj" => "model/obj",
        _ => return None,
    })
}

/// The file a URDF mesh `filename` names, if it exists.
fn resolve_mesh(filename: &str, paths: &MeshPaths<'_>) -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = if let Some(rest) = filename.strip_prefix("package://") {
        let (package, relative) = rest.split_once('/')?;
        // The package's directory: NAME in a ROS_PACKAGE_PATH entry (or the entry itself),
        // or a directory named NAME above the URDF.
        let above = paths
            .urdf_dir
            .ancestors()
            .filter(|a| a.file_name().is_some_and(|n| n == package))
            .map(Path::to_path_buf);
        paths
            .package_paths
            .iter()
            .flat_map(|p| [p.join(package), p.clone()])
            .filter(|p| p.ends_with(package))
            .chain(above)
            .map(|dir| dir.join(relative))
            .collect()
    } else if let Some(path) = filename.strip_prefix("file://") {
        vec![PathBuf::from(path)]
    } else {
        vec![paths.urdf_dir.join(filename)]
    };
    candidates.into_iter().find(|p| p.is_file())
}

/// The directories of `ROS_PACKAGE_PATH`.
pub fn ros_package_path() -> Vec<PathBuf> {
    std::env::var_os("ROS_PACKAGE_PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default()
}
