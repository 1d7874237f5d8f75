//! `scanservo sweep`: a spec's runs in parallel. Each finished run is written as its own
//! row file in `rows/` (written aside and renamed, so a killed sweep leaves none half
//! written), which a resumed sweep skips; `results.parquet` is rewritten (also aside) from
//! the rows as they come and at the end, when a table and `distribution.png` follow.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use parquet::basic::{LogicalType, Repetition, Type as Physical};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use scanservo::sim::{DistributionPanel, SimError, SweepRow, SweepSpec, Workpieces, sweep_run};
use serde_json::Value as Json;

/// What `scanservo sweep` was asked.
pub struct Options {
    pub spec: PathBuf,
    pub out: PathBuf,
    pub jobs: usize,
    pub quiet: bool,
}

/// Writes `bytes` to `path` through a file beside it, synced and renamed: `path` is either
/// its old content or the new one, also if the process is killed meanwhile.
fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let mut f =
        std::fs::File::create(&tmp).with_context(|| format!("writing {}", tmp.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}

/// The rows already written, by index; stray temporary files are removed.
fn read_rows(dir: &Path, runs: usize) -> anyhow::Result<BTreeMap<usize, SweepRow>> {
    let mut rows = BTreeMap::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with(".tmp") {
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
            continue;
        }
        let Some(index) = name
            .strip_suffix(".json")
            .and_then(|s| s.parse::<usize>().ok())
        else {
            continue;
        };
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let row: SweepRow = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a sweep row; remove it to run it again",
                path.display()
            )
        })?;
        if row.index != index || index >= runs {
            bail!(
                "{} does not belong to this sweep of {runs} runs",
                path.display()
            );
        }
        rows.insert(index, row);
    }
    Ok(rows)
}

/// A column's values in Parquet's terms.
enum Column {
    Bool(Vec<bool>),
    Int(Vec<i64>),
    Float(Vec<f64>),
    Text(Vec<ByteArray>),
}

/// The columns of `rows` in order of first appearance, each typed by its values (integers
/// beside floats become floats; anything beside text becomes text), absent values null.
fn columns<'r>(
    rows: impl Iterator<Item = &'r SweepRow> + Clone,
) -> Vec<(String, Column, Vec<i16>)> {
    let mut names: Vec<String> = Vec::new();
    let mut kinds: Vec<u8> = Vec::new(); // 0 null, 1 bool, 2 int, 3 float, 4 text
    let mut position = std::collections::HashMap::new();
    for row in rows.clone() {
        for (k, v) in &row.columns {
            let kind = match v {
                Json::Null => 0,
                Json::Bool(_) => 1,
                Json::Number(n) if n.is_i64() || n.is_u64() => 2,
                Json::Number(_) => 3,
                _ => 4,
            };
            let i = *position.entry(k.clone()).or_insert_with(|| {
                names.push(k.clone());
                kinds.push(0);
                names.len() - 1
            });
            kinds[i] = match (kinds[i], kind) {
                (a, 0) => a,
                (0, b) => b,
                (a, b) if a == b => a,
                (2, 3) | (3, 2) => 3,
                _ => 4,
            };
        }
    }
    names
        .into_iter()
        .zip(kinds)
        .map(|(name, kind)| {
            let values = rows.clone().map(|r| {
                r.columns
                    .iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v)
                    .filter(|v| !v.is_null())
            });
            let levels = values.clone().map(|v| v.is_some() as i16).collect();
            let present = values.flatten();
            let column = match kind {
                1 => Column::Bool(present.filter_map(Json::as_bool).collect()),
                2 => Column::Int(present.filter_map(Json::as_i64).collect()),
                3 => Column::Float(present.filter_map(Json::as_f64).collect()),
                _ => Column::Text(
                    present
                        .map(|v| match v {
                            Json::String(s) => ByteArray::from(s.as_str()),
                            other => ByteArray::from(other.to_string().as_str()),
                        })
                        .collect(),
                ),
            };
            (name, column, levels)
        })
        .collect()
}

/// The rows as one Parquet file (one row group, every column optional, uncompressed).
fn parquet_bytes(rows: &BTreeMap<usize, SweepRow>) -> anyhow::Result<Vec<u8>> {
    let columns = columns(rows.values());
    let fields = columns
        .iter()
        .map(|(name, column, _)| {
            let (physical, logical) = match column {
                Column::Bool(_) => (Physical::BOOLEAN, None),
                Column::Int(_) => (Physical::INT64, None),
                Column::Float(_) => (Physical::DOUBLE, None),
                Column::Text(_) => (Physical::BYTE_ARRAY, Some(LogicalType::String)),
            };
            Ok(Arc::new(
                Type::primitive_type_builder(name, physical)
                    .with_repetition(Repetition::OPTIONAL)
                    .with_logical_type(logical)
                    .build()?,
            ))
        })
        .collect::<parquet::errors::Result<Vec<_>>>()?;
    let schema = Arc::new(
        Type::group_type_builder("sweep")
            .with_fields(fields)
            .build()?,
    );
    let mut buffer = Vec::new();
    let mut writer = SerializedFileWriter::new(
        &mut buffer,
        schema,
        Arc::new(WriterProperties::builder().build()),
    )?;
    let mut group = writer.next_row_group()?;
    let mut next = columns.iter();
    while let Some(mut w) = group.next_column()? {
        let (_, column, levels) = next.next().context("parquet: more columns than fields")?;
        let levels = Some(levels.as_slice());
        match column {
            Column::Bool(v) => w.typed::<BoolType>().write_batch(v, levels, None)?,
            Column::Int(v) => w.typed::<Int64Type>().write_batch(v, levels, None)?,
            Column::Float(v) => w.typed::<DoubleType>().write_batch(v, levels, None)?,
            Column::Text(v) => w.typed::<ByteArrayType>().write_batch(v, levels, None)?,
        };
        w.close()?;
    }
    group.close()?;
    writer.close()?;
    Ok(buffer)
}

/// The value of column `key` as a float, if it has one.
pub fn float(row: &SweepRow, key: &str) -> Option<f64> {
    row.columns
        .iter()
        .find(|(k, _)| k == key)
        .and_then(|(_, v)| v.as_f64())
}

/// Median, 99th percentile and maximum (nearest rank) of the finite values.
fn quantiles(mut v: Vec<f64>) -> Option<[f64; 3]> {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (!v.is_empty()).then(|| [at(0.5), at(0.99), v[v.len() - 1]])
}

const TABLE: [(&str, &str); 5] = [
    ("max_total_error_mm", "max total error (mm)"),
    ("max_total_error_deg", "max total error (deg)"),
    (
        "max_pose_estimation_error_mm",
        "max pose estimation error (mm)",
    ),
    (
        "max_pose_estimation_error_deg",
        "max pose estimation error (deg)",
    ),
    ("lock_time_s", "time to lock on (s)"),
];

/// The rows grouped by grid cell, in the cells' order.
fn groups<'r>(
    spec: &SweepSpec,
    rows: &'r BTreeMap<usize, SweepRow>,
) -> Vec<(String, Vec<&'r SweepRow>)> {
    let mut out: Vec<(String, Vec<&SweepRow>)> = Vec::new();
    for row in rows.values() {
        let label = match spec.cell_label(row.index) {
            l if l.is_empty() => "all runs".to_string(),
            l => l,
        };
        match out.iter_mut().find(|(l, _)| *l == label) {
            Some((_, g)) => g.push(row),
            None => out.push((label, vec![row])),
        }
    }
    out
}

/// The end-of-sweep table: per grid cell, runs, failures and the distribution of the errors.
pub fn table(spec: &SweepSpec, rows: &BTreeMap<usize, SweepRow>) -> String {
    let mut s = String::new();
    for (label, group) in groups(spec, rows) {
        let failed = group
            .iter()
            .filter(|r| r.columns.iter().any(|(k, v)| k == "error" && !v.is_null()))
            .count();
        s += &format!(
            "{label}: {} runs, {failed} stopped early or failed to set up\n",
            group.len()
        );
        s += &format!(
            "  {:<34} {:>10} {:>10} {:>10}\n",
            "", "median", "99th pct", "max"
        );
        for (key, name) in TABLE {
            let values: Vec<f64> = group.iter().filter_map(|r| float(r, key)).collect();
            if let Some([median, p99, max]) = quantiles(values) {
                s += &format!("  {name:<34} {median:>10.4} {p99:>10.4} {max:>10.4}\n");
            }
        }
    }
    s
}

fn write_plot(
    spec: &SweepSpec,
    rows: &BTreeMap<usize, SweepRow>,
    path: &Path,
) -> anyhow::Result<()> {
    let groups = groups(spec, rows);
    let panel = |key: &str, name| DistributionPanel {
        name,
        groups: groups
            .iter()
            .map(|(label, g)| {
                (
                    label.clone(),
                    g.iter().filter_map(|r| float(r, key)).collect(),
                )
            })
            .collect(),
    };
    let panels = [
        panel("max_total_error_mm", "max total error (mm)"),
        panel("max_total_error_deg", "max total error (deg)"),
    ];
    scanservo::sim::write_distribution_plot(
        &panels,
        &format!("sweep of {} runs", rows.len()),
        path,
    )?;
    Ok(())
}

/// Runs (or resumes) the sweep; returns its rows by index.
pub fn run(
    options: &Options,
    interrupted: &AtomicBool,
) -> anyhow::Result<BTreeMap<usize, SweepRow>> {
    let spec =
        SweepSpec::load(&options.spec).with_context(|| format!("in {}", options.spec.display()))?;
    let out = &options.out;
    let rows_dir = out.join("rows");
    std::fs::create_dir_all(&rows_dir)
        .with_context(|| format!("creating {}", rows_dir.display()))?;
    claim_directory(&spec, out)?;
    let mut rows = read_rows(&rows_dir, spec.len())?;
    let todo: Vec<usize> = (0..spec.len()).filter(|i| !rows.contains_key(i)).collect();
    let jobs = options.jobs.max(1);
    if !options.quiet {
        eprintln!(
            "scanservo sweep: {} runs{}, {jobs} at a time; rows in {}",
            spec.len(),
            if rows.is_empty() {
                String::new()
            } else {
                format!(" ({} done before, resuming)", rows.len())
            },
            rows_dir.display()
        );
    }
    let results = out.join("results.parquet");
    let workpieces = Workpieces::new();
    let next = AtomicUsize::new(0);
    let started = Instant::now();
    let mut last_write = Instant::now();
    let (tx, rx) = mpsc::channel::<anyhow::Result<SweepRow>>();
    let finished = std::thread::scope(|scope| -> anyhow::Result<usize> {
        for _ in 0..jobs.min(todo.len()) {
            let tx = tx.clone();
            let (spec, workpieces, next, todo) = (&spec, &workpieces, &next, &todo);
            scope.spawn(move || work(spec, todo, next, workpieces, interrupted, &tx));
        }
        drop(tx);
        let mut done = 0;
        for row in rx {
            let row = row?;
            let path = rows_dir.join(format!("{:06}.json", row.index));
            write_atomically(&path, &serde_json::to_vec(&row)?)?;
            rows.insert(row.index, row);
            done += 1;
            if last_write.elapsed() > Duration::from_secs(2) {
                write_atomically(&results, &parquet_bytes(&rows)?)?;
                last_write = Instant::now();
            }
            if !options.quiet {
                progress(rows.len(), spec.len(), done, todo.len(), started.elapsed());
            }
        }
        Ok(done)
    })?;
    if !options.quiet && finished > 0 {
        crate::console::finish_progress();
    }
    write_atomically(&results, &parquet_bytes(&rows)?)?;
    if rows.len() < spec.len() {
        bail!(
            "interrupted: {} of {} runs done; the same command resumes the sweep",
            rows.len(),
            spec.len()
        );
    }
    finish(&spec, &rows, options, finished, started)?;
    Ok(rows)
}

/// A worker of the sweep: the runs of `todo` in turn (the next one's position in `next`),
/// each row sent on `tx`, until none is left or the sweep is interrupted.
fn work(
    spec: &SweepSpec,
    todo: &[usize],
    next: &AtomicUsize,
    workpieces: &Workpieces,
    interrupted: &AtomicBool,
    tx: &mpsc::Sender<anyhow::Result<SweepRow>>,
) {
    while let Some(&index) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
        if interrupted.load(Ordering::Relaxed) {
            break;
        }
        let row = sweep_run(spec, index, workpieces, || {
            !interrupted.load(Ordering::Relaxed)
        });
        if matches!(row, Err(SimError::Interrupted(_))) {
            break;
        }
        if tx.send(row.map_err(anyhow::Error::from)).is_err() {
            break;
        }
    }
}

/// Claims `out` for the sweep `spec`: the spec a sweep directory belongs to, written
/// self-contained; a resume must bring the same.
fn claim_directory(spec: &SweepSpec, out: &std::path::Path) -> anyhow::Result<()> {
    let text = spec.to_toml();
    let spec_path = out.join("spec.toml");
    match std::fs::read_to_string(&spec_path) {
        Ok(old) if old != text => bail!(
            "{} holds a sweep of another spec ({}); use another --out or remove it",
            out.display(),
            spec_path.display()
        ),
        Ok(_) => {}
        Err(_) => write_atomically(&spec_path, text.as_bytes())?,
    }
    Ok(())
}

/// The end of a complete sweep: its distribution plot, and unless quiet its table and
/// rate (`finished` runs in this session since `started`).
fn finish(
    spec: &SweepSpec,
    rows: &BTreeMap<usize, SweepRow>,
    options: &Options,
    finished: usize,
    started: Instant,
) -> anyhow::Result<()> {
    let (out, jobs) = (&options.out, options.jobs.max(1));
    let results = out.join("results.parquet");
    let plot = out.join("distribution.png");
    write_plot(spec, rows, &plot)?;
    if !options.quiet {
        print!("{}", table(spec, rows));
        let wall = started.elapsed().as_secs_f64();
        if finished > 0 {
            eprintln!(
                "{finished} runs in {wall:.1} s with {jobs} workers ({:.1} runs per minute); written {}, {}",
                finished as f64 / wall * 60.0,
                results.display(),
                plot.display()
            );
        }
    }
    Ok(())
}

/// The progress line: runs done, the time left at this session's rate.
fn progress(rows: usize, runs: usize, done: usize, todo: usize, elapsed: Duration) {
    let left = elapsed.as_secs_f64() / done as f64 * (todo - done) as f64;
    crate::console::progress_bar(
        rows as f64 / runs as f64,
        &format!(
            "{rows}/{runs} runs  {:.0} s elapsed, {} left",
            elapsed.as_secs_f64(),
            crate::console::duration_text(left)
        ),
    );
}
