//! `uavirs simulate`: one episode of the scenario with a uniform-random policy, printing the
//! per-slot metrics as a table (or JSON lines) and the episode summary.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use uavirs_env::mdp::UniformActions;
use uavirs_env::{EpisodeMetrics, ScenarioConfig, SlotMetrics, StepOut, VecEnv};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario TOML: a run config with a `[scenario]` table (as `uavirs config` prints) or a
    /// bare scenario. Default: the built-in scenario of docs/model.md §1–7.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Seed of the environment and of the random policy.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of UAVs N_M (overrides the config).
    #[arg(long)]
    pub uavs: Option<usize>,
    /// Print JSON lines (one per slot, then the summary) instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Load a scenario from a run-config TOML (`[scenario]` table) or a bare scenario TOML.
pub fn load_scenario(path: Option<&Path>) -> anyhow::Result<ScenarioConfig> {
    let Some(path) = path else {
        return Ok(ScenarioConfig::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    match uavirs_rl::config::RunConfig::from_toml_str(&text) {
        Ok(run) => Ok(run.scenario),
        Err(run_err) => ScenarioConfig::from_toml_str(&text).with_context(|| {
            format!(
                "{} is neither a run config ({run_err}) nor a scenario",
                path.display()
            )
        }),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match simulate(&args) {
        // `uavirs simulate | head` is fine: stop quietly when the reader goes away.
        Err(e)
            if e.downcast_ref::<std::io::Error>().map(std::io::Error::kind)
                == Some(std::io::ErrorKind::BrokenPipe) =>
        {
            Ok(())
        }
        other => other,
    }
}

fn simulate(args: &Args) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    let mut cfg = load_scenario(args.config.as_deref())?;
    if let Some(n) = args.uavs {
        cfg.uav.count = n;
    }
    cfg.validate()?;
    let mut env = VecEnv::new(&cfg, args.seed, 1)?;
    let mut out = StepOut::new(&env);
    let mut policy = UniformActions::new(args.seed);
    let mut actions = vec![0.0f32; env.agents() * env.action_dim()];
    if !args.json {
        print_header(&mut w, &cfg, args.seed)?;
    }
    for slot in 1..=cfg.slots_per_episode() {
        policy.fill(&mut actions);
        env.step(&actions, &mut out)?;
        let m = out.slot[0];
        if args.json {
            writeln!(w, "{}", serde_json::json!({ "slot": slot, "metrics": m }))?;
        } else {
            print_row(&mut w, slot, &m)?;
        }
        if let Some(ep) = out.finished[0] {
            if args.json {
                writeln!(w, "{}", serde_json::json!({ "episode": ep }))?;
            } else {
                print_summary(&mut w, &ep)?;
            }
        }
    }
    Ok(())
}

fn print_header(w: &mut impl Write, cfg: &ScenarioConfig, seed: u64) -> std::io::Result<()> {
    writeln!(
        w,
        "uavirs simulate: {} UAVs, {} eavesdropper(s), IRS {}x{} ({:?} policy), T = {} slots, random policy, seed {seed}",
        cfg.num_uavs(),
        cfg.num_eavesdroppers(),
        cfg.irs.rows,
        cfg.irs.cols,
        cfg.irs.policy,
        cfg.slots_per_episode()
    )?;
    writeln!(
        w,
        "{:>4}  {:>9}  {:>9}  {:>9}  {:>8}  {:>9}  {:>5}  {:>5}  {:>8}",
        "slot",
        "R_U Mb/s",
        "R_E Mb/s",
        "Rsec Mb/s",
        "R_SL dB",
        "energy J",
        "bound",
        "coll",
        "reward"
    )
}

fn print_row(w: &mut impl Write, slot: usize, m: &SlotMetrics) -> std::io::Result<()> {
    writeln!(
        w,
        "{:>4}  {:>9.3}  {:>9.3}  {:>9.3}  {:>8.3}  {:>9.1}  {:>5}  {:>5}  {:>8.3}",
        slot,
        m.rate_user / 1e6,
        m.rate_eavesdropper_max / 1e6,
        m.secrecy_rate / 1e6,
        m.max_sll_db,
        m.energy_j,
        m.boundary_violations,
        m.collisions,
        m.mean_reward
    )
}

fn print_summary(w: &mut impl Write, ep: &EpisodeMetrics) -> std::io::Result<()> {
    writeln!(w)?;
    writeln!(w, "episode summary ({} slots)", ep.slots)?;
    writeln!(
        w,
        "  mean secrecy rate   {:>10.3} Mbit/s",
        ep.secrecy_rate / 1e6
    )?;
    writeln!(
        w,
        "  mean max SLL        {:>10.4} ({:.3} dB)",
        ep.max_sll, ep.max_sll_db
    )?;
    writeln!(
        w,
        "  total energy        {:>10.1} J (all UAVs)",
        ep.energy_j
    )?;
    writeln!(
        w,
        "  violations          {:>10} (boundary + collision flags)",
        ep.violations
    )?;
    writeln!(
        w,
        "  mean reward         {:>10.4} per agent per slot (total {:.2})",
        ep.mean_reward, ep.total_reward
    )
}
