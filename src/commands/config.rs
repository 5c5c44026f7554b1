//! `tessera config default|check|show`: the one configuration file, `tessera.toml`
//! (docs/config.md). The layering and every check are `tessera_config`'s; this prints.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use tessera_config::{DEFAULT_TOML, Layers, Origin};

use crate::args::load_config;

/// Print the defaults of tessera.toml, check a file, or show the configuration in effect.
///
/// Every command that has settings reads them in this order, each layer over the last: the
/// defaults embedded in the binary, the file of `tessera --config FILE <command>` (else of
/// TESSERA_CONFIG), the environment (TESSERA_<SECTION>__<KEY>, e.g.
/// TESSERA_TRANSPORT__PUBLISH_TIMEOUT_MS=5000), and the command's own flags.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    #[command(subcommand)]
    command: ConfigCommand,
}

#[derive(Debug, Subcommand)]
enum ConfigCommand {
    /// Print the embedded defaults as a commented tessera.toml (every key, with its meaning).
    Default,
    /// Check a config file on its own (the environment is not consulted): every problem is
    /// listed with its line and key path, and the exit code is 1 if there is any.
    Check {
        /// The file (TOML).
        file: PathBuf,
    },
    /// Print the configuration in effect (defaults < --config/TESSERA_CONFIG < environment),
    /// each key followed by where its value came from.
    Show,
}

/// Runs `tessera config ...`; `config_flag` is the global `--config`.
pub fn run(args: ConfigArgs, config_flag: Option<&Path>) -> Result<()> {
    let mut stdout = std::io::stdout();
    match args.command {
        ConfigCommand::Default => stdout.write_all(DEFAULT_TOML.as_bytes()).context("writing to stdout")?,
        ConfigCommand::Check { file } => {
            let text = tessera_config::read_file(&file).map_err(|e| anyhow::anyhow!("{e}"))?;
            let name = file.display().to_string();
            let resolved =
                tessera_config::load(&Layers { file: Some((name.clone(), text)), env: Vec::new() })?;
            let set: Vec<&str> = resolved
                .origins
                .iter()
                .filter(|(_, o)| **o != Origin::Default)
                .map(|(k, _)| k.as_str())
                .collect();
            let keys = if set.is_empty() { "none (all defaults)".to_owned() } else { set.join(", ") };
            writeln!(stdout, "{name}: valid; keys set: {keys}").context("writing to stdout")?;
        }
        ConfigCommand::Show => {
            let settings = load_config(config_flag)?;
            stdout.write_all(settings.resolved.render().as_bytes()).context("writing to stdout")?;
        }
    }
    Ok(())
}
