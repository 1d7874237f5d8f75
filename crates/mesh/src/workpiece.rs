//! The default workpiece: a closed, smooth freeform solid without any plane or axis of
//! symmetry (the thesis shows that symmetric surfaces leave the pose unobservable, §3.4),
//! sized like the thesis's object (Table 3.3: 252 x 230 x 112 mm).
//!
//! Construction: a tessellated sphere whose radius is modulated by a few smooth, deliberately
//! incommensurate sine terms and then stretched to the requested bounding box. The default
//! tessellation is geodesic (an icosahedron with every face cut into ν² triangles, 20 ν² in
//! all): near-equilateral triangles, as a good mesher makes them. That matters for the
//! thesis's fast ICP (ApPzE, §3.2.3), which takes the plane of the nearest *centroid*: on an
//! equilateral tiling the region nearest to a centroid is its own triangle, so a point on the
//! mesh mostly gets its own plane, while on the right triangles of split quads (the
//! `CubeSphere` option) many points get a neighbour's and the estimate is biased (about 6x
//! the rotational error on the §3.4 study, see the README).
//!
//! How it sits on the flange: the object frame O is the flange frame E (eq. 3.6 context).
//! The solid lies on the +z side of the flange face, its bounding box centred on the flange
//! axis in x and y and touching z = 0 from above, so the top (z ≈ 112 mm, outward normal
//! +z) faces away from the flange. That top carries the path, which runs along +x.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{MeshError, Result};
use crate::mesh::Mesh;

/// How the generated surface is cut into triangles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tessellation {
    /// Geodesic sphere: 20 ν² near-equilateral triangles, `ν = round(sqrt(triangles / 20))`.
    #[default]
    Geodesic,
    /// Equal-angle cube sphere: 6 faces of n x n quads split into two right triangles,
    /// 12 n² triangles, `n = round(sqrt(triangles / 12))`.
    CubeSphere,
}

/// Parameters of the generated workpiece.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkpieceParams {
    /// Approximate number of triangles (1e3 ..= 1e6); the exact count depends on the
    /// tessellation (100 820 for the default geodesic one). Default 100 000.
    pub triangles: usize,
    /// Bounding box edge lengths along x, y, z (m). Default `[0.252, 0.230, 0.112]`.
    pub size: [f64; 3],
    /// Triangle layout. Default geodesic.
    pub tessellation: Tessellation,
}

impl Default for WorkpieceParams {
    fn default() -> Self {
        Self {
            triangles: 100_000,
            size: [0.252, 0.230, 0.112],
            tessellation: Tessellation::Geodesic,
        }
    }
}

/// Relative radius of the freeform surface in unit direction `d`. Every coefficient and
/// phase is chosen so that no reflection or rotation maps the surface onto itself.
fn radius(d: &Vector3<f64>) -> f64 {
    let (x, y, z) = (d.x, d.y, d.z);
    // Low orders shape the body; the higher ones (wavelengths of 30-90 mm on the top) give
    // every scan line a profile whose shape fixes all six degrees of freedom.
    1.0 + 0.055 * (2.9 * x + 1.3 * y + 0.4).sin()
        + 0.045 * (2.3 * y - 1.7 * z + 1.1).cos()
        + 0.030 * (3.7 * x * y + 1.9 * z + 0.3).sin()
        + 0.040 * x
        + 0.025 * (1.1 * x + 2.6 * y * z - 0.7).sin()
        + 0.08 * (9.3 * x + 2.1 * y + 0.5).sin() * (7.1 * y - 1.3 * x + 0.9).cos()
        + 0.05 * (12.7 * y + 4.1 * x * x - 0.2).sin()
        + 0.04 * (14.3 * x - 6.2 * y + 1.7).cos()
        + 0.035 * (21.1 * x + 3.7 * y - 0.4).sin() * (17.9 * y + 2.3 * x + 1.2).sin()
        + 0.025 * (26.3 * y - 9.1 * x + 0.8).cos()
}

impl Mesh {
    /// The default workpiece with the default parameters (about 1e5 triangles).
    pub fn workpiece() -> Self {
        Self::workpiece_with(&WorkpieceParams::default())
            .expect("the default workpiece parameters are valid")
    }

    /// Generates the workpiece deterministically from `params`.
    pub fn workpiece_with(params: &WorkpieceParams) -> Result<Self> {
        if !(1_000..=1_000_000).contains(&params.triangles) {
            return Err(MeshError::InvalidParameter {
                name: "triangles",
                value: params.triangles as f64,
                reason: "must lie in 1000 ..= 1000000",
            });
        }
        if params.size.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(MeshError::InvalidParameter {
                name: "size",
                value: params.size[0].min(params.size[1]).min(params.size[2]),
                reason: "edge lengths must be positive",
            });
        }
        let (dirs, triangles) = match params.tessellation {
            Tessellation::Geodesic => {
                geodesic_sphere(((params.triangles as f64 / 20.0).sqrt().round() as usize).max(2))
            }
            Tessellation::CubeSphere => {
                cube_sphere(((params.triangles as f64 / 12.0).sqrt().round() as usize).max(2))
            }
        };
        let mut points: Vec<Point3<f64>> =
            dirs.iter().map(|d| Point3::from(d * radius(d))).collect();
        // Stretch to the requested box, centred in x and y, resting on z = 0.
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in &points {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let size = Vector3::from(params.size);
        for p in &mut points {
            let u = (p.coords - lo).component_div(&(hi - lo));
            *p = Point3::new((u.x - 0.5) * size.x, (u.y - 0.5) * size.y, u.z * size.z);
        }
        Mesh::new(points, triangles)
    }
}

impl Mesh {
    /// A sphere of `radius` centred at the origin: a cube sphere with `n` x `n` quads per
    /// face (12 n² triangles), vertices exactly on the sphere.
    pub fn sphere(radius: f64, n: usize) -> Result<Self> {
        if !(radius.is_finite() && radius > 0.0) || n < 1 {
            return Err(MeshError::InvalidParameter {
                name: "radius",
                value: radius,
                reason: "radius must be positive, n >= 1",
            });
        }
        let (dirs, triangles) = cube_sphere(n);
        Mesh::new(
            dirs.iter().map(|d| Point3::from(d * radius)).collect(),
            triangles,
        )
    }

    /// An axis-aligned box with edge lengths `size`, centred at the origin (12 triangles).
    pub fn cuboid(size: [f64; 3]) -> Result<Self> {
        if size.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(MeshError::InvalidParameter {
                name: "size",
                value: size[0].min(size[1]).min(size[2]),
                reason: "edge lengths must be positive",
            });
        }
        let (dirs, triangles) = cube_sphere(1);
        // With n = 1 the cube sphere is the cube itself, corners at (±1, ±1, ±1)/√3.
        let h = Vector3::from(size) * 0.5 * 3f64.sqrt();
        Mesh::new(
            dirs.iter()
                .map(|d| Point3::from(d.component_mul(&h)))
                .collect(),
            triangles,
        )
    }
}

/// Unit directions and outward triangles of a geodesic sphere of frequency `nu`: each of the
/// icosahedron's 20 faces cut into `nu²` triangles, the grid points projected onto the unit
/// sphere. Grid points on shared edges and corners are merged by their integer barycentric
/// coordinates on the icosahedron's vertices, so the mesh is closed.
fn geodesic_sphere(nu: usize) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let corners = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .map(Vector3::from);
    // Counter-clockwise seen from outside.
    const FACES: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let mut index: HashMap<[(usize, usize); 3], u32> = HashMap::new();
    let mut dirs: Vec<Vector3<f64>> = Vec::new();
    let mut triangles = Vec::with_capacity(20 * nu * nu);
    let mut grid = vec![0u32; (nu + 1) * (nu + 1)];
    for face in FACES {
        for i in 0..=nu {
            for j in 0..=nu - i {
                // Weights on the face's corners; the key lists (corner, weight) sorted by
                // corner with the zero weights as (usize::MAX, 0), the same on every face.
                let mut key = [(face[0], nu - i - j), (face[1], i), (face[2], j)]
                    .map(|(c, w)| if w == 0 { (usize::MAX, 0) } else { (c, w) });
                key.sort_unstable();
                grid[i * (nu + 1) + j] = *index.entry(key).or_insert_with(|| {
                    let p = key
                        .iter()
                        .filter(|(_, w)| *w > 0)
                        .map(|&(c, w)| corners[c] * w as f64)
                        .sum::<Vector3<f64>>();
                    dirs.push(p.normalize());
                    (dirs.len() - 1) as u32
                });
            }
        }
        let at = |i: usize, j: usize| grid[i * (nu + 1) + j];
        for i in 0..nu {
            for j in 0..nu - i {
                triangles.push([at(i, j), at(i + 1, j), at(i, j + 1)]);
                if j + 1 < nu - i {
                    triangles.push([at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
                }
            }
        }
    }
    (dirs, triangles)
}

/// Unit directions and outward triangles of an equal-angle cube sphere with n x n quads per
/// face; vertices on shared cube edges are merged, so the mesh is closed.
fn cube_sphere(n: usize) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut dirs: Vec<Vector3<f64>> = Vec::new();
    let mut triangles = Vec::with_capacity(12 * n * n);
    let ni = n as i64;
    // Cube coordinates are integers in [-n, n] (step 2) so shared edges hash identically.
    let mut vertex = |key: [i64; 3], dirs: &mut Vec<Vector3<f64>>| -> u32 {
        *index.entry(key).or_insert_with(|| {
            let warp = |k: i64| (std::f64::consts::FRAC_PI_4 * k as f64 / ni as f64).tan();
            dirs.push(Vector3::new(warp(key[0]), warp(key[1]), warp(key[2])).normalize());
            (dirs.len() - 1) as u32
        })
    };
    for axis in 0..3 {
        for sign in [-1i64, 1] {
            let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut grid = vec![0u32; (n + 1) * (n + 1)];
            for i in 0..=n {
                for j in 0..=n {
                    let mut key = [0i64; 3];
                    key[axis] = sign * ni;
                    key[ua] = 2 * i as i64 - ni;
                    key[va] = 2 * j as i64 - ni;
                    grid[i * (n + 1) + j] = vertex(key, &mut dirs);
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let a = grid[i * (n + 1) + j];
                    let b = grid[(i + 1) * (n + 1) + j];
                    let c = grid[(i + 1) * (n + 1) + j + 1];
                    let d = grid[i * (n + 1) + j + 1];
                    // (ua, va, axis) is right-handed, so a-b-c winds outward on the + face.
                    if sign > 0 {
                        triangles.push([a, b, c]);
                        triangles.push([a, c, d]);
                    } else {
                        triangles.push([a, c, b]);
                        triangles.push([a, d, c]);
                    }
                }
            }
        }
    }
    (dirs, triangles)
}
