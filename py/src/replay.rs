//! `replay`: an estimator on a recorded ROS 2 bag (the CLI's `scanservo replay`).

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use scanservo_sim as sim;

use crate::conv::*;

/// The replay's outputs: the summary (`replay.json`'s dict), the estimates' stamps (s)
/// and poses (N, 7: x, y, z in m, then the quaternion qx, qy, qz, qw of the estimated
/// workpiece in W), the calibration (`calibration.json`'s dict) or None.
type ReplayTuple<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, PyAny>,
);

/// An estimator on a recorded ROS 2 bag; use `scanservo.replay`.
#[pyfunction]
#[pyo3(signature = (bag, config = None, config_path = None, preset = "precision",
    topics = ("/scancontrol_pointcloud".to_string(), "/joint_states".to_string(),
    "/sim/ground_truth/workpiece".to_string(), "scancontrol".to_string()),
    compare_from = None))]
pub(crate) fn replay_native<'py>(
    py: Python<'py>,
    bag: std::path::PathBuf,
    config: Option<&Bound<'py, PyDict>>,
    config_path: Option<std::path::PathBuf>,
    preset: &str,
    topics: (String, String, String, String),
    compare_from: Option<f64>,
) -> PyResult<ReplayTuple<'py>> {
    let scenario = match (config, &config_path) {
        (Some(c), _) => {
            let table: toml::Table = pythonize::depythonize(c.as_any())
                .map_err(|e| value_err(format!("`config`: {e}")))?;
            sim::Scenario::from_table(table, preset)
        }
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| PyOSError::new_err(format!("`config` {}: {e}", path.display())))?;
            sim::Scenario::from_toml(&text, preset)
                .map_err(|e| sim::SimError::Config(format!("in {}: {e}", path.display())))
        }
        (None, None) => sim::Scenario::preset(preset),
    }
    .map_err(value_err)?;
    if !bag.exists() {
        return Err(PyOSError::new_err(format!(
            "`bag`: {} does not exist",
            bag.display()
        )));
    }
    let topics = sim::ReplayTopics {
        profiles: topics.0,
        joints: topics.1,
        truth: topics.2,
        sensor_frame: topics.3,
        compare_from,
    };
    let mut interrupted = false;
    let result = py.detach(|| -> PyResult<sim::ReplayResult> {
        let cell = sim::CellModel::new(&scenario).map_err(value_err)?;
        sim::replay(&cell, &bag, &topics, &mut |_| {
            let ok = Python::attach(|py| py.check_signals().is_ok());
            interrupted |= !ok;
            ok
        })
        .map_err(|e| match e {
            sim::SimError::Io { .. } => PyOSError::new_err(e.to_string()),
            _ => value_err(e),
        })
    });
    if interrupted {
        return Err(PyKeyboardInterrupt::new_err("replay interrupted"));
    }
    let result = result?;
    let times: Vec<f64> = result.estimates.iter().map(|(t, _)| *t).collect();
    let poses = Array2::from_shape_fn((result.estimates.len(), 7), |(i, j)| {
        let iso = &result.estimates[i].1;
        let q = iso.rotation.quaternion();
        match j {
            0..=2 => iso.translation.vector[j],
            3 => q.i,
            4 => q.j,
            5 => q.k,
            _ => q.w,
        }
    });
    Ok((
        pythonize::pythonize(py, &result.summary)?,
        times.into_pyarray(py),
        poses.into_pyarray(py),
        pythonize::pythonize(py, &result.calibration)?,
    ))
}
