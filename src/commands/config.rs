//! `armada config`: the documented default configuration, or the effective one.

use crate::cli::{CommonArgs, ConfigArgs};
use armada_core::config::DEFAULT_CONFIG_TOML;

pub fn run(common: &CommonArgs, args: &ConfigArgs) -> anyhow::Result<()> {
    if args.effective {
        print!("{}", common.load_config()?.to_toml());
    } else {
        // Still validate what was given, so `armada config --config f.toml` checks a file.
        common.load_config()?;
        print!("{DEFAULT_CONFIG_TOML}");
    }
    Ok(())
}
