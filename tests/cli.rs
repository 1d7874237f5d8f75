//! The command line's errors as a user reads them: the culprit named, each cause on its
//! own line, exit code 1, and no backtrace even with `RUST_BACKTRACE` set.

use std::process::Command;

const CLI: &str = env!("CARGO_BIN_EXE_scanservo");

fn failing(args: &[&str]) -> String {
    let done = Command::new(CLI)
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_eq!(done.status.code(), Some(1), "{args:?}");
    let stderr = String::from_utf8_lossy(&done.stderr).into_owned();
    assert!(stderr.starts_with("Error: "), "{stderr}");
    assert!(!stderr.to_lowercase().contains("backtrace"), "{stderr}");
    stderr
}

#[test]
fn errors_name_the_culprit_without_a_backtrace() {
    let dir = std::env::temp_dir().join(format!("scanservo-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("out");
    let run = |args: &[&str]| {
        let mut all = vec![
            "run",
            "--quiet",
            "--no-mcap",
            "--out",
            out.to_str().unwrap(),
        ];
        all.extend_from_slice(args);
        failing(&all)
    };
    let unknown = run(&["--preset", "nosuch"]);
    assert!(unknown.contains("unknown preset `nosuch`"), "{unknown}");
    let missing = dir.join("missing.toml");
    let text = run(&["--config", missing.to_str().unwrap()]);
    assert!(text.contains("missing.toml"), "{text}");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[faults.elastic]\ndamping = \"high\"\n").unwrap();
    let text = run(&["--config", bad.to_str().unwrap()]);
    assert!(
        text.contains("bad.toml")
            && text.contains("\n  caused by: ")
            && text.contains("faults.elastic.damping"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
