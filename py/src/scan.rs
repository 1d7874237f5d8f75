//! `Mesh` and `LineScanner`.

use std::sync::Arc;

use nalgebra::Point3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use rand::SeedableRng;

use scanservo_scanner as sc;

use crate::conv::*;

/// A validated triangle mesh (m). Non-finite vertices, out-of-range indices and empty
/// meshes raise ValueError; zero-area faces are dropped and an inward mesh is flipped.
/// Picklable (its vertices and faces).
///
/// `vertices` (N, 3) floats, `faces` (M, 3) vertex indices.
#[pyclass(module = "scanservo._native", frozen)]
pub(crate) struct Mesh {
    /// Shared with every `IcpTarget` made from it: one BVH and one topology for both.
    pub(crate) mesh: Arc<sc::Mesh>,
}

impl Mesh {
    pub(crate) fn wrap(mesh: sc::Mesh) -> Self {
        Self {
            mesh: Arc::new(mesh),
        }
    }
}

#[pymethods]
impl Mesh {
    /// Mesh(vertices (N, 3), faces (M, 3)): validated; zero-area faces dropped.
    #[new]
    pub(crate) fn new(vertices: F2<'_>, faces: F2<'_>) -> PyResult<Self> {
        let (v, _) = rows(&vertices, "vertices", NonFinite::Refuse(""))?;
        let (f, _) = rows(&faces, "faces", NonFinite::Keep)?;
        let mut tris = Vec::with_capacity(f.len());
        for (i, r) in f.iter().enumerate() {
            // Indices as floats (from a CSV, say) are taken where they are whole numbers;
            // 2.7 is no index, not vertex 2.
            let index = |x: f64| {
                (x.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&x)).then_some(x as u32)
            };
            let t: Option<Vec<u32>> = r.iter().map(|x| index(*x)).collect();
            let t = t.ok_or_else(|| {
                value_err(format!(
                    "`faces` row {i} is {r:?}: vertex indices are whole numbers from 0"
                ))
            })?;
            tris.push([t[0], t[1], t[2]]);
        }
        let mesh =
            sc::Mesh::new(v.iter().map(|p| Point3::from(*p)).collect(), tris).map_err(value_err)?;
        Ok(Self::wrap(mesh))
    }
    /// Loads binary or ASCII STL, OBJ or PLY, coordinates multiplied by `scale` (1e-3 for
    /// a part in mm). A missing file raises OSError, a malformed one ValueError.
    #[staticmethod]
    #[pyo3(signature = (path, scale = 1.0))]
    fn load(py: Python<'_>, path: std::path::PathBuf, scale: f64) -> PyResult<Self> {
        let mesh = py
            .detach(|| sc::Mesh::load(&path, scale))
            .map_err(|e| match e {
                sc::MeshError::Io { .. } => PyOSError::new_err(e.to_string()),
                other => value_err(other),
            })?;
        Ok(Self::wrap(mesh))
    }
    /// The generated default workpiece (252 x 230 x 112 mm, no symmetry), with about
    /// `triangles` triangles: near-equilateral ("geodesic") or quads split into right
    /// triangles ("cube_sphere", the closed-loop scenario's).
    #[staticmethod]
    #[pyo3(
        signature = (triangles = Whole::of(100_000), tessellation = "geodesic"),
        text_signature = "(triangles=100000, tessellation='geodesic')"
    )]
    fn workpiece(py: Python<'_>, triangles: Whole<usize>, tessellation: &str) -> PyResult<Self> {
        let triangles = triangles.get("triangles")?;
        let tessellation = match tessellation {
            "geodesic" => sc::Tessellation::Geodesic,
            "cube_sphere" => sc::Tessellation::CubeSphere,
            other => {
                return Err(PyValueError::new_err(format!(
                    "tessellation must be \"geodesic\" or \"cube_sphere\", not {other:?}"
                )));
            }
        };
        let m = py
            .detach(|| {
                sc::Mesh::workpiece_with(&sc::WorkpieceParams {
                    triangles,
                    tessellation,
                    ..Default::default()
                })
            })
            .map_err(value_err)?;
        Ok(Self::wrap(m))
    }
    /// (N, 3) vertex positions.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, self.mesh.vertices().iter().map(|p| [p.x, p.y, p.z]))
    }
    /// (M, 3) vertex indices, counter-clockwise seen from outside (Rust `triangles`).
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let t = self.mesh.triangles();
        Array2::from_shape_fn((t.len(), 3), |(i, j)| t[i][j] as i64).into_pyarray(py)
    }
    /// (M, 3) outward unit normals (2.13).
    #[getter]
    fn normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, self.mesh.normals().iter().map(|n| [n.x, n.y, n.z]))
    }
    /// (M, 3) face centroids (2.14).
    #[getter]
    fn centroids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, self.mesh.centroids().iter().map(|p| [p.x, p.y, p.z]))
    }
    /// Surface area (m²).
    fn surface_area(&self) -> f64 {
        self.mesh.surface_area()
    }
    /// True when closed and consistently oriented.
    fn is_closed(&self) -> bool {
        self.mesh.is_closed()
    }
    /// Writes binary STL atomically, coordinates multiplied by `scale`.
    #[pyo3(signature = (path, scale = 1.0))]
    fn save_stl(&self, py: Python<'_>, path: std::path::PathBuf, scale: f64) -> PyResult<()> {
        py.detach(|| self.mesh.save_stl(&path, scale))
            .map_err(|e| PyOSError::new_err(e.to_string()))
    }
    fn __len__(&self) -> usize {
        self.mesh.triangles().len()
    }
    fn __repr__(&self) -> String {
        format!(
            "Mesh({} vertices, {} triangles)",
            self.mesh.vertices().len(),
            self.mesh.triangles().len()
        )
    }
    /// Pickling: the vertices and faces (a valid mesh's, so loading keeps them as they are).
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Reduced<'py, (Bound<'py, PyAny>, Bound<'py, PyAny>)>> {
        let (py, mesh) = (slf.py(), slf.get());
        let (vertices, faces) = (mesh.vertices(py), mesh.faces(py));
        Ok((
            slf.get_type().into_any(),
            (vertices.into_any(), faces.into_any()),
        ))
    }
}

/// The points (N, 3) of a profile and the indices of the beams they came from.
pub(crate) type PointsAndBeams<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<i64>>);

/// The 2D laser line scanner of Table 2.2: a fan of `beams` beams in the sensor's x-y
/// plane, centred on +y, measuring between `l_min` and `l_max` with Gaussian noise.
/// Picklable (its parameters).
///
/// The fields of the Rust `ScannerParams` by keyword (angle in deg, lengths in m),
/// each defaulting to Table 2.2: 21.4 deg, 640 beams, 0.19-0.29 m, 0.3 ms, σ = 65 µm.
#[pyclass(module = "scanservo._native", frozen)]
pub(crate) struct LineScanner {
    pub(crate) scanner: sc::LineScanner,
    pub(crate) params: sc::ScannerParams,
}

#[pymethods]
impl LineScanner {
    /// LineScanner(**params): the fields of the Rust `ScannerParams` by keyword, each
    /// defaulting to Table 2.2.
    #[new]
    #[pyo3(signature = (**params))]
    fn new(params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let params: sc::ScannerParams = params_from_kwargs("LineScanner", params, &[])?;
        Ok(Self {
            scanner: sc::LineScanner::new(params).map_err(value_err)?,
            params,
        })
    }
    /// The parameters in use.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(pythonize::pythonize(py, &self.params)?)
    }
    /// Pickling: its parameters.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Bound<'py, PyAny>,)>> {
        let params = pythonize::pythonize(slf.py(), &slf.get().params)?;
        Ok((slf.get_type().getattr("_unpickle")?, (params,)))
    }
    /// The inverse of `__reduce__`.
    #[staticmethod]
    fn _unpickle(params: &Bound<'_, PyDict>) -> PyResult<Self> {
        Self::new(Some(params))
    }
    fn __repr__(&self) -> String {
        let p = &self.params;
        format!(
            "LineScanner({} beams over {} deg, {:.0}-{:.0} mm, every {} ms, noise σ {} µm)",
            p.beams,
            p.opening_angle_deg,
            p.l_min * 1e3,
            p.l_max * 1e3,
            p.period * 1e3,
            p.noise_sigma * 1e6
        )
    }
    /// (points (N, 3) in the sensor frame S, beam indices (N,)) of the beams that hit
    /// `mesh` placed at `pose_sensor_object` (O in S). `seed` (a whole number from 0 to
    /// 2**64 - 1) seeds the noise; None: noise-free.
    #[pyo3(signature = (mesh, pose_sensor_object, seed = None))]
    fn scan<'py>(
        &self,
        py: Python<'py>,
        mesh: &Mesh,
        pose_sensor_object: F2<'py>,
        seed: Option<Whole<u64>>,
    ) -> PyResult<PointsAndBeams<'py>> {
        let seed = seed.map(|s| s.get("seed")).transpose()?;
        let iso = isometry(&pose_sensor_object, "pose_sensor_object")?;
        let target = &*mesh.mesh;
        let profile = py
            .detach(|| match seed {
                Some(s) => self.scanner.scan(
                    target,
                    &iso,
                    Some(&mut rand::rngs::Xoshiro256PlusPlus::seed_from_u64(s)),
                ),
                None => self.scanner.scan_exact(target, &iso),
            })
            .map_err(value_err)?;
        let beams: Vec<i64> = profile.valid_beams().map(|b| b as i64).collect();
        Ok((
            points_array(py, profile.valid_points().map(|p| [p.x, p.y, p.z])),
            beams.into_pyarray(py),
        ))
    }
}
