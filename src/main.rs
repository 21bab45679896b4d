//! `promp-rollout` command line (README, Command line): parse, run the command
//! ([`promp_rollout::cli`]), print an error on one line with exit code 2.

use clap::Parser;
use promp_rollout::cli::{self, Cli};
use std::process::ExitCode;

fn main() -> ExitCode {
    // SAFETY: the first statement of `main`, before any other thread exists.
    unsafe { promp_rollout::engine::gpu::quiet_display_probe() };
    let cli = Cli::parse();
    let result = match cli.threads.map(cli::threads) {
        Some(Ok((n, warning))) => {
            if let Some(w) = warning {
                eprintln!("{w}");
            }
            match rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
                Ok(()) => cli::run(cli),
                Err(e) => Err(cli::commands::usage("--threads", &e.to_string())),
            }
        }
        Some(Err(e)) => Err(e),
        None => cli::run(cli),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
