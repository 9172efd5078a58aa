//! `uavirs bench update`: milliseconds per full learner update of all agents (critics, actors,
//! targets) at chosen sizes, on this machine. `--json` prints one object.
//!
//! `--algo mappo` measures one on-policy update instead: GAE over a rollout of `--rollout`
//! rows (default `mappo_rollout` = 2000) and `--epochs` passes of `--minibatch`-row Adam steps
//! (defaults 5 and 500, the config's), i.e. what the learner pays per `mappo_rollout` collected
//! rows; `ms_per_row` divides by the rollout.

use uavirs_lab::bench::update::{UpdateOptions, measure};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, default_value = "hmca")]
    pub algo: String,
    /// Number of UAVs (agents); the state has one eavesdropper as in the default scenario.
    #[arg(long, default_value_t = 8)]
    pub uavs: usize,
    /// Off-policy minibatch (the replay sample of one update).
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// MAPPO: rows per update (default: the config's `mappo_rollout`, 2000).
    #[arg(long)]
    pub rollout: Option<usize>,
    /// MAPPO: rows per Adam step (default: the config's `mappo_minibatch`, 500).
    #[arg(long)]
    pub minibatch: Option<usize>,
    /// MAPPO: passes over the rollout per update (default: the config's `mappo_epochs`, 5).
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long, default_value_t = 256)]
    pub hidden: usize,
    /// Threads for candle's matmuls (sets RAYON_NUM_THREADS; default 1, the fastest here).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Off-policy update engine: `fused` (hand-written forward/backward over flat buffers) or
    /// `candle` (autograd; the reference implementation).
    #[arg(long, default_value = "fused", value_parser = ["fused", "candle"])]
    pub engine: String,
    /// Fused engine GEMMs: `fp32` (the training default), `bf16` (AMX tiles, else
    /// AVX-512-BF16; with neither the engine stays f32, reported in `gemm`) or
    /// `bf16-emulated` (bf16 numerics on f32 GEMMs, any machine).
    #[arg(long, default_value = "fp32", value_parser = ["fp32", "bf16", "bf16-emulated"])]
    pub precision: String,
    /// HMCA's attention keys and values: from the other agents' `actions` (the paper) or
    /// their `embeddings` (the MAAC ablation).
    #[arg(long, default_value = "actions", value_parser = ["actions", "embeddings"])]
    pub attention_input: String,
    /// Timed updates, after 3 warm-up updates (MAPPO: 1). Default 20 (MAPPO: 5, as one
    /// paper-size MAPPO update takes seconds).
    #[arg(long)]
    pub iters: Option<usize>,
    /// Also time each phase of the fused update (target, critic forward/backward/Adam,
    /// actor ..., Polyak) and the sync of its flat buffers into the candle parameter sets.
    #[arg(long)]
    pub phases: bool,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let out = measure(&UpdateOptions {
        algo: args.algo.clone(),
        uavs: args.uavs,
        batch: args.batch,
        rollout: args.rollout,
        minibatch: args.minibatch,
        epochs: args.epochs,
        hidden: args.hidden,
        threads: args.threads,
        engine: args.engine.clone(),
        precision: args.precision.clone(),
        embeddings: args.attention_input == "embeddings",
        iters: args.iters,
        phases: args.phases,
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else if let (Some(rows), Some(ms_row)) = (out.rows_per_update, out.ms_per_row) {
        println!(
            "mappo update, {} agents, rollout {rows}, minibatch {}, {} epochs, hidden {}, {} thread(s): {:.1} ms median ({:.1} min) = {:.3} ms per row; {:.2} GFLOP/update, {:.1} GFLOP/s",
            out.uavs,
            out.batch,
            out.epochs.unwrap_or(0),
            out.hidden,
            out.threads,
            out.ms_per_update,
            out.ms_min,
            ms_row,
            out.gflop_per_update,
            out.gflop_per_s
        );
    } else {
        println!(
            "{} update ({} GEMMs), {} agents, batch {}, hidden {}, {} thread(s): {:.1} ms median ({:.1} min) = {:.1} updates/s; {:.2} GFLOP/update, {:.1} GFLOP/s",
            out.algo,
            out.gemm,
            out.uavs,
            out.batch,
            out.hidden,
            out.threads,
            out.ms_per_update,
            out.ms_min,
            out.updates_per_s,
            out.gflop_per_update,
            out.gflop_per_s
        );
    }
    if !args.json {
        print_phases(&out);
    }
    Ok(())
}

/// The `--phases` table: ms per update of each phase, and its share of their sum.
fn print_phases(out: &uavirs_lab::bench::update::UpdateReport) {
    let Some(p) = &out.phases_ms else { return };
    let rows = [
        ("target (actors, critics, TD)", p.target),
        ("critic forward", p.critic_fwd),
        ("critic backward", p.critic_bwd),
        ("critic Adam", p.critic_adam),
        ("actor forward", p.actor_fwd),
        ("critic forward, fresh actions", p.actor_critic_fwd),
        ("critic backward to actions", p.actor_critic_bwd),
        ("actor backward", p.actor_bwd),
        ("actor Adam", p.actor_adam),
        ("Polyak", p.polyak),
    ];
    let total: f64 = rows.iter().map(|(_, ms)| ms).sum();
    println!("phase                            ms/update  share");
    for (name, ms) in rows {
        println!(
            "{name:<32} {ms:>9.2}  {:>4.1} %",
            100.0 * ms / total.max(1e-12)
        );
    }
    println!("{:<32} {total:>9.2}", "sum");
    if let Some(sync) = out.sync_ms {
        println!("flat buffers → candle parameter sets: {sync:.2} ms (before a checkpoint)");
    }
}
