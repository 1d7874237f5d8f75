//! Sweeps (`scanservo sweep`, Python `scanservo.sweep`; docs/sweeps.md): many closed-loop
//! runs of one base scenario, with keys fixed, on a grid or drawn at random. A run's
//! scenario follows from the spec and its index alone, so any machine can run any run.

use std::path::Path;

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use crate::error::{Result, SimError};
use crate::scenario::merge;
use crate::{Scenario, Scene, Workpieces, simulate};

/// Summary columns that measure the machine, not the run: they differ between two runs of
/// the same scenario (and with them a run's row, nothing else).
pub const MACHINE_DEPENDENT: [&str; 15] = [
    "wall_time_s",
    "realtime_factor",
    "icp_median_latency_us",
    "compute.acquisition.median_us",
    "compute.acquisition.p99_us",
    "compute.acquisition.max_us",
    "compute.acquisition.over_budget",
    "compute.tracking.median_us",
    "compute.tracking.p99_us",
    "compute.tracking.max_us",
    "compute.tracking.over_budget",
    "compute.slip.median_us",
    "compute.slip.p99_us",
    "compute.slip.max_us",
    "compute.slip.over_budget",
];

/// The spec as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct SpecFile {
    preset: String,
    scenario: String,
    samples: i64,
    seed: i64,
    fixed: toml::Table,
    cases: Vec<toml::Table>,
    grid: toml::Table,
    random: toml::Table,
}

impl Default for SpecFile {
    fn default() -> Self {
        Self {
            preset: "estimation".into(),
            scenario: String::new(),
            samples: 1,
            seed: 0,
            fixed: toml::Table::new(),
            cases: Vec::new(),
            grid: toml::Table::new(),
            random: toml::Table::new(),
        }
    }
}

/// How a `[random]` key is drawn, per run (per element for a list-valued key).
#[derive(Debug, Clone, PartialEq)]
enum Draw {
    Uniform(f64, f64),
    Normal(Normal<f64>),
    Integers(i64, i64),
    Choice(Vec<toml::Value>),
}

/// A `[random]` key: its draw and how many elements (None: a single value).
#[derive(Debug, Clone, PartialEq)]
struct RandomKey {
    key: String,
    draw: Draw,
    size: Option<usize>,
}

/// A parsed, checked sweep spec.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    file: SpecFile,
    /// Named sets of keys (`[[cases]]`): the slowest dimension of the cells.
    cases: Vec<(String, toml::Table)>,
    grid: Vec<(String, Vec<toml::Value>)>,
    random: Vec<RandomKey>,
    samples: usize,
    seed: u64,
    /// Per cell: the keys on top of the preset (fixed, the case's, the grid point's).
    cells: Vec<toml::Table>,
    /// Per cell and `[random]` key: its elements (None: a single value). A key without
    /// `size` has as many as the cell's scenario's value where that is a list (a joint
    /// vector as many as the arm has joints).
    sizes: Vec<Vec<Option<usize>>>,
}

/// One finished run: its index and its columns in order (parameters, then the summary's
/// numbers flattened with dotted names, then `error`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
    /// The run's index in the sweep.
    pub index: usize,
    /// Name and value of each column (null where the run has no value).
    pub columns: Vec<(String, Json)>,
}

fn spec_err(key: &str, why: impl std::fmt::Display) -> SimError {
    SimError::Config(format!("sweep spec: `{key}`: {why}"))
}

/// The `[[cases]]` of a spec with their names, each named once.
fn named_cases(cases_in: &[toml::Table]) -> Result<Vec<(String, toml::Table)>> {
    let mut cases: Vec<(String, toml::Table)> = Vec::new();
    for (i, case) in cases_in.iter().enumerate() {
        let mut keys = case.clone();
        let name = match keys.remove("name") {
            Some(toml::Value::String(n)) if !n.is_empty() => n,
            _ => {
                return Err(spec_err(
                    &format!("cases[{i}].name"),
                    "each case needs a name",
                ));
            }
        };
        if cases.iter().any(|(n, _)| *n == name) {
            return Err(spec_err(
                &format!("cases[{i}].name"),
                format!("`{name}` twice"),
            ));
        }
        cases.push((name, keys));
    }
    Ok(cases)
}

impl SweepSpec {
    /// Reads and checks ([`SweepSpec::check`]) a spec file; a `scenario` file in it is read
    /// relative to the spec's folder.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SimError::Config(format!("reading {}: {e}", path.display())))?;
        let spec = Self::from_toml(&text, path.parent())?;
        spec.check()?;
        Ok(spec)
    }

    /// Parses a spec (TOML); `dir` is where a `scenario` file is looked for (relative to the
    /// working directory without one). The spec's own keys and each grid cell's scenario are
    /// checked here; [`SweepSpec::check`] checks every run's.
    pub fn from_toml(text: &str, dir: Option<&Path>) -> Result<Self> {
        let table: toml::Table =
            toml::from_str(text).map_err(|e| SimError::Config(format!("sweep spec: {e}")))?;
        Self::from_table(table, dir)
    }

    /// As [`SweepSpec::from_toml`], from keys already parsed (the Python layer's dicts).
    pub fn from_table(table: toml::Table, dir: Option<&Path>) -> Result<Self> {
        let mut file: SpecFile = table
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Config(format!("sweep spec: {e}")))?;
        // The scenario file becomes part of `fixed`: the spec is then self-contained.
        if !file.scenario.is_empty() {
            let path = match dir {
                Some(d) => d.join(&file.scenario),
                None => file.scenario.clone().into(),
            };
            let text = std::fs::read_to_string(&path)
                .map_err(|e| spec_err("scenario", format!("reading {}: {e}", path.display())))?;
            let mut keys: toml::Table = toml::from_str(&text)
                .map_err(|e| spec_err("scenario", format!("{}: {e}", path.display())))?;
            merge(&mut keys, std::mem::take(&mut file.fixed));
            file.fixed = keys;
            file.scenario.clear();
        }
        let samples = usize::try_from(file.samples)
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| spec_err("samples", "must be a positive count"))?;
        let seed =
            u64::try_from(file.seed).map_err(|_| spec_err("seed", "must be non-negative"))?;
        let mut grid = Vec::new();
        leaves(&file.grid, "", &|v| v.is_array(), &mut grid)?;
        let grid = grid
            .into_iter()
            .map(|(key, v)| match v {
                toml::Value::Array(values) if !values.is_empty() => Ok((key, values)),
                _ => Err(spec_err(
                    &format!("grid.{key}"),
                    "needs a non-empty list of values",
                )),
            })
            .collect::<Result<Vec<_>>>()?;
        let cases = named_cases(&file.cases)?;
        let mut random = Vec::new();
        leaves(&file.random, "", &is_draw, &mut random)?;
        let random = random
            .into_iter()
            .map(|(key, v)| random_key(key, &v))
            .collect::<Result<Vec<_>>>()?;
        let mut spec = Self {
            file,
            cases,
            grid,
            random,
            samples,
            seed,
            cells: Vec::new(),
            sizes: Vec::new(),
        };
        spec.cells = (0..spec.cell_count())
            .map(|cell| spec.cell_keys(cell))
            .collect::<Result<_>>()?;
        spec.sizes = (0..spec.cell_count())
            .map(|cell| {
                spec.cell_sizes(cell)
                    .map_err(|e| spec.in_run(cell * spec.samples, e))
            })
            .collect::<Result<_>>()?;
        Ok(spec)
    }

    /// Builds and validates every run's scenario (not its scene): a bad key or a draw out of
    /// range is an error naming the run and the key, before any run starts.
    pub fn check(&self) -> Result<()> {
        for index in 0..self.len() {
            self.scenario(index).map_err(|e| self.in_run(index, e))?;
        }
        Ok(())
    }

    /// `e` as an error of run `index`, named by its cell and sample.
    fn in_run(&self, index: usize, e: SimError) -> SimError {
        let why = match e {
            SimError::Config(m) => m,
            other => other.to_string(),
        };
        let cell = match self.cell_label(index) {
            l if l.is_empty() => l,
            l => format!("{l}, "),
        };
        SimError::Config(format!(
            "sweep spec: run {index} ({cell}sample {}): {why}",
            index % self.samples
        ))
    }

    /// The spec as TOML, self-contained (a `scenario` file inlined into `fixed`): what the
    /// workers of a cluster get.
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.file).unwrap_or_else(|e| format!("# cannot serialise: {e}"))
    }

    /// Runs: grid cells times samples.
    pub fn len(&self) -> usize {
        self.cell_count() * self.samples
    }

    /// True for a sweep of no runs (never: the spec asks for at least one).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cells: cases times grid points (1 without either).
    pub fn cell_count(&self) -> usize {
        self.cases.len().max(1) * self.grid_points()
    }

    fn grid_points(&self) -> usize {
        self.grid.iter().map(|(_, v)| v.len()).product()
    }

    /// The case of cell `cell`, if the spec has cases.
    fn case(&self, cell: usize) -> Option<&(String, toml::Table)> {
        self.cases.get(cell / self.grid_points())
    }

    /// The grid values of cell `cell` (first key slowest), as columns.
    fn cell_values(&self, cell: usize) -> Vec<(String, toml::Value)> {
        let mut rest = cell % self.grid_points();
        let mut out: Vec<_> = self
            .grid
            .iter()
            .rev()
            .map(|(key, values)| {
                let v = values[rest % values.len()].clone();
                rest /= values.len();
                (key.clone(), v)
            })
            .collect();
        out.reverse();
        out
    }

    fn cell_keys(&self, cell: usize) -> Result<toml::Table> {
        let mut keys = self.file.fixed.clone();
        if let Some((_, case)) = self.case(cell) {
            merge(&mut keys, case.clone());
        }
        for (key, value) in self.cell_values(cell) {
            set(&mut keys, &key, value).map_err(|why| spec_err(&format!("grid.{key}"), why))?;
        }
        Ok(keys)
    }

    fn cell_sizes(&self, cell: usize) -> Result<Vec<Option<usize>>> {
        let s = Scenario::from_table(self.cells[cell].clone(), &self.file.preset)?;
        let base = toml::Table::try_from(s).map_err(|e| SimError::Config(e.to_string()))?;
        Ok(self
            .random
            .iter()
            .map(|r| {
                r.size.or(match get(&base, &r.key) {
                    Some(toml::Value::Array(a)) => Some(a.len()),
                    _ => None,
                })
            })
            .collect())
    }

    /// The keys on top of the preset for run `index` and its parameter columns. The random
    /// draws follow from the master seed and the run's sample number, not its grid cell:
    /// every cell sees the same draws (common random numbers, for comparing cells).
    pub fn run_keys(&self, index: usize) -> Result<(toml::Table, Vec<(String, Json)>)> {
        if index >= self.len() {
            return Err(SimError::Config(format!(
                "sweep run {index}: the sweep has {} runs",
                self.len()
            )));
        }
        let (cell, sample) = (index / self.samples, index % self.samples);
        let mut keys = self.cells[cell].clone();
        let mut columns = vec![
            ("index".to_string(), Json::from(index)),
            ("sample".to_string(), Json::from(sample)),
        ];
        if let Some((name, _)) = self.case(cell) {
            columns.push(("case".into(), Json::from(name.as_str())));
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix(mix(self.seed) ^ sample as u64));
        // The noise seed is drawn first, whether or not a key sets it, so that setting one
        // leaves the other draws as they were.
        let noise_seed = rng.random::<u32>() as i64;
        if get(&keys, "seed").is_none() {
            keys.insert("seed".into(), toml::Value::Integer(noise_seed));
        }
        for (key, value) in self.cell_values(cell) {
            push_columns(&mut columns, &key, &value);
        }
        for (r, size) in self.random.iter().zip(&self.sizes[cell]) {
            let value = match *size {
                None => r.draw.sample(&mut rng),
                Some(n) => toml::Value::Array((0..n).map(|_| r.draw.sample(&mut rng)).collect()),
            };
            push_columns(&mut columns, &r.key, &value);
            set(&mut keys, &r.key, value)
                .map_err(|why| spec_err(&format!("random.{}", r.key), why))?;
        }
        if let Some(seed) = get(&keys, "seed") {
            push_columns(&mut columns, "seed", &seed.clone());
        }
        Ok((keys, columns))
    }

    /// The scenario of run `index`.
    pub fn scenario(&self, index: usize) -> Result<Scenario> {
        let (keys, _) = self.run_keys(index)?;
        Scenario::from_table(keys, &self.file.preset)
    }

    /// Label of the cell of run `index`: its case's name and `key=value` of its grid values
    /// (empty without either).
    pub fn cell_label(&self, index: usize) -> String {
        let cell = index / self.samples;
        let case = self.case(cell).map(|(name, _)| name.clone());
        case.into_iter()
            .chain(self.cell_values(cell).iter().map(|(k, v)| match v {
                toml::Value::String(s) => format!("{k}={s}"),
                v => format!("{k}={v}"),
            }))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// SplitMix64's finaliser: spreads a seed's bits over the word.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Draw {
    fn sample(&self, rng: &mut Xoshiro256PlusPlus) -> toml::Value {
        match self {
            Self::Uniform(lo, hi) => toml::Value::Float(lo + (hi - lo) * rng.random::<f64>()),
            Self::Normal(n) => toml::Value::Float(n.sample(rng)),
            Self::Integers(lo, hi) => toml::Value::Integer(rng.random_range(*lo..=*hi)),
            Self::Choice(values) => values[rng.random_range(0..values.len())].clone(),
        }
    }
}

const DRAWS: [&str; 4] = ["uniform", "normal", "integers", "choice"];

fn is_draw(v: &toml::Value) -> bool {
    v.as_table()
        .is_some_and(|t| t.keys().any(|k| DRAWS.contains(&k.as_str())))
}

fn random_key(key: String, value: &toml::Value) -> Result<RandomKey> {
    let name = format!("random.{key}");
    let bad = |why: &str| Err(spec_err(&name, why));
    let Some(t) = value.as_table() else {
        return bad("needs a draw such as `{ uniform = [low, high] }`");
    };
    let size = match t.get("size") {
        None => None,
        Some(toml::Value::Integer(n)) if *n > 0 => Some(*n as usize),
        Some(_) => return bad("`size` must be a positive count"),
    };
    let kinds: Vec<_> = t.keys().filter(|k| DRAWS.contains(&k.as_str())).collect();
    if let Some(k) = t
        .keys()
        .find(|k| !DRAWS.contains(&k.as_str()) && *k != "size")
    {
        return bad(&format!(
            "unknown key `{k}` (one of {}, size)",
            DRAWS.join(", ")
        ));
    }
    if kinds.len() != 1 {
        return bad("needs exactly one of uniform, normal, integers, choice");
    }
    let pair = |v: &toml::Value| -> Option<(f64, f64)> {
        let a = v.as_array()?;
        let num = |x: &toml::Value| x.as_float().or(x.as_integer().map(|i| i as f64));
        (a.len() == 2).then_some((num(&a[0])?, num(&a[1])?))
    };
    let arg = &t[kinds[0].as_str()];
    let draw = match kinds[0].as_str() {
        "uniform" => match pair(arg) {
            Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo <= hi => Draw::Uniform(lo, hi),
            _ => return bad("`uniform = [low, high]` with low <= high"),
        },
        "normal" => match pair(arg) {
            Some((mean, sd)) if mean.is_finite() && sd.is_finite() && sd >= 0.0 => {
                Draw::Normal(Normal::new(mean, sd).expect("a finite, non-negative sigma"))
            }
            _ => return bad("`normal = [mean, standard deviation]` with a non-negative deviation"),
        },
        "integers" => match arg.as_array().map(|a| a.as_slice()) {
            Some([toml::Value::Integer(lo), toml::Value::Integer(hi)]) if lo <= hi => {
                Draw::Integers(*lo, *hi)
            }
            _ => return bad("`integers = [low, high]` (both included) with low <= high"),
        },
        _ => match arg.as_array() {
            Some(values) if !values.is_empty() => Draw::Choice(values.clone()),
            _ => return bad("`choice` needs a non-empty list of values"),
        },
    };
    Ok(RandomKey { key, draw, size })
}

/// The leaves of a `[grid]` or `[random]` table as dotted keys; a quoted key's own dots
/// count as nesting too (`"trajectory.speed"` is `trajectory.speed`).
fn leaves(
    table: &toml::Table,
    prefix: &str,
    is_leaf: &dyn Fn(&toml::Value) -> bool,
    out: &mut Vec<(String, toml::Value)>,
) -> Result<()> {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            v if is_leaf(v) => out.push((key, v.clone())),
            toml::Value::Table(t) => leaves(t, &key, is_leaf, out)?,
            _ => out.push((key, v.clone())),
        }
    }
    Ok(())
}

/// The value at a dotted key.
fn get<'t>(table: &'t toml::Table, key: &str) -> Option<&'t toml::Value> {
    let mut parts = key.split('.');
    let mut v = table.get(parts.next()?)?;
    for p in parts {
        v = v.as_table()?.get(p)?;
    }
    Some(v)
}

/// Sets the value at a dotted key, creating the tables on the way.
fn set(table: &mut toml::Table, key: &str, value: toml::Value) -> std::result::Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().ok_or("an empty key")?;
    let mut t = table;
    for p in path {
        t = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    t.insert(last.to_string(), value);
    Ok(())
}

/// A parameter's columns: one per element of a list (`key[0]`, `key[1]`, ...).
fn push_columns(columns: &mut Vec<(String, Json)>, key: &str, value: &toml::Value) {
    match value {
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                push_columns(columns, &format!("{key}[{i}]"), v);
            }
        }
        v => columns.push((key.to_string(), toml_to_json(v))),
    }
}

fn toml_to_json(v: &toml::Value) -> Json {
    match v {
        toml::Value::String(s) => Json::from(s.as_str()),
        toml::Value::Integer(i) => Json::from(*i),
        toml::Value::Float(f) => Json::from(*f),
        toml::Value::Boolean(b) => Json::from(*b),
        other => Json::from(other.to_string()),
    }
}

/// A JSON object's scalars as dotted columns (lists left out: events, twists). `shape` is
/// the same object with every optional section present: an absent section (`null` where
/// `shape` has an object) gives its columns as nulls, so every row has the same columns.
fn flatten(prefix: &str, value: &Json, shape: &Json, out: &mut Vec<(String, Json)>) {
    let Json::Object(fields) = shape else {
        if !shape.is_array() {
            out.push((prefix.to_string(), value.clone()));
        }
        return;
    };
    for (k, field_shape) in fields {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        flatten(&key, value.get(k).unwrap_or(&Json::Null), field_shape, out);
    }
}

/// A summary with every optional section present, the shape of a row's summary columns.
fn summary_shape() -> Json {
    let summary = crate::Summary {
        calibration: Some(Default::default()),
        ..Default::default()
    };
    serde_json::to_value(summary).unwrap_or_default()
}

/// Runs run `index` of `spec` (its workpiece from `workpieces`) and returns its row. A run
/// that cannot be set up or stops early is a row too, with `error` saying why; `keep_going`
/// is asked now and then, and a run it stops is an [`SimError::Interrupted`] error, not a
/// row.
pub fn sweep_run(
    spec: &SweepSpec,
    index: usize,
    workpieces: &Workpieces,
    mut keep_going: impl FnMut() -> bool,
) -> Result<SweepRow> {
    let (keys, mut columns) = spec.run_keys(index)?;
    let scenario = Scenario::from_table(keys, &spec.file.preset)?;
    // A run that cannot be set up has no summary: its columns are null.
    let (summary, error) = match Scene::with_workpieces(&scenario, workpieces) {
        Ok(scene) => {
            let result = simulate(&scene, |_| keep_going());
            if let Some(e @ SimError::Interrupted(_)) = result.error {
                return Err(e);
            }
            let summary = serde_json::to_value(&result.summary)
                .map_err(|e| SimError::Config(e.to_string()))?;
            (summary, result.error.map(|e| e.to_string()))
        }
        Err(e) => (Json::Null, Some(e.to_string())),
    };
    let mut flat = Vec::new();
    flatten("", &summary, &summary_shape(), &mut flat);
    for (k, v) in flat {
        if columns.iter().all(|(c, _)| *c != k) {
            columns.push((k, v));
        }
    }
    columns.push(("error".into(), error.map_or(Json::Null, Json::from)));
    Ok(SweepRow { index, columns })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<SweepSpec> {
        let s = SweepSpec::from_toml(text, None)?;
        s.check()?;
        Ok(s)
    }

    #[test]
    fn grid_cells_and_samples_index_the_runs() {
        let s = spec(
            "samples = 3\n[grid]\ntrajectory.speed = [0.01, 0.02]\npreset = [\"estimation\", \"pd\"]\n",
        )
        .unwrap();
        assert_eq!((s.cell_count(), s.len()), (4, 12));
        // Keys in order (BTreeMap: `preset` before `trajectory`), the first slowest.
        assert_eq!(s.cell_label(4), "preset=estimation, trajectory.speed=0.02");
        assert_eq!(s.cell_label(6), "preset=pd, trajectory.speed=0.01");
        let sc = s.scenario(10).unwrap();
        assert_eq!((sc.preset.as_str(), sc.trajectory.speed), ("pd", 0.02));
        assert!(!sc.run.estimation);
    }

    #[test]
    fn draws_depend_on_the_sample_not_on_the_cell_nor_the_other_keys() {
        let text = "samples = 4\nseed = 9\n[grid]\npreset = [\"estimation\", \"precision\"]\n\
                    [random]\nrobot.model_error_d_y = { uniform = [-0.002, 0.002] }\n";
        let s = spec(text).unwrap();
        let d_y = |i| s.scenario(i).unwrap().robot.model_error_d_y;
        assert_eq!(d_y(1).len(), 7, "the size is the joint vector's");
        assert_eq!(d_y(1), d_y(5), "sample 1 of both cells");
        assert_ne!(d_y(1), d_y(2));
        assert!(d_y(3).iter().all(|v| v.abs() <= 0.002));
        // The same (spec, index) gives the same scenario, parsed anew.
        assert_eq!(
            spec(text).unwrap().scenario(3).unwrap(),
            s.scenario(3).unwrap()
        );
        // A fixed noise seed leaves the draws as they were.
        let fixed = spec(&format!("{text}[fixed]\nseed = 5\n")).unwrap();
        assert_eq!(fixed.scenario(3).unwrap().robot.model_error_d_y, d_y(3));
        assert_eq!(fixed.scenario(3).unwrap().seed, 5);
        assert_ne!(s.scenario(3).unwrap().seed, s.scenario(2).unwrap().seed);
    }

    #[test]
    fn a_joint_vector_has_the_cells_arm_s_length() {
        let ur10 = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/ur10.toml");
        let text = std::fs::read_to_string(ur10).unwrap().replace(
            "examples/ur10/",
            &format!("{}/../../examples/ur10/", env!("CARGO_MANIFEST_DIR")),
        );
        let mut ur10_keys: toml::Table = toml::from_str(&text).unwrap();
        ur10_keys.insert("name".into(), "ur10".into());
        let mut cases = toml::Table::new();
        cases.insert(
            "cases".into(),
            toml::Value::Array(vec![
                toml::Value::Table(toml::from_str("name = \"iiwa\"").unwrap()),
                toml::Value::Table(ur10_keys),
            ]),
        );
        let mut table: toml::Table =
            toml::from_str("[random]\nrobot.model_error_d_y = { uniform = [-0.001, 0.001] }\n")
                .unwrap();
        table.extend(cases);
        let s = SweepSpec::from_table(table, None).unwrap();
        s.check().unwrap();
        assert_eq!(s.scenario(0).unwrap().robot.model_error_d_y.len(), 7);
        assert_eq!(s.scenario(1).unwrap().robot.model_error_d_y.len(), 6);
    }

    #[test]
    fn the_columns_name_every_parameter() {
        let s = spec(
            "[random]\n\"trajectory.speed\" = { normal = [0.02, 0.0] }\n\
             workpiece.generator.tessellation = { choice = [\"geodesic\"] }\n\
             robot.model_error_q_deg = { integers = [1, 1], size = 7 }\n",
        )
        .unwrap();
        let (_, columns) = s.run_keys(0).unwrap();
        let names: Vec<_> = columns.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            names[..3],
            ["index", "sample", "robot.model_error_q_deg[0]"]
        );
        assert!(names.contains(&"trajectory.speed"));
        assert!(names.contains(&"workpiece.generator.tessellation"));
        assert_eq!(*names.last().unwrap(), "seed");
        let sc = s.scenario(0).unwrap();
        assert_eq!(sc.trajectory.speed, 0.02);
        assert_eq!(sc.robot.model_error_q_deg, vec![1.0; 7]);
    }

    #[test]
    fn cases_are_the_slowest_dimension_of_the_cells() {
        let s = spec(
            "samples = 2\n[[cases]]\nname = \"thesis\"\npreset = \"estimation\"\n\
             [[cases]]\nname = \"fused\"\npreset = \"precision\"\n\
             estimator.calibration.output.calibrated_control = false\n\
             [grid]\ntrajectory.speed = [0.01, 0.02]\n",
        )
        .unwrap();
        assert_eq!((s.cell_count(), s.len()), (4, 8));
        assert_eq!(s.cell_label(5), "fused, trajectory.speed=0.01");
        let sc = s.scenario(6).unwrap();
        assert_eq!(
            (sc.preset.as_str(), sc.trajectory.speed),
            ("precision", 0.02)
        );
        assert!(!sc.estimator.calibration.output.calibrated_control);
        let (_, columns) = s.run_keys(1).unwrap();
        assert_eq!(columns[2], ("case".into(), Json::from("thesis")));
        assert_eq!(SweepSpec::from_toml(&s.to_toml(), None).unwrap(), s);
    }

    #[test]
    fn a_run_that_cannot_be_set_up_is_a_row_with_the_same_columns() {
        let s = spec(
            "[fixed]\ntrajectory.length = 0.005\nloop.settle_time = 0.1\n\
             workpiece.generator.triangles = 5000\n\
             [grid]\nworkpiece.file = [\"\", \"/nonexistent/part.stl\"]\n",
        )
        .unwrap();
        let workpieces = Workpieces::new();
        let ok = sweep_run(&s, 0, &workpieces, || true).unwrap();
        let failed = sweep_run(&s, 1, &workpieces, || true).unwrap();
        let names = |r: &SweepRow| r.columns.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>();
        assert_eq!(names(&ok), names(&failed));
        let value =
            |r: &SweepRow, key: &str| r.columns.iter().find(|(k, _)| k == key).unwrap().1.clone();
        assert_eq!(value(&ok, "error"), Json::Null);
        assert!(value(&ok, "max_total_error_mm").as_f64().unwrap() > 0.0);
        // The thesis's estimator has no calibration: its section's columns are null.
        assert_eq!(value(&ok, "calibration.course_error_mm"), Json::Null);
        assert!(
            value(&failed, "error")
                .as_str()
                .unwrap()
                .contains("/nonexistent/part.stl")
        );
        assert_eq!(value(&failed, "max_total_error_mm"), Json::Null);
        // Interrupted: an error, not a row.
        assert!(matches!(
            sweep_run(&s, 0, &workpieces, || false),
            Err(SimError::Interrupted(_))
        ));
    }

    #[test]
    fn a_workpiece_is_built_once_per_cache() {
        let workpieces = Workpieces::new();
        let mut config = crate::WorkpieceConfig::default();
        config.generator.triangles = 2_000;
        let (a, ta) = workpieces.get(&config).unwrap();
        let (b, tb) = workpieces.get(&config).unwrap();
        assert!(std::sync::Arc::ptr_eq(&a, &b) && std::sync::Arc::ptr_eq(&ta, &tb));
        config.offset[2] += 0.001;
        let (c, _) = workpieces.get(&config).unwrap();
        assert!(!std::sync::Arc::ptr_eq(&a, &c));
        assert!((c.vertices()[0].z - a.vertices()[0].z - 0.001).abs() < 1e-12);
    }

    #[test]
    fn a_bad_spec_names_the_key() {
        for (text, key) in [
            ("sample = 3\n", "sample"),
            ("samples = -1\n", "samples"),
            ("samples = 0\n", "samples"),
            ("seed = -2\n", "seed"),
            ("[grid]\ntrajectory.speed = []\n", "grid.trajectory.speed"),
            ("[grid]\ntrajectory.speed = 0.1\n", "grid.trajectory.speed"),
            (
                "[random]\ntrajectory.speed = { uniform = [0.2, 0.1] }\n",
                "random.trajectory.speed",
            ),
            (
                "[random]\ntrajectory.speed = { normal = [0.1, -1] }\n",
                "random.trajectory.speed",
            ),
            ("[random]\nseed = { integers = [3, 1] }\n", "random.seed"),
            ("[random]\npreset = { choice = [] }\n", "random.preset"),
            ("[random]\nx = { uniform = [0, 1], sigma = 2 }\n", "sigma"),
            ("[random]\nx = { uniform = [0, 1], size = 0 }\n", "size"),
            ("[fixed]\ntrajectory.sped = 0.1\n", "sped"),
            (
                "[grid]\ntrajectory.speed = [0.01, -1.0]\n",
                "run 1 (trajectory.speed=-1.0, sample 0): `trajectory`: invalid parameter `speed`",
            ),
            ("scenario = \"/nonexistent/base.toml\"\n", "scenario"),
            ("[[cases]]\npreset = \"pd\"\n", "cases[0].name"),
            (
                "[[cases]]\nname = \"a\"\n[[cases]]\nname = \"a\"\n",
                "cases[1].name",
            ),
            ("[[cases]]\nname = \"a\"\nloop.sped = 1\n", "sped"),
        ] {
            let e = spec(text).expect_err(text).to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn the_spec_round_trips_through_its_toml() {
        let dir = std::env::temp_dir().join(format!("scanservo-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("base.toml"),
            "[trajectory]\nspeed = 0.03\nlength = 0.02\n",
        )
        .unwrap();
        let text = "scenario = \"base.toml\"\nsamples = 2\n[fixed.trajectory]\nlength = 0.03\n\
                    [random]\nrobot.workpiece_mass = { uniform = [1, 3] }\n";
        let s = SweepSpec::from_toml(text, Some(&dir)).unwrap();
        let sc = s.scenario(1).unwrap();
        assert_eq!((sc.trajectory.speed, sc.trajectory.length), (0.03, 0.03));
        let again = SweepSpec::from_toml(&s.to_toml(), None).unwrap();
        assert_eq!(again, s);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
