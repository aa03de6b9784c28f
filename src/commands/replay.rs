//! `armada replay`: the replay service as its own process.

use crate::cli::{CommonArgs, ReplayArgs};
use crate::process;
use armada_core::Metrics;
use armada_replay::ReplayService;

pub fn run(common: &CommonArgs, args: &ReplayArgs) -> anyhow::Result<()> {
    let mut cfg = common.load_config()?;
    if let Some(d) = &args.data_dir {
        cfg.replay.data_dir = d.clone();
    }
    process::prepare_run_dir(&cfg, "replay")?;
    let metrics = Metrics::new();
    process::serve_metrics(&cfg, &metrics)?;
    let bus = process::open_bus(&cfg, "replay", "replay", &metrics)?;
    let service = ReplayService::start(&cfg, &bus)?;
    process::wait_for_shutdown()?;
    service.shutdown();
    Ok(())
}
