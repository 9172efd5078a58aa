//! End-to-end checks of `uavirs physics`, `simulate`, `bench env` and `config` through the
//! built binary.

use std::io::Write;
use std::process::{Command, Output, Stdio};

fn uavirs(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_uavirs"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn uavirs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

const SNAPSHOT: &str = r#"{"uavs": [[10, 20, 80], [30, 60, 85], [70, 40, 90], [50, 50, 78],
    [12, 80, 91], [90, 10, 76], [40, 30, 88], [66, 77, 83]],
    "user": [150, 50, 0], "eavesdroppers": [[135, 35, 0]],
    "moves": [{"from": [0, 0, 80], "to": [10.21, 0, 80]}]}"#;

#[test]
fn physics_answers_with_every_spec_field() {
    let out = uavirs(&["physics"], SNAPSHOT);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "af_peak",
        "directivity_integral",
        "irs_phases",
        "gain_user",
        "gains_eavesdroppers",
        "rate_user",
        "rates_eavesdroppers",
        "secrecy_rate",
        "max_sll",
        "max_sll_db",
        "mainlobe_halfwidth",
        "power",
        "energy",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["af_peak"], 8.0);
    assert_eq!(v["irs_phases"].as_array().unwrap().len(), 60);
    let sll = v["max_sll"].as_f64().unwrap();
    assert!(sll > 0.5 && sll <= 1.0);
}

#[test]
fn physics_reads_a_file_too() {
    let path = std::env::temp_dir().join(format!("uavirs-physics-{}.json", std::process::id()));
    std::fs::write(
        &path,
        r#"{"uavs": [[0, 0, 80], [5, 0, 80]], "user": [150, 50, 0]}"#,
    )
    .unwrap();
    let out = uavirs(&["physics", "--input", path.to_str().unwrap()], "");
    std::fs::remove_file(&path).ok();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["max_sll"], 1.0, "two UAVs are collinear");
}

#[test]
fn physics_refuses_bad_input_with_status_2() {
    for bad in [
        "not json",
        r#"{"uavs": [], "user": [1, 2, 0]}"#,
        r#"{"uavs": [[1, 2]], "user": [1, 2, 0]}"#,
        r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [2]}"#,
        r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "weights": [0]}"#,
        r#"{"uavs": [[1, 2, 80]], "user": [1, 2, 0], "irs_policy": "nope"}"#,
        r#"{"uavs": [[1, 2, 1e999]], "user": [1, 2, 0]}"#,
    ] {
        let out = uavirs(&["physics"], bad);
        assert_eq!(out.status.code(), Some(2), "input {bad}");
        assert!(out.stdout.is_empty(), "stdout not empty for {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.is_empty() && !err.contains("panicked"), "{err}");
    }
}

#[test]
fn simulate_prints_one_json_line_per_slot_and_a_summary() {
    let out = uavirs(&["simulate", "--json", "--seed", "3", "--uavs", "4"], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 101);
    assert!(lines[0]["metrics"]["secrecy_rate"].is_number());
    assert_eq!(lines[100]["episode"]["slots"], 100);
    let again = uavirs(&["simulate", "--json", "--seed", "3", "--uavs", "4"], "");
    assert_eq!(
        text.as_bytes(),
        &again.stdout[..],
        "same seed, same episode"
    );
}

#[test]
fn bench_env_reports_json() {
    let out = uavirs(
        &[
            "bench",
            "env",
            "--steps",
            "20",
            "--envs",
            "2",
            "--threads",
            "2",
            "--json",
        ],
        "",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["steps_per_second"].as_f64().unwrap() > 0.0);
    assert_eq!(v["threads"], 2);
}

#[test]
fn config_prints_the_scenario_table() {
    let out = uavirs(&["config"], "");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("[scenario.uav]"), "{text}");
    assert!(text.contains("count = 8"), "{text}");
}
