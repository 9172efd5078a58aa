//! Every experiment at the hidden `tiny` preset writes well-formed CSVs and PNGs (not a check
//! of the results), and `uavirs plot` draws a run directory.
//!
//! `synthetic_*` fakes the training (the plumbing: cache, evaluation, tables, figures);
//! `service_*` trains for real through `learner serve --local-workers 1`.

use std::path::{Path, PathBuf};
use std::process::Command;

const EXPERIMENTS: [&str; 5] = ["convergence", "scaling", "irs", "trajectory", "hyper"];

/// Files each experiment must write.
fn expected(name: &str) -> (Vec<String>, String) {
    let csv = match name {
        "convergence" | "hyper" => ["", "_summary", "_final", "_final_summary"]
            .iter()
            .map(|tail| format!("{name}{tail}.csv"))
            .collect(),
        "irs" => vec![format!("{name}.csv"), format!("{name}_fair.csv")],
        _ => vec![format!("{name}.csv")],
    };
    (csv, format!("{name}.png"))
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("uavirs-exp-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn uavirs(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_uavirs"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("uavirs runs")
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n']),
        "{} is not a PNG",
        path.display()
    );
    assert!(
        bytes.len() > 5_000,
        "{} is only {} bytes",
        path.display(),
        bytes.len()
    );
}

/// A header and at least one row, every row as wide as the header, cells non-empty.
fn assert_csv(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    assert!(
        header.len() >= 2 && header.iter().all(|h| !h.is_empty()),
        "{}",
        path.display()
    );
    let mut rows = 0;
    for line in lines {
        // Our CSVs never need quotes (no commas in cells), so a plain split is exact.
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), header.len(), "{}: {line}", path.display());
        assert!(
            cells.iter().all(|c| !c.is_empty()),
            "{}: {line}",
            path.display()
        );
        rows += 1;
    }
    assert!(rows > 0, "{} has no rows", path.display());
}

fn run_all(out: &Path, extra: &[&str]) {
    for name in EXPERIMENTS {
        let mut args = vec![
            "experiment",
            name,
            "--preset",
            "tiny",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = uavirs(&args);
        assert!(
            o.status.success(),
            "{name} failed:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let (csvs, png) = expected(name);
        for csv in csvs {
            assert_csv(&out.join(csv));
        }
        assert_png(&out.join(png));
        assert!(!o.stdout.is_empty(), "{name} printed no table");
    }
}

#[test]
fn synthetic_every_experiment_writes_csv_and_png() {
    let out = scratch("synthetic");
    run_all(&out, &["--synthetic"]);
    // `plot` on one of the (synthetic) run directories.
    let run = std::fs::read_dir(out.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.is_dir())
        .expect("a run directory");
    let png = out.join("curves.png");
    let o = uavirs(&[
        "plot",
        run.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_png(&png);
    std::fs::remove_dir_all(&out).ok();
}

/// `experiment ablation` at the tiny preset, synthetic training, 2 seeds.
fn tiny_ablation(dir: &str, variants: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "experiment",
        "ablation",
        "--preset",
        "tiny",
        "--synthetic",
        "--seeds",
        "2",
        "--variants",
        variants,
        "--out",
        dir,
    ];
    args.extend_from_slice(extra);
    uavirs(&args)
}

#[test]
fn synthetic_ablation_and_reward_write_their_tables() {
    let out = scratch("ablation");
    let dir = out.to_str().unwrap();
    let o = tiny_ablation(dir, "random,heuristic,hmca,hmca-secrecy5", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_csv(&out.join("ablation.csv"));
    assert_csv(&out.join("ablation_summary.csv"));
    assert_png(&out.join("ablation.png"));
    let summary = std::fs::read_to_string(out.join("ablation_summary.csv")).unwrap();
    assert!(summary.starts_with("variant,reward_mean"), "{summary}");
    for column in [
        "irs_distance_m_mean",
        "altitude_m_mean",
        "spread_m_mean",
        "weight_mean",
    ] {
        assert!(summary.contains(column), "{column}: {summary}");
    }
    assert_eq!(
        summary.lines().count(),
        5,
        "a header and 4 variants:\n{summary}"
    );
    // The same (cached) runs evaluated with the thorough SLL budget: the same flights, whose
    // side lobes the thorough search finds at least as high as the fast one does.
    let max_sll = |summary: &str, variant: &str| -> f64 {
        let line = summary.lines().find(|l| l.starts_with(variant)).unwrap();
        line.split(',').nth(5).unwrap().parse().unwrap()
    };
    let fast = max_sll(&summary, "random,");
    let o = tiny_ablation(dir, "random", &["--eval-sll-budget", "thorough"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let thorough_summary = std::fs::read_to_string(out.join("ablation_summary.csv")).unwrap();
    let thorough = max_sll(&thorough_summary, "random,");
    assert!(
        thorough >= fast - 1e-9,
        "thorough {thorough} dB < fast {fast} dB"
    );
    // The reward experiment flies its scripted policies under the default (5-output) mapping.
    let o = uavirs(&["experiment", "reward", "--preset", "tiny", "--out", dir]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_csv(&out.join("reward.csv"));
    std::fs::remove_dir_all(&out).ok();
}

/// `--precision` reaches every run's config (and so its cache key); a wrong value is refused.
#[test]
fn precision_flag_sets_every_runs_precision() {
    let out = scratch("precision");
    let dir = out.to_str().unwrap();
    let o = tiny_ablation(dir, "hmca", &["--precision", "fp32"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let configs: Vec<String> = std::fs::read_dir(out.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .map(|p| std::fs::read_to_string(p.join("config.toml")).unwrap())
        .collect();
    assert_eq!(configs.len(), 2, "one run per seed");
    assert!(configs.iter().all(|c| c.contains("precision = \"fp32\"")));
    let o = tiny_ablation(dir, "hmca", &["--precision", "fp16"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("fp16"));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn plot_refuses_a_directory_without_metrics() {
    let out = scratch("empty");
    let o = uavirs(&["plot", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("metrics.jsonl"));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn dry_run_prints_the_plan_without_training() {
    let out = scratch("dry");
    let o = uavirs(&[
        "experiment",
        "all",
        "--preset",
        "tiny",
        "--dry-run",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("distinct training runs"), "{text}");
    assert!(text.contains("expected training wall time"), "{text}");
    assert!(!out.join("runs").exists());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn service_every_experiment_writes_csv_and_png() {
    // Real training through `learner serve --local-workers 1` (tiny sizes), then real
    // checkpoint loading for the evaluations.
    let out = scratch("service");
    run_all(&out, &[]);
    let runs: Vec<PathBuf> = std::fs::read_dir(out.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    assert!(!runs.is_empty());
    for run in &runs {
        assert!(run.join("summary.json").is_file(), "{}", run.display());
        assert!(run.join("metrics.jsonl").is_file(), "{}", run.display());
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn single_process_training_gives_the_same_numbers_every_run() {
    let (a, b) = (scratch("single-a"), scratch("single-b"));
    for dir in [&a, &b] {
        let o = uavirs(&[
            "experiment",
            "ablation",
            "--preset",
            "tiny",
            "--trainer",
            "single",
            "--seeds",
            "1",
            "--variants",
            "sal",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let csv = |d: &Path| std::fs::read_to_string(d.join("ablation.csv")).unwrap();
    assert_eq!(csv(&a), csv(&b), "two single-process trainings differ");
    let names: Vec<String> = std::fs::read_dir(a.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !names.is_empty() && names.iter().all(|n| n.ends_with("-single")),
        "{names:?}"
    );
    for dir in [a, b] {
        std::fs::remove_dir_all(dir).ok();
    }
}
