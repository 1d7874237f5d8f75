//! The workpiece: its mesh in O (loaded or generated) and its ICP target, built once and
//! shared by the scenes of a sweep.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use nalgebra::Isometry3;
use scanservo_icp::Target;
use scanservo_scanner::Mesh;

use crate::error::{Result, SimError};
use crate::scenario::WorkpieceConfig;

/// The workpieces built so far, by their `[workpiece]` settings: the scenes of a sweep that
/// share a workpiece share its mesh, BVH and ICP target instead of building them per run.
#[derive(Default)]
pub struct Workpieces {
    built: Mutex<HashMap<String, Built>>,
}

/// A workpiece's mesh in O (offset applied) and its ICP target.
pub(crate) type Built = (Arc<Mesh>, Arc<Target>);

impl Workpieces {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The workpiece of `config`, built on its first request. Concurrent first requests for
    /// the same one may both build it; one of them is kept.
    pub fn get(&self, config: &WorkpieceConfig) -> Result<Built> {
        // Serialising the settings cannot fail (plain numbers and strings).
        let key = serde_json::to_string(config).unwrap_or_default();
        if let Some(b) = self.lock().get(&key) {
            return Ok(b.clone());
        }
        let built = build_workpiece(config)?;
        Ok(self.lock().entry(key).or_insert(built).clone())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Built>> {
        // A panic elsewhere while holding the lock leaves the map intact.
        self.built.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Loads or generates the mesh, moves it into O and builds its ICP target.
fn build_workpiece(config: &WorkpieceConfig) -> Result<Built> {
    let mesh = if config.file.is_empty() {
        Mesh::workpiece_with(&config.generator)
            .map_err(SimError::part("the generated workpiece"))?
    } else {
        Mesh::load(&config.file, config.scale).map_err(SimError::part("the workpiece file"))?
    };
    let [x, y, z] = config.offset;
    let mesh = Arc::new(mesh.transformed(&Isometry3::translation(x, y, z)));
    // One mesh for scanner and ICP: its BVH (the scanner's, and the exact ICP variants')
    // and the ICP's kd-tree over its topology are independent, built side by side, not
    // inside the first scan or registration of the loop.
    let (target, _) = rayon::join(|| Target::new(mesh.clone()), || mesh.bvh());
    let target = target.map_err(SimError::part("the ICP target"))?;
    Ok((mesh, Arc::new(target)))
}
