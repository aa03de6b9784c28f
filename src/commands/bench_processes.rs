//! The child processes of the multi-process benches (`bench replay`, `bench bus`,
//! `bench fleet`): a free loopback port, this binary started again as a replay or a
//! sink, killed when dropped, and the wait until a role answers on the bus.

use anyhow::{Context, bail};
use armada_bus::Bus;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// A child `armada` process, killed when dropped.
pub(crate) struct ChildProc(pub(crate) Child);

impl Drop for ChildProc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) fn spawn_self(args: &[String], log: &std::path::Path) -> anyhow::Result<ChildProc> {
    let exe = std::env::current_exe().context("locating the armada binary")?;
    let out = std::fs::File::create(log)?;
    let child = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out)
        .spawn()
        .context("starting a child armada process")?;
    Ok(ChildProc(child))
}

/// A replay process of run `run_id` listening on loopback `port`, its run and data
/// folders and its log (`replay.log`) in `dir`, with `--set` overrides `sets`.
pub(crate) fn spawn_replay(
    dir: &std::path::Path,
    run_id: &str,
    port: u16,
    sets: &[&str],
) -> anyhow::Result<ChildProc> {
    let mut args: Vec<String> = [
        "replay",
        "--run-id",
        run_id,
        "--run-dir",
        &dir.join("runs").display().to_string(),
        "--listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--data-dir",
        &dir.join("replay").display().to_string(),
        "--metrics-addr",
        "",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for s in sets {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    spawn_self(&args, &dir.join("replay.log"))
}

pub(crate) fn wait_alive(bus: &Bus, role: &str, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if bus
            .alive(Duration::from_millis(500))?
            .iter()
            .any(|(r, _)| r == role)
        {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    bail!("no {role} process appeared on the bus within {timeout:?}")
}
