//! What every long-running command does first: logging, the run folder, metrics, the
//! bus, and waiting for Ctrl-C / SIGTERM.

use anyhow::Context;
use armada_bus::Bus;
use armada_core::{Config, Metrics};
use std::net::SocketAddr;

/// Armada's own crates log at `info`; dependencies (zenoh above all) only their
/// errors, so a single-process run prints nothing a user cannot act on.
/// `RUST_LOG` replaces this filter (e.g. `RUST_LOG=info,zenoh=debug`).
pub const DEFAULT_LOG_FILTER: &str =
    "error,armada=info,armada_core=info,armada_actor=info,armada_learner=info,armada_replay=info";

/// Logging to stderr; `RUST_LOG` overrides [`DEFAULT_LOG_FILTER`].
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG_FILTER));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Applies `run.flush_denormals`, `run.keep_freed_memory`, `run.op_threads` and
/// `run.compute_threads` to the process; threads spawned later inherit them.
///
/// Candle reads `RAYON_NUM_THREADS` and `CANDLE_NUM_THREADS` from the environment, so
/// this sets them; it must run before any other thread starts and before the first
/// tensor operation. A `RAYON_NUM_THREADS` already in the environment wins. A config
/// that does not load is left to the command, which reports it.
pub fn configure_compute(common: &crate::cli::CommonArgs) {
    let Ok(cfg) = common.load_config() else {
        return;
    };
    if cfg.run.flush_denormals {
        armada_core::denormals::flush_to_zero();
    }
    if cfg.run.keep_freed_memory {
        keep_freed_memory();
    }
    armada_nets::op_threads::set_op_threads(match cfg.run.op_threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    });
    let n = cfg.run.compute_threads;
    if n == 0 || std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    // SAFETY: called from `main` before any thread is spawned, so nothing reads or
    // writes the environment concurrently.
    unsafe {
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        std::env::set_var("CANDLE_NUM_THREADS", n.to_string());
    }
}

/// Lets glibc's allocator keep freed memory instead of returning it to the system
/// after every large free: candle allocates and frees each tensor's buffer, and with
/// glibc's defaults the learner's pick-place update spent a fifth of its time
/// faulting fresh zeroed pages in (20 → 16.5 ms per update in a hybrid run). Costs
/// up to a few hundred MiB of retained memory per thread arena.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; called before other threads
    // exist.
    unsafe {
        // Buffers up to 32 MiB come from the heap, not a fresh mmap each time.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        // Return memory to the system only when 256 MiB sit free at the top.
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
        // Grow the heap 64 MiB at a time.
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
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
        // `ARMADA_SMOKE_SECONDS` (crate::smoke): stop as on Ctrl-C when the bound passes.
        let bound = async {
            match crate::smoke::remaining() {
                Some(left) => tokio::time::sleep(left).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            r = tokio::signal::ctrl_c() => r,
            _ = term.recv() => Ok(()),
            _ = bound => {
                tracing::info!("{}: time bound reached, stopping", crate::smoke::VAR);
                Ok(())
            }
        }
    })
    .context("waiting for a shutdown signal")?;
    tracing::info!("shutting down");
    Ok(())
}
