//! hexd command line: `serve`, `sim-drive`, `bench`, `check-config`, `config`.
//!
//! This file only parses the command line and hands each subcommand to its handler in [`cli`].

mod cli;

use clap::Parser;
use std::process::ExitCode;

use cli::args::{Cli, Cmd, RecordCmd};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Openapi => {
            print!("{}", hexd::http::openapi_yaml());
            ExitCode::SUCCESS
        }
        Cmd::Record {
            action: RecordCmd::Recover { input, output },
        } => cli::config::record_recover(&input, &output),
        Cmd::Config {
            print_default,
            print_table,
        } => cli::config::print_config(print_default, print_table),
        Cmd::CheckConfig { file } => cli::config::check_config(&file),
        Cmd::Serve(args) => cli::serve::serve_command(args),
        Cmd::SimDrive {
            config,
            listen,
            terrain,
        } => cli::serve::sim_drive_command(config, listen, terrain),
        Cmd::Bench(args) => cli::bench::bench_command(args),
    }
}
