//! Helpers for the cross-process tests in `tests/tests/`: start real `armada`
//! processes on loopback, kill them (SIGKILL or SIGTERM), wait for conditions, read
//! `/metrics`.
//!
//! The test files themselves are targets of the root `armada` package (see its
//! `[[test]]` entries), so that Cargo builds the `armada` binary first and passes its
//! path as `CARGO_BIN_EXE_armada`.

use armada_core::Config;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The JSON records of a JSONL file (an actor's or learner's log); lines that do not
/// parse (a line being written) are skipped, a missing file is empty.
pub fn records(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// A free TCP port on 127.0.0.1 (bound, then released).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// Polls `cond` every 20 ms until it holds or `timeout` passes.
pub fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    cond()
}

/// Flags of an `armada` process of run `run_id` in `dir` on loopback, with a free
/// metrics port: a `router` listens on `endpoint`, a `client` or `peer` connects to it.
pub fn loopback_args(run_id: &str, dir: &Path, mode: &str, endpoint: String) -> Vec<String> {
    let side = if mode == "router" {
        "--listen"
    } else {
        "--connect"
    };
    [
        "--run-id",
        run_id,
        "--run-dir",
        &dir.display().to_string(),
        "--metrics-addr",
        "127.0.0.1:0",
        "--bus-mode",
        mode,
        side,
        &endpoint,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// A configuration for a test-side peer that connects to `port` on loopback.
pub fn peer_config(run_id: &str, port: u16) -> Config {
    Config::loopback_peer(run_id, port)
}

/// A running `armada` process whose output goes to a log file. Killed when dropped.
pub struct Proc {
    child: Child,
    pub log: PathBuf,
    pub name: String,
}

impl Proc {
    /// Starts `bin args…`, appending stdout and stderr to `log`.
    pub fn spawn(bin: &Path, args: &[String], log: &Path, name: &str) -> Proc {
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .expect("open process log");
        let child = Command::new(bin)
            .args(args)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(out.try_clone().expect("clone log handle"))
            .stderr(out)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()));
        Proc {
            child,
            log: log.to_owned(),
            name: name.into(),
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// SIGKILL: no chance to flush anything.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait up to `timeout` for a clean exit; returns the exit status code.
    pub fn terminate(&mut self, timeout: Duration) -> Option<i32> {
        // SAFETY: kill(2) on our own child's pid with a valid signal number.
        unsafe {
            libc::kill(self.pid(), libc::SIGTERM);
        }
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill9();
        None
    }

    /// Whether the process has exited.
    pub fn exited(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(Some(_)))
    }

    /// The log so far (for assertions and failure messages).
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// `GET path` over plain HTTP/1.1; returns the body (panics with context on failure).
pub fn http_get(addr: &str, path: &str) -> String {
    let mut s =
        std::net::TcpStream::connect(addr).unwrap_or_else(|e| panic!("connect to {addr}: {e}"));
    s.set_read_timeout(Some(Duration::from_secs(10))).ok();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .expect("send request");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("read response");
    match out.split_once("\r\n\r\n") {
        Some((head, body)) if head.starts_with("HTTP/1.1 200") => body.to_string(),
        _ => panic!("bad response from http://{addr}{path}: {out}"),
    }
}

/// Reads the metrics address the process logged (`metrics at http://ADDR/metrics`).
pub fn logged_metrics_addr(p: &Proc, timeout: Duration) -> Option<String> {
    let mut found = None;
    wait_for(timeout, || {
        found = p.log_text().lines().find_map(|l| {
            let i = l.find("metrics at http://")?;
            let rest = &l[i + "metrics at http://".len()..];
            Some(rest.split('/').next()?.to_string())
        });
        found.is_some()
    });
    found
}

/// A TCP relay that forwards every connection from `listen` to `target` and holds each
/// chunk `delay` before writing it on, in both directions (latency where the kernel has
/// no `tc netem`). `cut` closes the relayed connections and stops accepting; `heal`
/// accepts again.
pub struct DelayRelay {
    open: std::sync::Arc<std::sync::atomic::AtomicBool>,
    conns: std::sync::Arc<std::sync::Mutex<Vec<std::net::TcpStream>>>,
    listen: std::net::SocketAddr,
    target: std::net::SocketAddr,
    delay: Duration,
}

impl DelayRelay {
    pub fn start(
        listen: std::net::SocketAddr,
        target: std::net::SocketAddr,
        delay: Duration,
    ) -> DelayRelay {
        let r = DelayRelay {
            open: Default::default(),
            conns: Default::default(),
            listen,
            target,
            delay,
        };
        r.heal();
        r
    }

    /// Accepts connections again (after `cut`).
    pub fn heal(&self) {
        use std::sync::atomic::Ordering;
        self.open.store(true, Ordering::Relaxed);
        let (open, conns) = (self.open.clone(), self.conns.clone());
        let (target, delay) = (self.target, self.delay);
        let listener = std::net::TcpListener::bind(self.listen)
            .unwrap_or_else(|e| panic!("relay bind {}: {e}", self.listen));
        listener
            .set_nonblocking(true)
            .expect("nonblocking listener");
        std::thread::spawn(move || {
            while open.load(Ordering::Relaxed) {
                let Ok((client, _)) = listener.accept() else {
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                };
                let _ = client.set_nonblocking(false);
                let Ok(server) =
                    std::net::TcpStream::connect_timeout(&target, Duration::from_secs(2))
                else {
                    continue;
                };
                let _ = (client.set_nodelay(true), server.set_nodelay(true));
                let (Ok(c2), Ok(s2)) = (client.try_clone(), server.try_clone()) else {
                    continue;
                };
                if let Ok(mut c) = conns.lock() {
                    c.extend([c2.try_clone(), s2.try_clone()].into_iter().flatten());
                }
                for (from, to) in [(client, s2), (server, c2)] {
                    Self::pipe(from, to, delay);
                }
            }
        });
    }

    /// One direction: a reader that stamps each chunk, a writer that sends it on once
    /// `delay` has passed (order kept).
    fn pipe(mut from: std::net::TcpStream, mut to: std::net::TcpStream, delay: Duration) {
        let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            while let Ok(n) = from.read(&mut buf) {
                if n == 0
                    || tx
                        .send((Instant::now() + delay, buf[..n].to_vec()))
                        .is_err()
                {
                    break;
                }
            }
        });
        std::thread::spawn(move || {
            for (due, bytes) in rx {
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                if to.write_all(&bytes).is_err() {
                    break;
                }
            }
            let _ = to.shutdown(std::net::Shutdown::Both);
        });
    }

    /// Closes every relayed connection and stops accepting.
    pub fn cut(&self) {
        self.open.store(false, std::sync::atomic::Ordering::Relaxed);
        if let Ok(mut c) = self.conns.lock() {
            for s in c.drain(..) {
                let _ = s.shutdown(std::net::Shutdown::Both);
            }
        }
        // The accept loop notices within 20 ms and drops the listener.
        std::thread::sleep(Duration::from_millis(100));
    }
}

impl Drop for DelayRelay {
    fn drop(&mut self) {
        self.cut();
    }
}

/// The Python of the package tests: `ARMADA_PYTHON`, else `.ci/run`'s `target/ci-venv`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("ARMADA_PYTHON") {
        return p.into();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/ci-venv/bin/python")
}

/// Checks that `python` imports `modules` (else panics with `install`, the way to get
/// them), then runs pytest on `dir` (relative to the repository root) with `envs` and
/// asserts that it passed and ran tests; returns its output.
pub fn pytest(modules: &str, install: &str, dir: &str, envs: &[(&str, &Path)]) -> String {
    let py = python();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let import = Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output();
    match import {
        Ok(o) if o.status.success() => {}
        other => panic!(
            "{} cannot import {modules} ({other:?}): run .ci/run, or `{install}`",
            py.display()
        ),
    }
    let mut cmd = Command::new(&py);
    cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", dir])
        .current_dir(&root);
    for (k, v) in envs {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run pytest");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "pytest failed:\n{text}");
    assert!(text.contains(" passed"), "pytest ran no tests:\n{text}");
    text
}
