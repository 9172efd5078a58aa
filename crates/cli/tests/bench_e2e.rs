//! `uavirs bench e2e` at a tiny size: the JSON it prints has every field, for every point.

use std::process::Command;

const TINY: &str = "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 10\n\
[train]\nalgo = \"hmca\"\nhidden = 16\nbatch = 16\nattention_dim = 8\n\
learning_starts = 16\nreplay_capacity = 1000\npublish_every = 5\n";

#[test]
fn e2e_sweep_reports_rates_per_worker_count() {
    let dir = std::env::temp_dir().join(format!("uavirs-cli-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_uavirs"))
        .args(["bench", "e2e", "--workers", "1,2", "--envs", "2"])
        .args(["--seconds", "1", "--warmup", "0.2", "--json"])
        .arg("--config")
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run uavirs");
    assert!(
        out.status.success(),
        "bench e2e failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["bench"], "e2e");
    assert_eq!(v["algo"], "hmca");
    assert_eq!(v["uavs"], 2);
    let points = v["points"].as_array().expect("points");
    assert_eq!(points.len(), 2);
    for (p, workers) in points.iter().zip([1, 2]) {
        assert_eq!(p["workers"], workers);
        assert_eq!(p["envs_per_worker"], 2);
        for key in [
            "seconds",
            "env_steps_per_s",
            "transitions_ingested_per_s",
            "updates_per_s",
            "updates_per_transition",
            "learner_idle_fraction",
            "ingest_queue_full_per_s",
        ] {
            let x = p[key].as_f64().unwrap_or(f64::NAN);
            assert!(x.is_finite() && x >= 0.0, "{key} = {:?}", p[key]);
        }
        assert!(p["env_steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(p["updates_per_s"].as_f64().unwrap() > 0.0);
        assert!(["workers", "learner"].contains(&p["limit"].as_str().unwrap()));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
