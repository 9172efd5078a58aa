//! `uavirs train`, `--resume` and `uavirs eval` end to end on a tiny scenario.

use std::path::Path;
use std::process::Command;

const SMALL: &str = "[scenario.uav]\ncount = 2\n[scenario.episode]\nslots = 10\n\
[train]\nalgo = \"hmca\"\nepisodes = 3\nhidden = 16\nbatch = 16\nattention_dim = 8\n\
learning_starts = 16\nreplay_capacity = 1000\npublish_every = 5\ncheckpoint_every = 2\n";

fn uavirs(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_uavirs"))
        .args(args)
        .output()
        .expect("run uavirs");
    assert!(
        out.status.success(),
        "uavirs {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn counters(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("checkpoint/counters.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn train_resume_and_eval_write_the_run_directory() {
    let root = std::env::temp_dir().join(format!("uavirs-cli-train-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let run = root.join("run");
    let (cfg_s, run_s) = (cfg.to_str().unwrap(), run.to_str().unwrap());
    uavirs(&[
        "train", "--config", cfg_s, "--out", run_s, "--quiet", "--seed", "1",
    ]);
    for f in [
        "config.toml",
        "metrics.jsonl",
        "summary.json",
        "checkpoint/config.toml",
    ] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let lines = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 3);
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r["episode"], i as u64);
        assert_eq!(r["algo"], "hmca");
        for k in [
            "mean_reward",
            "secrecy_rate",
            "max_sll_db",
            "energy_j",
            "updates",
            "wall_s",
        ] {
            assert!(r.get(k).is_some(), "metrics line lacks {k}");
        }
    }
    let c = counters(&run);
    assert_eq!(c["episodes"], 3);
    assert_eq!(c["inserted"], 30);
    let updates = c["updates"].as_u64().unwrap();
    assert!(updates > 0);

    // Resume to 5 episodes: counters continue, metrics are appended with global numbers.
    let resume_to = |episodes: &str| {
        uavirs(&[
            "train",
            "--out",
            run_s,
            "--resume",
            "--episodes",
            episodes,
            "--quiet",
        ])
    };
    resume_to("5");
    let c = counters(&run);
    assert_eq!(c["episodes"], 5);
    assert_eq!(c["inserted"], 50);
    assert!(c["updates"].as_u64().unwrap() > updates);
    let lines = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(lines.lines().last().unwrap()).unwrap();
    assert_eq!(lines.lines().count(), 5);
    assert_eq!(last["episode"], 4);

    // A line logged after the last checkpoint (the process died before the next one) is not
    // the checkpoint's: a resume drops it and logs that episode again, once.
    let orphan = lines
        .lines()
        .last()
        .unwrap()
        .replace("\"episode\":4", "\"episode\":5");
    std::fs::write(run.join("metrics.jsonl"), format!("{lines}{orphan}\n")).unwrap();
    resume_to("7");
    let numbers: Vec<u64> = uavirs_lab::experiments::records::read_metrics(&run)
        .unwrap()
        .iter()
        .map(|r| r.episode)
        .collect();
    assert_eq!(numbers, (0..7).collect::<Vec<_>>());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["episodes"], 7);
    assert_eq!(summary["last_10pct"]["episodes"], 1);

    let json = uavirs(&["eval", "--checkpoint", run_s, "--episodes", "2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    for k in [
        "secrecy_rate",
        "max_sll_db",
        "energy_j",
        "violations",
        "episodes",
    ] {
        assert!(v.get(k).is_some(), "eval --json lacks {k}");
    }
    assert_eq!(v["episodes"], 2);
    // Sampling from the policy flies other actions than its mean, on the same episodes.
    let sampled = uavirs(&[
        "eval",
        "--checkpoint",
        run_s,
        "--episodes",
        "2",
        "--json",
        "--sample",
    ]);
    let s: serde_json::Value = serde_json::from_str(sampled.trim()).unwrap();
    assert_eq!(s["episodes"], 2);
    assert_ne!(s["energy_j"], v["energy_j"], "--sample changed nothing");
    // The critic check flies the policy, then a = 0, and reports both.
    let checked = uavirs(&[
        "eval",
        "--checkpoint",
        run_s,
        "--episodes",
        "1",
        "--json",
        "--critic",
    ]);
    let c: serde_json::Value = serde_json::from_str(checked.trim()).unwrap();
    let checks = c["critic"]
        .as_array()
        .expect("eval --critic lacks 'critic'");
    assert_eq!(checks.len(), 2);
    assert_eq!(checks[0]["flown"], "policy");
    assert_eq!(checks[1]["flown"], "zero");
    // 1 episode × 5 first-half slots × 2 agents.
    assert_eq!(checks[0]["compared"], 10);
    let json = uavirs(&[
        "eval",
        "--algo",
        "random",
        "--config",
        cfg_s,
        "--episodes",
        "2",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    assert_eq!(v["algo"], "random");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn bench_update_prints_ms_and_threads() {
    let json = uavirs(&[
        "bench", "update", "--algo", "masac", "--uavs", "2", "--batch", "8", "--hidden", "8",
        "--iters", "2", "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    assert!(v["ms_per_update"].as_f64().unwrap() > 0.0);
    assert_eq!(v["threads"], 1);
}
