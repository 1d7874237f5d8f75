//! The `scanservo._native` module: a thin pyo3 layer over the crates. numpy arrays in and
//! out, the GIL released in every call that computes, errors as ValueError / TypeError /
//! OSError naming the argument.

mod conv;
mod estimator;
mod registration;
mod replay;
mod robot;
mod scan;
mod simulation;

use pyo3::prelude::*;
use scanservo_icp as icp;
use scanservo_sim as sim;

use estimator::{CalibratingEstimator, Estimator, FilteringEstimator};
use registration::{IcpTarget, Registration};
use robot::Robot;
use scan::{LineScanner, Mesh};
use simulation::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Mesh>()?;
    m.add_class::<LineScanner>()?;
    m.add_class::<IcpTarget>()?;
    m.add_class::<Registration>()?;
    m.add_class::<Robot>()?;
    m.add_class::<Estimator>()?;
    m.add_class::<CalibratingEstimator>()?;
    m.add_class::<FilteringEstimator>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PRESETS", sim::PRESETS.to_vec())?;
    m.add("ICP_STATUSES", icp::Status::ALL.map(|s| s.name()).to_vec())?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(icp_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_native, m)?)?;
    m.add_function(wrap_pyfunction!(icp_study, m)?)?;
    m.add_function(wrap_pyfunction!(sensor_poses, m)?)?;
    m.add_function(wrap_pyfunction!(beam_study, m)?)?;
    m.add_function(wrap_pyfunction!(estimator_study, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_prepare, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_run, m)?)?;
    m.add_function(wrap_pyfunction!(replay::replay_native, m)?)?;
    m.add("MACHINE_DEPENDENT", sim::MACHINE_DEPENDENT.to_vec())?;
    m.add("ELLIPSOID_MAGNIFICATION", sim::ELLIPSOID_MAGNIFICATION)?;
    Ok(())
}
