//! The closed loop, the studies and the sweeps.

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use scanservo_icp as icp;
use scanservo_sim as sim;

use crate::conv::*;

/// The full scenario of a preset as a nested dict (the CLI's `scanservo config`).
#[pyfunction]
#[pyo3(signature = (preset = "estimation"))]
pub(crate) fn default_config<'py>(py: Python<'py>, preset: &str) -> PyResult<Bound<'py, PyAny>> {
    let scenario = sim::Scenario::preset(preset).map_err(value_err)?;
    Ok(pythonize::pythonize(py, &scenario)?)
}

/// The Rust defaults of `IcpTarget.register`'s keywords (thesis Table 3.3).
#[pyfunction]
pub(crate) fn icp_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    Ok(pythonize::pythonize(py, &icp::IcpParams::default())?)
}

/// The closed loop; use `scanservo.simulate`.
#[pyfunction]
#[pyo3(signature = (config = None, preset = "estimation", mcap = None, live = None, ros2_bag = None))]
pub(crate) fn simulate_native<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyDict>>,
    preset: &str,
    mcap: Option<std::path::PathBuf>,
    live: Option<(String, u16, f64)>,
    ros2_bag: Option<(std::path::PathBuf, f64, bool)>,
) -> PyResult<RunTuple<'py>> {
    let scenario = match config {
        Some(c) => {
            let table: toml::Table = pythonize::depythonize(c.as_any())
                .map_err(|e| value_err(format!("`config`: {e}")))?;
            sim::Scenario::from_table(table, preset)
        }
        None => sim::Scenario::preset(preset),
    }
    .map_err(value_err)?;
    let mut interrupted = false;
    let result = py.detach(|| -> PyResult<sim::RunResult> {
        let scene = sim::Scene::new(&scenario).map_err(value_err)?;
        let mut rec = sim::FoxgloveRecorder::new();
        if let Some(p) = &mcap {
            rec = rec
                .with_mcap(p)
                .map_err(|e| PyOSError::new_err(e.to_string()))?;
        }
        if let Some((host, port, speed)) = live {
            let options = sim::LiveOptions { host, port, speed };
            rec = rec.with_live(&options).map_err(|e| match e {
                sim::SimError::Config(_) => value_err(e),
                _ => PyOSError::new_err(e.to_string()),
            })?;
        }
        let mut bag = match &ros2_bag {
            Some((dir, rate, float64)) => Some(ros2_recorder(&scene, dir, *rate, *float64)?),
            None => None,
        };
        let mut recorders = sim::Recorders(Vec::new());
        if rec.has_sinks() {
            recorders.0.push(&mut rec);
        }
        if let Some(bag) = bag.as_mut() {
            recorders.0.push(bag);
        }
        let mut last = 0.0;
        let recorder =
            (!recorders.0.is_empty()).then_some(&mut recorders as &mut dyn sim::Recorder);
        Ok(sim::simulate_with(&scene, recorder, |f| {
            if f - last < 0.002 {
                return true;
            }
            last = f;
            let ok = Python::attach(|py| py.check_signals().is_ok());
            interrupted |= !ok;
            ok
        }))
    })?;
    if interrupted {
        return Err(PyKeyboardInterrupt::new_err("simulation interrupted"));
    }
    let summary = pythonize::pythonize(py, &result.summary)?;
    let r = result.recording;
    let icp = pythonize::pythonize(py, &r.icp)?;
    let series = series(py, r)?;

    let calibration = pythonize::pythonize(py, &result.calibration)?;
    Ok((
        summary,
        series,
        icp,
        result.error.map(|e| e.to_string()),
        calibration,
    ))
}

/// The ROS 2 bag recorder of `simulate(ros2_bag=dir, joint_state_rate=rate,
/// ros2_float64=float64)`.
fn ros2_recorder(
    scene: &sim::Scene,
    dir: &std::path::Path,
    rate: f64,
    float64: bool,
) -> PyResult<sim::Ros2BagRecorder> {
    let dt = scene.scenario().run.controller_dt;
    let bag = sim::Ros2BagRecorder::create(dir, rate, dt).map_err(|e| match e {
        sim::SimError::Config(_) => value_err(e),
        _ => PyOSError::new_err(format!("`ros2_bag`: {e}")),
    })?;
    Ok(if float64 {
        bag.with_float64_points()
    } else {
        bag
    })
}

/// The recorded series of `r` as a dict of numpy arrays, handed over without copying.
pub(crate) fn series<'py>(py: Python<'py>, r: sim::Recording) -> PyResult<Bound<'py, PyDict>> {
    let series = PyDict::new(py);
    let columns = [
        ("time", r.time_s),
        ("model_error_mm", r.model_error_mm),
        ("model_error_deg", r.model_error_deg),
        ("pose_estimation_error_mm", r.pose_estimation_error_mm),
        ("pose_estimation_error_deg", r.pose_estimation_error_deg),
        ("control_error_mm", r.control_error_mm),
        ("control_error_deg", r.control_error_deg),
        ("total_error_mm", r.total_error_mm),
        ("total_error_deg", r.total_error_deg),
        ("path_speed_mm_s", r.path_speed_mm_s),
        ("desired_speed_mm_s", r.desired_speed_mm_s),
    ];
    for (name, values) in columns {
        series.set_item(name, values.into_pyarray(py))?;
    }
    // Rows of fixed length (points, poses, 6-D errors), copied out into (N, n) arrays.
    series.set_item("contact_o_mm", rows_array(py, &r.contact_o_mm)?)?;
    series.set_item("contact_real_w", rows_array(py, &r.contact_real_w)?)?;
    series.set_item(
        "contact_estimated_w",
        rows_array(py, &r.contact_estimated_w)?,
    )?;
    series.set_item("contact_nominal_w", rows_array(py, &r.contact_nominal_w)?)?;
    series.set_item("total_error_6d", rows_array(py, &r.total_error_6d)?)?;
    series.set_item(
        "pose_estimation_error_6d",
        rows_array(py, &r.pose_estimation_error_6d)?,
    )?;
    let joints = r.joints.max(1);
    for (name, flat) in [("torques", r.torques), ("q", r.q)] {
        // The Rust buffer reshaped (rows, joints), handed over without a copy.
        let array =
            Array2::from_shape_vec((flat.len() / joints, joints), flat).map_err(value_err)?;
        series.set_item(name, array.into_pyarray(py))?;
    }
    Ok(series)
}

/// Rows of `N` numbers as an (rows, N) array.
fn rows_array<'py, const N: usize>(
    py: Python<'py>,
    rows: &[[f64; N]],
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    let array = Array2::from_shape_vec((rows.len(), N), flat).map_err(value_err)?;
    Ok(array.into_pyarray(py))
}

/// What `simulate_native` returns.
pub(crate) type RunTuple<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyDict>,
    Bound<'py, PyAny>,
    Option<String>,
    Bound<'py, PyAny>,
);

/// The sensor poses of the thesis's §3.4 study as `pose_sensor_object` (O in S), shape
/// (count, 4, 4).
#[pyfunction]
#[pyo3(signature = (count = Whole::of(10)), text_signature = "(count=10)")]
pub(crate) fn sensor_poses<'py>(
    py: Python<'py>,
    count: Whole<usize>,
) -> PyResult<Bound<'py, numpy::PyArray3<f64>>> {
    let count = count.get("count")?;
    let poses = sim::sensor_poses(count);
    let flat: Vec<f64> = poses
        .iter()
        .flat_map(|iso| {
            let m = iso.to_homogeneous();
            (0..16).map(move |k| m[(k / 4, k % 4)])
        })
        .collect();
    Ok(numpy::ndarray::Array3::from_shape_vec((count, 4, 4), flat)
        .map_err(value_err)?
        .into_pyarray(py))
}

/// Thesis §3.4 (Tables 3.4 and 3.5): the CLI's icp_study.json as a dict.
#[pyfunction]
pub(crate) fn icp_study(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let study = py
        .detach(|| sim::icp_study(&sim::IcpStudyConfig::default()))
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(pythonize::pythonize(py, &study)?)
}

/// Thesis §5.6 / Table 5.2: the closed loop with 640, 320, 160 and 80 beams, one dict per
/// row (the CLI's beam_study.json).
#[pyfunction]
#[pyo3(signature = (preset = "estimation"))]
pub(crate) fn beam_study<'py>(py: Python<'py>, preset: &str) -> PyResult<Bound<'py, PyAny>> {
    let base = sim::Scenario::preset(preset).map_err(value_err)?;
    let rows = py
        .detach(|| sim::beam_study(&base, &[640, 320, 160, 80]))
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(pythonize::pythonize(py, &rows)?)
}

/// Every estimator (thesis, precision, precision with fused control) on the thesis's
/// scenario, noise only, 5x speed, the geodesic mesh and `random_draws` scenarios with
/// random model errors: one dict per run (the CLI's estimator_study.json), with
/// `max_total_error_mm`, `lock_time_s`, `median_us_per_profile`, ... Runs in parallel.
#[pyfunction]
#[pyo3(
    signature = (random_draws = Whole::of(3), seed = Whole::of(1), course_length = None),
    text_signature = "(random_draws=3, seed=1, course_length=None)"
)]
pub(crate) fn estimator_study(
    py: Python<'_>,
    random_draws: Whole<usize>,
    seed: Whole<u64>,
    course_length: Option<f64>,
) -> PyResult<Bound<'_, PyAny>> {
    let (random_draws, seed) = (random_draws.get("random_draws")?, seed.get("seed")?);
    let config = sim::EstimatorStudyConfig {
        random_draws,
        seed,
        course_length,
    };
    let rows = py
        .detach(|| sim::estimator_study(&config, |_, _| {}))
        .map_err(|e| match e {
            sim::SimError::Config(_) => value_err(e),
            other => PyRuntimeError::new_err(other.to_string()),
        })?;
    Ok(pythonize::pythonize(py, &rows)?)
}

/// The workpieces built in this process: a sweep's runs on one worker share them.
static WORKPIECES: std::sync::LazyLock<sim::Workpieces> =
    std::sync::LazyLock::new(sim::Workpieces::new);

/// A sweep spec from a dict, a TOML file's path or TOML text.
pub(crate) fn sweep_spec(spec: &Bound<'_, PyAny>) -> PyResult<sim::SweepSpec> {
    if let Ok(dict) = spec.cast::<PyDict>() {
        let table: toml::Table =
            pythonize::depythonize(dict.as_any()).map_err(|e| value_err(format!("`spec`: {e}")))?;
        return sim::SweepSpec::from_table(table, None).map_err(value_err);
    }
    if let Ok(path) = spec.extract::<std::path::PathBuf>()
        && path.is_file()
    {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyOSError::new_err(format!("reading {}: {e}", path.display())))?;
        return sim::SweepSpec::from_toml(&text, path.parent()).map_err(value_err);
    }
    match spec.extract::<String>() {
        Ok(text) => sim::SweepSpec::from_toml(&text, None).map_err(value_err),
        Err(_) => Err(PyTypeError::new_err(
            "`spec`: a dict, the path of a spec file or its TOML text",
        )),
    }
}

/// Parses and checks a sweep spec (path, TOML text or dict): (self-contained TOML, runs,
/// each run's grid-cell label). ValueError naming the run and key of a bad spec.
#[pyfunction]
pub(crate) fn sweep_prepare(
    py: Python<'_>,
    spec: &Bound<'_, PyAny>,
) -> PyResult<(String, usize, Vec<String>)> {
    let spec = sweep_spec(spec)?;
    py.detach(|| spec.check()).map_err(value_err)?;
    let labels = (0..spec.len()).map(|i| spec.cell_label(i)).collect();
    Ok((spec.to_toml(), spec.len(), labels))
}

/// Runs run `index` of a sweep spec; its row (column -> value, in column order).
#[pyfunction]
pub(crate) fn sweep_run<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    index: Whole<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let index = index.get("index")?;
    let spec = sweep_spec(spec)?;
    let mut interrupted = false;
    let mut calls = 0u32;
    let row = py.detach(|| {
        sim::sweep_run(&spec, index, &WORKPIECES, || {
            calls += 1;
            if calls.is_multiple_of(64) {
                interrupted |= Python::attach(|py| py.check_signals().is_err());
            }
            !interrupted
        })
    });
    let row = match row {
        Err(sim::SimError::Interrupted(_)) => {
            return Err(PyKeyboardInterrupt::new_err("sweep run interrupted"));
        }
        other => other.map_err(value_err)?,
    };
    let dict = PyDict::new(py);
    for (name, value) in &row.columns {
        dict.set_item(name, pythonize::pythonize(py, value)?)?;
    }
    Ok(dict)
}
