//! `armada status`: who is alive on the run's bus.

use crate::cli::{CommonArgs, StatusArgs};
use crate::process;
use armada_core::Metrics;
use std::time::Duration;

pub fn run(common: &CommonArgs, args: &StatusArgs) -> anyhow::Result<()> {
    let mut cfg = common.load_config()?;
    cfg.metrics.addr.clear();
    // A peer that does not listen sees only the processes it connects to; as a client
    // of a router it sees everything the router knows.
    if common.bus_mode.is_none() && !cfg.bus.connect.is_empty() {
        cfg.bus.mode = armada_core::config::BusMode::Client;
    }
    let metrics = Metrics::new();
    let bus = process::open_bus(
        &cfg,
        "status",
        &format!("status-{}", std::process::id()),
        &metrics,
    )?;
    // Give the session a moment to connect before asking.
    std::thread::sleep(Duration::from_millis(300));
    let alive = bus.alive(Duration::from_secs_f64(args.wait))?;
    println!(
        "run {}: {} process(es) alive",
        cfg.run.id,
        alive.iter().filter(|(r, _)| r != "status").count()
    );
    for (role, id) in alive.iter().filter(|(r, _)| r != "status") {
        println!("  {role:<8} {id}");
    }
    Ok(())
}
