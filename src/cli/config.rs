//! Loading a configuration (the file, the default, or the built-in copy, with command-line
//! overrides) and the subcommands that only read files: `check-config`, `config` and `record
//! recover`.

use hexd::config::{Config, ValidConfig};
use std::path::Path;
use std::process::ExitCode;

/// The shipped config, compiled in: `serve`, `sim-drive` and `bench` without `--config` use it
/// when `config/xrhex.toml` is not in the working directory (e.g. after `cargo install`).
pub(crate) const BUILTIN_CONFIG: &str = include_str!("../../config/xrhex.toml");
pub(crate) const DEFAULT_CONFIG_PATH: &str = "config/xrhex.toml";

pub(crate) fn load(path: &Path) -> Result<ValidConfig, ExitCode> {
    load_with(Some(path), |_| {})
}

/// Load `path` (or the default: `config/xrhex.toml`, else the built-in copy), apply
/// command-line overrides, and validate the result; every error is printed with its key path
/// (exit code 2).
pub(crate) fn load_with(
    path: Option<&Path>,
    overrides: impl FnOnce(&mut Config),
) -> Result<ValidConfig, ExitCode> {
    let default = Path::new(DEFAULT_CONFIG_PATH);
    let (path, builtin) = match path {
        Some(p) => (p, false),
        None => (default, !default.exists()),
    };
    let shown = if builtin {
        format!("built-in {DEFAULT_CONFIG_PATH}")
    } else {
        path.display().to_string()
    };
    let config_error = |e: hexd::config::ConfigError| {
        eprintln!("{shown}: configuration error");
        for issue in e.issues() {
            eprintln!("  {issue}");
        }
        ExitCode::from(2)
    };
    let mut cfg = if builtin {
        Config::parse_toml(BUILTIN_CONFIG)
    } else {
        Config::read(path)
    }
    .map_err(config_error)?;
    overrides(&mut cfg);
    // Validated once, with the overrides: the file's own problems and theirs alike.
    let cfg = ValidConfig::new(cfg).map_err(config_error)?;
    tracing::info!(config = %shown, "configuration loaded");
    Ok(cfg)
}

/// `hexd record recover IN OUT`.
pub(crate) fn record_recover(input: &Path, output: &Path) -> ExitCode {
    match hexd::record::recover(input, output) {
        Ok(r) => {
            eprintln!(
                "{}: {} messages, {} metadata record(s) copied into {}{}",
                input.display(),
                r.messages,
                r.metadata,
                output.display(),
                match (&r.stopped_at, r.input_complete) {
                    (_, true) => " (the input was complete)".to_string(),
                    (Some(why), false) =>
                        format!(" (the input ends in an unfinished record: {why})"),
                    (None, false) => " (the input had no summary)".to_string(),
                }
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("record recover: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `hexd config --print-default | --print-table`.
pub(crate) fn print_config(print_default: bool, print_table: bool) -> ExitCode {
    if print_default {
        print!("{}", hexd::config::default_toml());
    }
    if print_table {
        print!("{}", hexd::config::key_table_markdown());
    }
    ExitCode::SUCCESS
}

/// `hexd check-config FILE`: the resolved config, or every error (exit 2).
pub(crate) fn check_config(file: &Path) -> ExitCode {
    match load(file) {
        Ok(cfg) => {
            // The CAN budget of every bus, as `serve` checks it at start.
            match hexd::drive::budget::check_budget(&cfg) {
                Ok(budgets) => {
                    let buses = cfg.buses();
                    for (b, spec) in budgets.iter().zip(&buses) {
                        eprintln!(
                            "CAN bus {} ({}, legs {:?}): worst-case load {:.1} % of {} bit/s{}",
                            b.bus,
                            spec.interface,
                            spec.legs,
                            b.load * 100.0,
                            b.bitrate,
                            if b.load > hexd::drive::budget::LOAD_WARN {
                                format!(
                                    " (warning: above {:.0} %)",
                                    hexd::drive::budget::LOAD_WARN * 100.0
                                )
                            } else {
                                String::new()
                            }
                        );
                    }
                    // What `serve` checks beyond the config itself.
                    if let Err(why) = hexd::record::check_dir(&cfg.record.dir) {
                        eprintln!("{}: configuration error", file.display());
                        eprintln!("  record.dir: {why}");
                        return ExitCode::from(2);
                    }
                    print!("{}", cfg.to_toml());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("{}: configuration error", file.display());
                    eprintln!("  can: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Err(code) => code,
    }
}
