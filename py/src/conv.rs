//! numpy and pose adapters, and the errors Python sees.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use numpy::ndarray::Array2;
use numpy::ndarray::{Dimension, Ix1, Ix2};
use numpy::{
    AllowTypeChange, Element, IntoPyArray, PyArray, PyArray1, PyArray2, PyArrayLike,
    PyArrayMethods, PyReadonlyArray,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use scanservo_kinematics as kin;

pub(crate) fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A real numeric array-like (numpy array of a bool, integer or float dtype, or nested
/// sequences of numbers), converted once to `T`. Anything else (strings, objects, complex)
/// is a TypeError, which pyo3 prefixes with the argument's name; shapes and values are
/// checked by the callers (ValueError).
pub(crate) struct Numeric<'py, T: Element, D: Dimension>(PyReadonlyArray<'py, T, D>);

impl<'py, T: Element, D: Dimension> std::ops::Deref for Numeric<'py, T, D> {
    type Target = PyReadonlyArray<'py, T, D>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl<'a, 'py, T, D> FromPyObject<'a, 'py> for Numeric<'py, T, D>
where
    T: Element + 'py,
    D: Dimension + 'py,
    Vec<T>: FromPyObject<'a, 'py>,
{
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let wrong =
            |e: PyErr| PyTypeError::new_err(format!("expected a real numeric array-like ({e})"));
        if let Ok(dtype) = obj.getattr("dtype") {
            let kind: String = dtype
                .getattr("kind")
                .and_then(|k| k.extract())
                .unwrap_or_default();
            if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
                return Err(PyTypeError::new_err(format!(
                    "expected a real numeric array, got dtype {dtype}"
                )));
            }
            // An array whose data is not aligned to its type (one unpickled from an
            // out-of-band buffer, as Dask sends them) is read from an aligned copy of the
            // type wanted: viewing it in place is undefined.
            let aligned = obj
                .getattr("flags")
                .and_then(|f| f.getattr("aligned"))
                .and_then(|a| a.extract::<bool>())
                .unwrap_or(true);
            if !aligned {
                let py = obj.py();
                let kwargs = PyDict::new(py);
                kwargs.set_item("dtype", numpy::dtype::<T>(py))?;
                let copy = py
                    .import("numpy")?
                    .call_method("array", (obj,), Some(&kwargs))?;
                let array = copy
                    .cast_into::<PyArray<T, D>>()
                    .map_err(|e| wrong(e.into()))?;
                return Ok(Self(array.readonly()));
            }
        }
        obj.extract::<PyArrayLike<'py, T, D, AllowTypeChange>>()
            .map(|a| Self((*a).clone()))
            .map_err(wrong)
    }
}

/// A whole number >= 0 (a count, an index, a seed) as an argument: a Python int or a numpy
/// integer. Extracting never fails (pyo3 would not name the argument); [`Whole::get`]
/// gives the number, or for a float a TypeError and for a negative number or one beyond
/// the type a ValueError, each naming the argument and the range.
pub(crate) struct Whole<T>(Result<T, (bool, String)>);

impl<T: Bounded> Whole<T> {
    /// A default in a signature.
    pub(crate) const fn of(value: T) -> Self {
        Self(Ok(value))
    }

    /// The number, or the error naming `name`.
    pub(crate) fn get(self, name: &str) -> PyResult<T> {
        self.0.map_err(|(type_error, got)| {
            let message = format!(
                "`{name}` must be a whole number from 0 to {}, got {got}",
                T::MAX_TEXT
            );
            if type_error {
                PyTypeError::new_err(message)
            } else {
                PyValueError::new_err(message)
            }
        })
    }
}

impl<'a, 'py, T> FromPyObject<'a, 'py> for Whole<T>
where
    T: TryFrom<u64> + Bounded,
{
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let repr = || obj.repr().map(|r| r.to_string()).unwrap_or_default();
        let Ok(index) = obj.call_method0("__index__") else {
            return Ok(Self(Err((true, repr()))));
        };
        Ok(Self(
            index
                .extract::<u64>()
                .ok()
                .and_then(|v| T::try_from(v).ok())
                .ok_or_else(|| (false, repr())),
        ))
    }
}

/// The largest value of an unsigned integer type, as text (for error messages).
pub(crate) trait Bounded {
    const MAX_TEXT: &'static str;
}

impl Bounded for u64 {
    const MAX_TEXT: &'static str = "2**64 - 1";
}

impl Bounded for usize {
    const MAX_TEXT: &'static str = "2**64 - 1";
}

/// What `__reduce__` returns: the callable that rebuilds an object, and its arguments.
pub(crate) type Reduced<'py, Args> = (Bound<'py, PyAny>, Args);

pub(crate) type F1<'py> = Numeric<'py, f64, Ix1>;
pub(crate) type F2<'py> = Numeric<'py, f64, Ix2>;

/// What [`rows`] does with a row that has a coordinate that is not finite.
pub(crate) enum NonFinite {
    /// A ValueError naming the row, with this hint after it.
    Refuse(&'static str),
    /// Left out and counted (a scanner's missing beam).
    Drop,
    /// Kept as it is (the caller checks, or it means a missing beam).
    Keep,
}

/// The rows of an (N, 3) float array `name`, checked for shape, and how many were dropped
/// for a coordinate that is not finite (`nonfinite`).
pub(crate) fn rows(
    a: &F2<'_>,
    name: &str,
    nonfinite: NonFinite,
) -> PyResult<(Vec<[f64; 3]>, usize)> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(value_err(format!(
            "`{name}` must have shape (N, 3), got {:?}",
            v.shape()
        )));
    }
    let mut out = Vec::with_capacity(v.nrows());
    for (i, r) in v.rows().into_iter().enumerate() {
        let finite = r.iter().all(|x| x.is_finite());
        match nonfinite {
            NonFinite::Refuse(hint) if !finite => {
                return Err(value_err(format!("`{name}` row {i} is not finite{hint}")));
            }
            NonFinite::Drop if !finite => continue,
            _ => out.push([r[0], r[1], r[2]]),
        }
    }
    let dropped = v.nrows() - out.len();
    Ok((out, dropped))
}

pub(crate) fn vector(a: &F1<'_>, name: &str, len: usize) -> PyResult<Vec<f64>> {
    let v = a.as_array();
    if v.len() != len {
        return Err(value_err(format!(
            "`{name}` must have length {len}, got {}",
            v.len()
        )));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(value_err(format!("`{name}` is not finite")));
    }
    Ok(v.to_vec())
}

/// A 4x4 homogeneous transform into an isometry (rotation re-orthonormalised).
pub(crate) fn isometry(a: &F2<'_>, name: &str) -> PyResult<Isometry3<f64>> {
    let v = a.as_array();
    if v.shape() != [4, 4] {
        return Err(value_err(format!(
            "`{name}` must be a 4x4 matrix, got {:?}",
            v.shape()
        )));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(value_err(format!("`{name}` is not finite")));
    }
    let m = Matrix3::from_fn(|i, j| v[[i, j]]);
    if (m.transpose() * m - Matrix3::identity()).amax() > 1e-6 || m.determinant() < 0.0 {
        return Err(value_err(format!(
            "`{name}`: the upper-left 3x3 block is not a rotation"
        )));
    }
    let rot = Rotation3::from_matrix_eps(&m, 1e-15, 50, Rotation3::identity());
    Ok(Isometry3::from_parts(
        Translation3::new(v[[0, 3]], v[[1, 3]], v[[2, 3]]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

pub(crate) fn matrix4<'py>(py: Python<'py>, iso: &Isometry3<f64>) -> Bound<'py, PyArray2<f64>> {
    let m: Matrix4<f64> = iso.to_homogeneous();
    Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub(crate) fn points_array<'py>(
    py: Python<'py>,
    pts: impl Iterator<Item = [f64; 3]>,
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<[f64; 3]> = pts.collect();
    Array2::from_shape_fn((flat.len(), 3), |(i, j)| flat[i][j]).into_pyarray(py)
}

pub(crate) fn kin_err(e: kin::KinematicsError) -> PyErr {
    value_err(e)
}

pub(crate) fn vector_out<'py>(
    py: Python<'py>,
    v: &nalgebra::DVector<f64>,
) -> Bound<'py, PyArray1<f64>> {
    v.as_slice().to_vec().into_pyarray(py)
}

pub(crate) fn matrix_out<
    'py,
    R: nalgebra::Dim,
    C: nalgebra::Dim,
    S: nalgebra::RawStorage<f64, R, C>,
>(
    py: Python<'py>,
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// Rust parameters (`IcpParams`, `ScannerParams`) from keyword arguments: the keys are the
/// Rust field names, anything not given keeps the Rust default (serde's `default`), and an
/// unknown key is a TypeError as for any unexpected keyword of `function`.
pub(crate) fn params_from_kwargs<T>(
    function: &str,
    kwargs: Option<&Bound<'_, PyDict>>,
    arguments: &[&str],
) -> PyResult<T>
where
    T: Default + serde::Serialize + serde::de::DeserializeOwned,
{
    let Some(kwargs) = kwargs else {
        return Ok(T::default());
    };
    let error = match pythonize::depythonize(kwargs.as_any()) {
        Ok(params) => return Ok(params),
        Err(e) => e,
    };
    // Only on failure: an unknown key is a TypeError naming it and every keyword there is;
    // a bad value a ValueError naming its key, what it wants and its default.
    let known = pythonize::pythonize(kwargs.py(), &T::default())?.cast_into::<PyDict>()?;
    for key in kwargs.keys() {
        if !known.contains(&key)? {
            let mut names: Vec<String> = arguments.iter().map(|a| a.to_string()).collect();
            for k in known.keys() {
                names.push(k.to_string());
            }
            return Err(PyTypeError::new_err(format!(
                "{function}() got an unexpected keyword argument {key}; its arguments are {}",
                names.join(", ")
            )));
        }
    }
    for (key, value) in kwargs.iter() {
        let one = known.copy()?;
        one.set_item(&key, &value)?;
        if let Err(e) = pythonize::depythonize::<T>(one.as_any()) {
            let default = known.get_item(&key)?.expect("a known key");
            return Err(value_err(format!(
                "{function}(): `{key}` = {}: {} (default {}; {e})",
                value.repr()?,
                wanted(&default),
                default.repr()?
            )));
        }
    }
    Err(value_err(format!("{function}(): {error}")))
}

/// What a parameter whose default is `default` takes. Every integer of the parameter
/// structs is a count.
fn wanted(default: &Bound<'_, PyAny>) -> &'static str {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyString};
    if default.is_instance_of::<PyBool>() {
        "expected True or False"
    } else if default.is_instance_of::<PyInt>() {
        "expected a whole number >= 0"
    } else if default.is_instance_of::<PyFloat>() {
        "expected a number"
    } else if default.is_instance_of::<PyString>() {
        "expected one of its names"
    } else {
        "expected a value shaped like the default"
    }
}
