//! `uavirs physics [--input FILE]`: one JSON snapshot in (file or stdin), every model quantity
//! out (docs/model.md §10). Bad input: a message on stderr, nothing on stdout, exit status 2.

use std::io::Read;
use std::path::PathBuf;

use uavirs_env::ScenarioConfig;
use uavirs_env::physics_io::evaluate_json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// JSON snapshot to read (default: standard input).
    #[arg(long, value_name = "FILE")]
    pub input: Option<PathBuf>,
}

/// Refuse the input: clear message, nothing on stdout, exit status 2 (docs/model.md §10).
fn refuse(msg: &str) -> ! {
    eprintln!("uavirs physics: {msg}");
    std::process::exit(2);
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let text = match &args.input {
        Some(path) => std::fs::read_to_string(path)
            .unwrap_or_else(|e| refuse(&format!("cannot read {}: {e}", path.display()))),
        None => {
            let mut s = String::new();
            if let Err(e) = std::io::stdin().read_to_string(&mut s) {
                refuse(&format!("cannot read standard input: {e}"));
            }
            s
        }
    };
    let out =
        evaluate_json(&text, &ScenarioConfig::default()).unwrap_or_else(|e| refuse(&e.to_string()));
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
