//! `promp-rollout` command line (README, Command line): parse, run the command
//! ([`promp_rollout::cli`]), print an error on one line with exit code 2 (3 for a sweep that
//! finished incomplete: `Error::exit_code`).

use clap::Parser;
use promp_rollout::cli::{self, Cli};
use std::process::ExitCode;

fn main() -> ExitCode {
    // SAFETY: the first statement of `main`, before any other thread exists.
    unsafe { promp_rollout::engine::gpu::quiet_display_probe() };
    // SIGINT, SIGTERM or SIGHUP while outputs are written must not leave `name.tmp` files (or
    // a mix of old and new outputs) behind: remove them and exit as a shell reports a SIGINT.
    if let Err(e) = ctrlc::set_handler(|| interrupted()) {
        eprintln!("warning: cannot handle SIGINT/SIGTERM ({e}); an interrupted run may leave *.tmp files");
    }
    let cli = Cli::parse();
    // --threads, else RAYON_NUM_THREADS, clamped to the cores alike.
    let requested = match (cli.threads, promp_rollout::limits::rayon_env_threads()) {
        (Some(n), _) => Some(cli::threads(n)),
        (None, Some(n)) => Some(Ok(promp_rollout::limits::worker_threads(n, "RAYON_NUM_THREADS"))),
        (None, None) => None,
    };
    let result = match requested {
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
    // A signal that came as the command finished: its handler is exiting, not with 0.
    if promp_rollout::files::stop_requested() {
        interrupted();
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // `| head` closed stdout: quietly, as a tool killed by SIGPIPE.
        Err(e @ promp_rollout::Error::File(promp_rollout::files::FileError::ClosedPipe)) => {
            ExitCode::from(e.exit_code())
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Removes the temporary files being written and exits with 130 (the handler of SIGINT,
/// SIGTERM and SIGHUP; its lock makes a second caller wait for the first's exit).
fn interrupted() -> ! {
    promp_rollout::files::remove_temporaries_and_exit(
        130,
        "error: interrupted; the outputs being written were removed (none is left half-written)",
    )
}
