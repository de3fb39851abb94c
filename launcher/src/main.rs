//! `lcx`: the launcher binary.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(version, about = "LCX launcher: run a whole exploration on this machine")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start server, sim and agents; stop at --observations; print a summary.
    Up(lcx::up::UpArgs),
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Up(args) => {
            lcx::up::up(args).await?;
        }
    }
    Ok(())
}
