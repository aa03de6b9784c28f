//! What every long-running command does first: logging, the run folder, metrics, the
//! bus, and waiting for Ctrl-C / SIGTERM.

use anyhow::Context;
use armada_common::{Bus, Config, Metrics};
use std::net::SocketAddr;

/// Logging to stderr; `RUST_LOG` overrides the default filter.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new(
            "info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn,zenoh_config=warn,zenoh_runtime=warn",
        )
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Creates the run folder and writes the effective configuration of `role` into it.
pub fn prepare_run_dir(cfg: &Config, role: &str) -> anyhow::Result<()> {
    let dir = cfg.run_path();
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the run folder {}", dir.display()))?;
    let path = dir.join(format!("config-{role}.toml"));
    std::fs::write(&path, cfg.to_toml())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Starts `/metrics` if configured; logs and returns the URL.
pub fn serve_metrics(cfg: &Config, metrics: &Metrics) -> anyhow::Result<Option<SocketAddr>> {
    if cfg.metrics.addr.is_empty() {
        return Ok(None);
    }
    let addr = metrics.serve(&cfg.metrics.addr)?;
    tracing::info!("metrics at http://{addr}/metrics");
    Ok(Some(addr))
}

/// Opens the bus of a role, with a clear error.
pub fn open_bus(cfg: &Config, role: &str, id: &str, metrics: &Metrics) -> anyhow::Result<Bus> {
    let bus = Bus::open(cfg, role, id, metrics)
        .with_context(|| format!("cannot join the bus as {role}/{id}"))?;
    tracing::info!(
        run = %cfg.run.id,
        mode = ?cfg.bus.mode,
        listen = ?cfg.bus.listen,
        connect = ?cfg.bus.connect,
        "joined the bus as {role}/{id}"
    );
    Ok(bus)
}

/// Blocks until Ctrl-C or SIGTERM.
pub fn wait_for_shutdown() -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("signal runtime")?;
    rt.block_on(async {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            r = tokio::signal::ctrl_c() => r,
            _ = term.recv() => Ok(()),
        }
    })
    .context("waiting for a shutdown signal")?;
    tracing::info!("shutting down");
    Ok(())
}
