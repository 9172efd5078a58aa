//! `uavirs config`: print the default run configuration (scenario + training) as TOML, so a
//! user can save it, edit it and pass it back with `--config`.

#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    print!(
        "{}",
        uavirs_rl::config::RunConfig::default().to_toml_string()
    );
    Ok(())
}
