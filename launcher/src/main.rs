//! `lcx`: the launcher binary.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    version,
    about = "LCX launcher: run a whole exploration on this machine"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start server, sim and agents; stop at --observations; print a summary.
    Up(lcx::cli::UpArgs),
    /// Sweep conditions x policies x seeds through real runs; aggregate with CIs and plots.
    Bench(lcx::cli::BenchArgs),
    /// The system under dropped requests, delays, resets and kills until
    /// --observations; then checks that nothing acknowledged was lost.
    Soak(lcx::cli::SoakArgs),
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    lcx_common::logging::init();
    match Cli::parse().command {
        Command::Up(args) => {
            let (settings, out) = args.settings()?;
            lcx::up::up(&settings, &out).await?;
        }
        Command::Soak(args) => {
            let (settings, out) = args.settings()?;
            lcx::soak::soak(&settings, &out).await?;
        }
        Command::Bench(args) => {
            let settings = args.settings()?;
            let out = lcx::bench::bench(&settings).await?;
            println!("results in {}", out.display());
            let summary = out.join(lcx::bench::summary_file(&settings));
            if let Ok(summary) = std::fs::read_to_string(summary) {
                println!("{summary}");
            }
        }
    }
    Ok(())
}
