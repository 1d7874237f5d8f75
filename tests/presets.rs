//! Every preset gives the summary it gave when the fixtures were written
//! (tests/fixtures/presets/*.json, from `scanservo run --preset NAME [--config C]`): all
//! numbers but the wall times and measured latencies equal (the thesis's to 1e-9 relative,
//! from the CLI's release build; the others to the bit, their modelled compute times
//! included). The calibrating presets run as they are, one profile at a time with modelled
//! compute times (the same on every machine), and with a registrar that keeps up (a fixed
//! latency), on seeds, arms and settings besides the defaults, in line and pipelined. A
//! change that moves a preset's results must say why and write new fixtures:
//! `SCANSERVO_WRITE_FIXTURES=1 cargo test --test presets` writes the calibrating presets'
//! files from the code as it is.

use scanservo::sim::{Scenario, Scene, simulate};
use serde_json::Value;

/// Fields that measure the machine, not the run.
const TIMING: [&str; 4] = [
    "wall_time_s",
    "realtime_factor",
    "icp_median_latency_us",
    "compute",
];

fn check(preset: &str) -> Value {
    check_scenario(preset, Scenario::preset(preset).unwrap())
}

/// `preset` with `keys` on top (paths relative to the repository's root), against the
/// fixture `name`.
fn check_keys(name: &str, preset: &str, keys: &str) -> Value {
    let root = env!("CARGO_MANIFEST_DIR");
    let keys = keys.replace("examples/", &format!("{root}/examples/"));
    check_scenario(name, Scenario::from_toml(&keys, preset).unwrap())
}

/// The run of `scenario` against its fixture `name`; its summary.
fn check_scenario(name: &str, scenario: Scenario) -> Value {
    let path = format!(
        "{}/tests/fixtures/presets/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let scene = Scene::new(&scenario).unwrap();
    let run = simulate(&scene, |_| true);
    assert!(run.error.is_none(), "{name}: {:?}", run.error);
    let now = serde_json::to_value(&run.summary).unwrap();
    if std::env::var_os("SCANSERVO_WRITE_FIXTURES").is_some() && !THESIS.contains(&name) {
        let text = serde_json::to_string_pretty(&now).unwrap();
        std::fs::write(&path, text + "\n").unwrap();
        return now;
    }
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let preset = name;
    // The thesis's fixtures came from the CLI's release build, the others from the tests'
    // own: equal to the bit.
    let tolerance = if THESIS.contains(&name) { 1e-9 } else { 0.0 };
    let (fixture, fields) = (fixture.as_object().unwrap(), now.as_object().unwrap());
    assert_eq!(
        fixture.keys().collect::<Vec<_>>(),
        fields.keys().collect::<Vec<_>>(),
        "{preset}: the summary's fields changed"
    );
    for (key, want) in fixture {
        // Modelled compute times are the run's own, measured ones the machine's.
        let modelled = key == "compute" && want["time"] == "modelled";
        if TIMING.contains(&key.as_str()) && !modelled {
            continue;
        }
        assert_close(want, &fields[key], &format!("{preset}: {key}"), tolerance);
    }
    now
}

/// Numbers equal to 1e-9 relative (the last bits may differ between build profiles),
/// everything else exactly, into arrays and objects.
fn assert_close(want: &Value, got: &Value, path: &str, tolerance: f64) {
    match (want, got) {
        (Value::Number(w), Value::Number(g)) => {
            let (w, g) = (w.as_f64().unwrap(), g.as_f64().unwrap());
            assert!(
                w == g || (w - g).abs() <= tolerance * w.abs().max(g.abs()),
                "{path} was {w}, is {g}"
            );
        }
        (Value::Array(w), Value::Array(g)) => {
            assert_eq!(w.len(), g.len(), "{path}: length");
            for (i, (w, g)) in w.iter().zip(g).enumerate() {
                assert_close(w, g, &format!("{path}[{i}]"), tolerance);
            }
        }
        (Value::Object(w), Value::Object(g)) => {
            assert_eq!(
                w.keys().collect::<Vec<_>>(),
                g.keys().collect::<Vec<_>>(),
                "{path}: keys"
            );
            for (k, w) in w {
                assert_close(w, &g[k], &format!("{path}.{k}"), tolerance);
            }
        }
        _ => assert_eq!(want, got, "{path}"),
    }
}

/// The thesis's presets, whose fixtures are never rewritten by the tests.
const THESIS: [&str; 6] = [
    "estimation",
    "no-estimation",
    "pd",
    "ideal",
    "noise-only",
    "model-error-only",
];

/// A registrar that keeps up with the scanner, however long a registration takes: every
/// profile registered, each result due after the fixed latency alone (what the calibrating
/// presets ran before they took one profile at a time).
const KEEPING_UP: &str = "[loop]\nicp_latency_measured = false\nicp_one_at_a_time = false\n\
                          icp_compute = \"measured\"\n";

macro_rules! presets {
    ($($name:ident => $preset:literal),* $(,)?) => {
        $(#[test]
        fn $name() {
            check($preset);
        })*
    };
}

presets! {
    estimation => "estimation",
    no_estimation => "no-estimation",
    pd => "pd",
    ideal => "ideal",
    noise_only => "noise-only",
    model_error_only => "model-error-only",
}

#[test]
fn precision() {
    check("precision");
}

/// The same run with the registrar in the loop's thread: the same summary (the fixture
/// is the pipelined run's).
#[test]
fn precision_in_line() {
    check_keys("precision", "precision", "[loop]\npipelined = false\n");
}

#[test]
fn precision_seed_3_other_model_errors() {
    check_keys(
        "precision-seed3",
        "precision",
        "seed = 3\n[robot]\nmodel_error_d_y = [0.001, -0.002, 0.0015, 0.002, -0.001, 0.0005, \
         -0.0015]\nmodel_error_q_deg = [0.5, -1.0, 0.8, 1.0, -0.7, 0.3, 1.0]\n",
    );
}

#[test]
fn precision_ur10() {
    let keys = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/ur10.toml"));
    check_keys("precision-ur10", "precision", &keys.unwrap());
}

#[test]
fn precision_elastic() {
    let keys = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/elastic.toml"
    ));
    check_keys("precision-elastic", "precision", &keys.unwrap());
}

#[test]
fn precision_keeping_up() {
    check_keys("precision-keeping-up", "precision", KEEPING_UP);
}

#[test]
fn realistic() {
    let summary = check("realistic");
    // What the fixture pins, as the issue asks it (#42): the first lock within 0.2 s and
    // held (a registrar taking one profile at a time lost it, on 5 of seeds 1-7, to the
    // thesis's rotation gate), the slip detected within 50 ms, and hardly a profile left
    // unregistered (once over a hundred around the slip: its registrations overran).
    let faults = &summary["faults"];
    let events = faults["events"].as_array().unwrap();
    let kinds: Vec<&str> = events.iter().map(|e| e["kind"].as_str().unwrap()).collect();
    let first = events.iter().find(|e| e["kind"] == "locked_on").unwrap();
    assert!(first["time_s"].as_f64().unwrap() <= 0.2, "{first}");
    assert!(!kinds.contains(&"lock_lost"), "{kinds:?}");
    let delay = faults["slips"][0]["detection_delay_s"].as_f64().unwrap();
    assert!(delay <= 0.05, "slip detected after {delay} s");
    let unregistered = summary["compute"]["not_registered"].as_u64().unwrap();
    assert!(unregistered <= 10, "{unregistered} profiles not registered");
}

/// The same run with the registrar in the loop's thread.
#[test]
fn realistic_in_line() {
    check_keys("realistic", "realistic", "[loop]\npipelined = false\n");
}

#[test]
fn realistic_seed_2() {
    check_keys("realistic-seed2", "realistic", "seed = 2\n");
}

#[test]
fn realistic_keeping_up() {
    check_keys("realistic-keeping-up", "realistic", KEEPING_UP);
}

#[test]
fn realistic_keeping_up_seed_2_in_line() {
    check_keys(
        "realistic-keeping-up-seed2",
        "realistic",
        &format!("seed = 2\n{KEEPING_UP}pipelined = false\n"),
    );
}
