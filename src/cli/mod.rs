//! The command line's subcommands, one module each: `args` (what clap parses), `config`
//! (loading a config; `check-config`, `config`, `record recover`), `serve` (`serve`,
//! `sim-drive`) and `bench`.

pub(crate) mod args;
pub(crate) mod bench;
pub(crate) mod config;
pub(crate) mod serve;

use std::process::ExitCode;

/// A handler's result as the exit code: success, or the error chain on stderr and failure.
pub(crate) fn report(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hexd: {e:#}");
            ExitCode::FAILURE
        }
    }
}
