//! A fleet across four hosts on real network stacks (`deploy/netns/hosts.sh`): Linux
//! network namespaces joined by veth pairs through a bridge, every link capped at
//! 100 Mbit/s each way (`tc tbf`) and 20 ms each way of latency added by a delaying TCP
//! relay on the bridge (this kernel has no `tc netem`); the actors' hosts c and d drop
//! 1% of their packets each way at random (nftables).
//!
//! - host a: the replay, the Zenoh router, on mutual TLS with the access-control rules
//!   of `deploy/secure/`;
//! - host b: the learner; hosts c and d: two actors each. They are Zenoh clients of the
//!   replay, as a site with a handful of processes per host would run them: one router
//!   (the replay) holds the run's state, and a router per host would only add a hop.
//!
//! The test first measures the links from host c (round trip through a relay, bulk
//! rate, datagrams lost) and checks that the latency, the cap and the loss are in
//! force. The run then trains for a bounded time and the test checks that weights
//! reach every actor, that every process serves its metrics to a scraper outside its host (policy
//! lag and weights age among them), that host c's actors resume after its link is cut
//! for 30 s, that a learner killed with SIGKILL is started again by its supervisor
//! (`deploy/supervise.sh`, as `deploy/local.sh` runs every role) and resumes from its
//! checkpoint (update and weights version), and that every transition the actors made
//! is stored exactly once.
//! Namespaces, links and processes are removed at the end, also when the test fails.
//! Needs root; where a kernel feature is missing the test fails and says which.

use armada_tests::{DelayRelay, Proc, http_get, records, wait_for};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const RUN: &str = "fleet";
const REPLAY_PORT: u16 = 7447;
/// Latency each way between a host and the replay's host.
const DELAY: Duration = Duration::from_millis(20);
/// Packets dropped at random on the actors' hosts (c and d), per thousand, each way.
const LOSS_PERMILLE: u32 = 10;

fn hosts_sh(args: &[&str]) -> String {
    let out = Command::new("bash")
        .arg(format!("{ROOT}/deploy/netns/hosts.sh"))
        .args(args)
        .output()
        .expect("run deploy/netns/hosts.sh");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "hosts.sh {args:?} failed:\n{text}");
    text
}

/// The four namespaces; removed when dropped (also on a failed assertion).
struct Hosts {
    tag: String,
    net: String,
}

impl Hosts {
    fn up() -> Hosts {
        let pid = std::process::id();
        let h = Hosts {
            tag: format!("af{}", pid % 100_000),
            net: format!("10.211.{}", 20 + pid % 200),
        };
        // A namespace left by a killed earlier run with the same tag goes first.
        hosts_sh(&["down", &h.tag]);
        eprintln!("{}", hosts_sh(&["up", &h.tag, &h.net]));
        h
    }

    fn ip(&self, host: char) -> String {
        let i = 10 + (host as u8 - b'a');
        format!("{}.{i}", self.net)
    }

    fn bridge(&self) -> String {
        format!("{}.1", self.net)
    }

    fn ns(&self, host: char) -> String {
        format!("{}-{host}", self.tag)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(format!("{ROOT}/deploy/netns/hosts.sh"))
            .args(["down", &self.tag])
            .status();
    }
}

fn settings() -> Vec<String> {
    [
        "net.push-grasp.preset=tiny",
        "sim.push-grasp.num_objects=3",
        "learner.checkpoint_interval_s=2",
        "learner.broadcast_every=1",
        "replay.push-grasp.min_size_to_sample=4",
        "train.progress_every=1",
        "bus.max_message_bytes=1048576",
        "bus.chunk_bytes=65536",
    ]
    .iter()
    .flat_map(|s| ["--set".to_string(), s.to_string()])
    .collect()
}

/// One armada role on a host.
struct Role {
    host: char,
    name: String,
    args: Vec<String>,
    metrics: String,
}

impl Role {
    fn spawn(&self, hosts: &Hosts, logs: &Path) -> Proc {
        self.spawn_under(hosts, logs, &[])
    }

    /// Starts the role under `deploy/supervise.sh` (as `deploy/local.sh` runs roles),
    /// which restarts it after an abnormal exit; its live pid and restart count are
    /// in `state`. The returned process is the supervisor.
    fn spawn_supervised(&self, hosts: &Hosts, logs: &Path, state: &Path) -> Proc {
        let supervisor = [
            "bash".to_string(),
            format!("{ROOT}/deploy/supervise.sh"),
            "--state".into(),
            state.display().to_string(),
            "--max-restarts".into(),
            "3".into(),
            self.name.clone(),
            "--".into(),
        ];
        self.spawn_under(hosts, logs, &supervisor)
    }

    /// `launcher… armada args…` in the role's host, output appended to its log.
    fn spawn_under(&self, hosts: &Hosts, logs: &Path, launcher: &[String]) -> Proc {
        let mut args = vec!["netns".to_string(), "exec".into(), hosts.ns(self.host)];
        args.extend(launcher.iter().cloned());
        args.push(BIN.into());
        args.extend(self.args.iter().cloned());
        Proc::spawn(
            Path::new("ip"),
            &args,
            &logs.join(format!("{}.log", self.name)),
            &self.name,
        )
    }
}

/// A number in a supervisor's state file (`<name>.pid`, `<name>.restarts`).
fn state_number(state: &Path, file: &str) -> Option<u32> {
    std::fs::read_to_string(state.join(file))
        .ok()?
        .trim()
        .parse()
        .ok()
}

fn quoted(p: PathBuf) -> String {
    format!("\"{}\"", p.display())
}

/// The sum of every sample of `name` (all label sets) in a Prometheus text page; None
/// when the page has none.
fn metric(page: &str, name: &str) -> Option<f64> {
    let values: Vec<f64> = page
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| l.starts_with(name) && l[name.len()..].starts_with([' ', '{']))
        .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
        .collect();
    (!values.is_empty()).then(|| values.iter().sum())
}

fn scrape(addr: &str) -> String {
    http_get(addr, "/metrics")
}

#[test]
fn a_fleet_across_four_network_namespaces_survives_a_cut_link_and_a_killed_learner() {
    assert!(
        is_root(),
        "this test builds network namespaces and needs root (the CI machine runs it as root)"
    );
    let dir = tempfile::tempdir().unwrap();
    let certs = dir.path().join("certs");
    let hosts = Hosts::up();
    let out = Command::new("bash")
        .arg(format!("{ROOT}/deploy/secure/make-certs.sh"))
        .arg(&certs)
        .arg(hosts.bridge())
        .output()
        .expect("run make-certs.sh");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();

    // Relays on the bridge: each host reaches the replay through its own, 20 ms each way.
    let replay_addr: SocketAddr = format!("{}:{REPLAY_PORT}", hosts.ip('a')).parse().unwrap();
    let relay = |host: char| -> (DelayRelay, String) {
        let port = 7500 + (host as u16 - 'a' as u16);
        let at: SocketAddr = format!("{}:{port}", hosts.bridge()).parse().unwrap();
        (
            DelayRelay::start(at, replay_addr, DELAY),
            format!("tls/{at}"),
        )
    };
    let (relay_b, via_b) = relay('b');
    let (rtt_ms, mbit_s) = measure_link(&hosts);
    eprintln!(
        "host c → the bridge: round trip through a relay {rtt_ms:.1} ms, bulk {mbit_s:.1} Mbit/s"
    );
    assert!(
        rtt_ms >= 2.0 * DELAY.as_secs_f64() * 1e3,
        "the relay's latency is not in force: round trip {rtt_ms:.1} ms"
    );
    assert!(
        mbit_s <= 100.0 * 1.15,
        "the 100 Mbit/s cap is not in force: {mbit_s:.1} Mbit/s"
    );
    for host in ["c", "d"] {
        hosts_sh(&["loss", &hosts.tag, host, &LOSS_PERMILLE.to_string()]);
    }
    let loss = measure_loss(&hosts, 'c');
    eprintln!(
        "host c → the bridge: {:.2}% of 5 000 datagrams lost (rule: {LOSS_PERMILLE}‰ each way)",
        loss * 100.0
    );
    let expected = LOSS_PERMILLE as f64 / 1000.0;
    assert!(
        loss > expected / 5.0 && loss < expected * 3.0,
        "the {LOSS_PERMILLE}‰ packet loss is not in force: {:.2}% of datagrams lost",
        loss * 100.0
    );
    let (relay_c, via_c) = relay('c');
    let (relay_d, via_d) = relay('d');

    let run_dir = |host: char| dir.path().join(format!("host-{host}"));
    let common = |host: char, metrics: &str| -> Vec<String> {
        let mut a = vec![
            "--run-id".to_string(),
            RUN.into(),
            "--run-dir".into(),
            run_dir(host).display().to_string(),
            "--metrics-addr".into(),
            metrics.into(),
        ];
        a.extend(settings());
        a
    };
    let replay_metrics = format!("{}:9464", hosts.ip('a'));
    let mut replay_args = vec![
        "--config".to_string(),
        format!("{ROOT}/deploy/secure/replay.toml"),
        "--listen".into(),
        format!("tls/{replay_addr}"),
    ];
    replay_args.extend(common('a', &replay_metrics));
    for (k, file) in [
        ("root_ca_certificate", "ca.pem"),
        ("listen_certificate", "replay.pem"),
        ("listen_private_key", "replay.key"),
    ] {
        replay_args.push("--zenoh".into());
        replay_args.push(format!(
            "transport/link/tls/{k}={}",
            quoted(certs.join(file))
        ));
    }
    replay_args.extend([
        "replay".into(),
        "--data-dir".into(),
        run_dir('a').join("data").display().to_string(),
    ]);
    let replay = Role {
        host: 'a',
        name: "replay".into(),
        args: replay_args,
        metrics: replay_metrics,
    };

    let client = |host: char, name: &str, cert: &str, via: &str, port: u16, tail: &[&str]| {
        let metrics = format!("{}:{port}", hosts.ip(host));
        let mut a = vec![
            "--config".to_string(),
            format!("{ROOT}/deploy/secure/client.toml"),
            "--connect".into(),
            via.into(),
        ];
        a.extend(common(host, &metrics));
        for (k, file) in [
            ("root_ca_certificate", "ca.pem".to_string()),
            ("connect_certificate", format!("{cert}.pem")),
            ("connect_private_key", format!("{cert}.key")),
        ] {
            a.push("--zenoh".into());
            a.push(format!(
                "transport/link/tls/{k}={}",
                quoted(certs.join(file))
            ));
        }
        a.extend(tail.iter().map(|s| s.to_string()));
        Role {
            host,
            name: name.into(),
            args: a,
            metrics,
        }
    };
    let learner = client('b', "learner", "learner", &via_b, 9464, &["learner"]);
    let actors: Vec<Role> = (0..4)
        .map(|i| {
            let (host, via) = if i < 2 { ('c', &via_c) } else { ('d', &via_d) };
            let index = i.to_string();
            client(
                host,
                &format!("actor-{i}"),
                &format!("actor-{i}"),
                via,
                9465 + i as u16,
                &["actor", "--index", &index],
            )
        })
        .collect();

    let mut replay_p = replay.spawn(&hosts, &logs);
    std::thread::sleep(Duration::from_millis(800));
    let roles = dir.path().join("roles");
    let mut learner_p = learner.spawn_supervised(&hosts, &logs, &roles);
    let mut actor_ps: Vec<Proc> = actors.iter().map(|a| a.spawn(&hosts, &logs)).collect();
    let all_logs = |procs: &[&Proc]| {
        procs
            .iter()
            .map(|p| format!("--- {}:\n{}", p.name, p.log_text()))
            .collect::<Vec<_>>()
            .join("\n")
    };

    let actions = |i: usize| {
        run_dir(actors[i].host)
            .join(RUN)
            .join(format!("actions-actor-{i}.jsonl"))
    };
    let version = |i: usize| {
        records(&actions(i))
            .iter()
            .filter_map(|v| v["policy_version"].as_u64())
            .max()
            .unwrap_or(0)
    };

    // 1. Weights reach every actor across the hosts.
    let ok = wait_for(Duration::from_secs(240), || (0..4).all(|i| version(i) >= 2));
    assert!(
        ok,
        "weights did not reach every actor (versions {:?}):\n{}",
        (0..4).map(version).collect::<Vec<_>>(),
        all_logs(&[&replay_p, &learner_p, &actor_ps[0], &actor_ps[2]])
    );

    // 2. Every process serves its metrics to a scraper outside its host.
    let page = scrape(&replay.metrics);
    assert!(
        metric(&page, "armada_replay_inserts_total").is_some_and(|v| v > 0.0),
        "{page}"
    );
    let page = scrape(&learner.metrics);
    assert!(
        metric(&page, "armada_learner_policy_lag_count").is_some_and(|v| v > 0.0),
        "{page}"
    );
    assert!(
        metric(&page, "armada_learner_updates_total").is_some_and(|v| v > 0.0),
        "{page}"
    );
    for a in &actors {
        let page = scrape(&a.metrics);
        assert!(
            metric(&page, "armada_actor_weights_age_seconds").is_some(),
            "{}: {page}",
            a.name
        );
        assert!(
            metric(&page, "armada_actor_weights_version").is_some_and(|v| v >= 2.0),
            "{}: {page}",
            a.name
        );
    }

    // 3. Host c's link goes down for 30 s: host d's actors go on receiving weights, c's
    // get none; afterwards c's actors receive newer ones again.
    hosts_sh(&["cut", &hosts.tag, "c"]);
    std::thread::sleep(Duration::from_secs(5));
    let at_cut: Vec<u64> = (0..4).map(version).collect();
    std::thread::sleep(Duration::from_secs(25));
    let before_heal: Vec<u64> = (0..4).map(version).collect();
    assert_eq!(
        &before_heal[..2],
        &at_cut[..2],
        "weights reached host c through a link that was down"
    );
    hosts_sh(&["heal", &hosts.tag, "c"]);
    eprintln!("weights versions at the cut {at_cut:?}, 25 s later {before_heal:?}");
    let ok = wait_for(Duration::from_secs(150), || {
        (0..2).all(|i| version(i) > before_heal[i])
    });
    assert!(
        ok,
        "host c's actors did not resume (versions {:?} before the heal, {:?} now):\n{}",
        before_heal,
        (0..4).map(version).collect::<Vec<_>>(),
        all_logs(&[&actor_ps[0], &replay_p])
    );

    // 4. SIGKILL the learner: its supervisor starts it again by itself, and it resumes
    // from its checkpoint.
    let first_pid = state_number(&roles, "learner.pid").expect("the learner's pid file");
    let log_at_kill = learner_p.log_text().len();
    let killed_at: u64 = (0..4).map(version).max().unwrap_or(0);
    let out = Command::new("kill")
        .args(["-KILL", &first_pid.to_string()])
        .output()
        .expect("run kill");
    assert!(
        out.status.success(),
        "kill -KILL {first_pid}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut resumed = None;
    wait_for(Duration::from_secs(90), || {
        resumed = learner_p
            .log_text()
            .get(log_at_kill..)
            .unwrap_or("")
            .lines()
            .find(|l| l.contains("learner resumed from"))
            .map(str::to_string);
        resumed.is_some()
    });
    let resumed = resumed.unwrap_or_else(|| {
        panic!(
            "the learner did not come back and resume after SIGKILL:\n{}",
            learner_p.log_text()
        )
    });
    let second_pid = state_number(&roles, "learner.pid");
    assert!(
        second_pid.is_some_and(|p| p != first_pid),
        "the supervisor did not start a new learner process (pid {first_pid}, now {second_pid:?})"
    );
    assert_eq!(
        state_number(&roles, "learner.restarts"),
        Some(1),
        "the supervisor's restart count"
    );
    assert!(!learner_p.exited(), "the learner's supervisor exited");
    let number_after = |l: &str, key: &str| -> u64 {
        l.split(key)
            .nth(1)
            .and_then(|r| r.trim_start().split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    let (update, weights) = (
        number_after(&resumed, "(update"),
        number_after(&resumed, "weights version"),
    );
    assert!(update > 0 && weights > 0, "resumed from nothing: {resumed}");
    eprintln!("killed at weights version {killed_at}; {resumed}");
    let ok = wait_for(Duration::from_secs(150), || {
        (0..4).all(|i| version(i) > killed_at.max(weights))
    });
    assert!(
        ok,
        "no newer weights after the learner's restart ({resumed}; versions {:?}):\n{}",
        (0..4).map(version).collect::<Vec<_>>(),
        learner_p.log_text()
    );

    // 5. Stop the actors (each flushes its outbox): every transition they made is stored
    // exactly once — as many inserts as actions, none missing.
    for p in actor_ps.iter_mut() {
        assert!(!p.exited(), "{} died:\n{}", p.name, p.log_text());
        p.terminate(Duration::from_secs(30));
    }
    let made: usize = (0..4).map(|i| records(&actions(i)).len()).sum();
    let inserts =
        || metric(&scrape(&replay.metrics), "armada_replay_inserts_total").unwrap_or(-1.0);
    let ok = wait_for(Duration::from_secs(20), || inserts() as usize == made);
    let page = scrape(&replay.metrics);
    assert!(
        ok,
        "the actors made {made} transitions, the replay inserted {} (duplicates dropped: {:?}, lost sequences {:?}):\n{}",
        inserts(),
        metric(&page, "armada_replay_duplicates_total"),
        metric(&page, "armada_replay_lost_sequences_total"),
        all_logs(&[&actor_ps[0], &actor_ps[1], &actor_ps[2], &actor_ps[3]])
    );
    assert_eq!(
        metric(&page, "armada_replay_lost_sequences_total").unwrap_or(0.0),
        0.0
    );
    eprintln!(
        "{made} transitions made, {} stored, {} resent duplicates dropped",
        inserts(),
        metric(&page, "armada_replay_duplicates_total").unwrap_or(0.0)
    );
    assert!(
        !replay_p.exited(),
        "the replay died:\n{}",
        replay_p.log_text()
    );
    let dropped: Vec<u64> = ["c", "d"]
        .iter()
        .map(|h| {
            hosts_sh(&["dropped", &hosts.tag, h])
                .trim()
                .parse()
                .unwrap_or(0)
        })
        .collect();
    eprintln!(
        "packets dropped by the loss rules: host c {}, host d {}",
        dropped[0], dropped[1]
    );
    assert!(
        dropped.iter().all(|&n| n > 0),
        "the loss rules dropped no packets: {dropped:?}"
    );
    learner_p.terminate(Duration::from_secs(20));
    replay_p.terminate(Duration::from_secs(20));
    drop((relay_b, relay_c, relay_d));
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Shell `script` inside host `host`'s namespace; its stdout.
fn in_host(hosts: &Hosts, host: char, script: &str) -> String {
    let out = Command::new("ip")
        .args(["netns", "exec", &hosts.ns(host), "bash", "-c", script])
        .output()
        .expect("ip netns exec");
    assert!(
        out.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The share of 5 000 UDP datagrams from `host` to a receiver on the bridge that did
/// not arrive (the loss rules drop some on the way out of the host and say so to the
/// sender, whose errors are ignored).
fn measure_loss(hosts: &Hosts, host: char) -> f64 {
    use std::net::UdpSocket;
    const SENT: usize = 5000;
    let bridge = hosts.bridge();
    let sock = UdpSocket::bind((bridge.as_str(), 7603)).expect("udp bind");
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("udp timeout");
    // Counts until the sender has finished and the socket has been quiet for a while,
    // however long the sender takes to start.
    let sent = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let done = sent.clone();
    let overflowed_before = udp_receive_buffer_errors();
    let counter = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let (mut n, mut quiet) = (0usize, 0);
        while quiet < 5 {
            match sock.recv(&mut buf) {
                Ok(_) => {
                    n += 1;
                    quiet = 0;
                }
                Err(_) if done.load(std::sync::atomic::Ordering::Acquire) => quiet += 1,
                Err(_) => {}
            }
        }
        n
    });
    in_host(
        hosts,
        host,
        &format!(
            "exec 3>/dev/udp/{bridge}/7603; for i in $(seq 1 {SENT}); do echo $i >&3 2>/dev/null; done; true"
        ),
    );
    sent.store(true, std::sync::atomic::Ordering::Release);
    let received = counter.join().expect("udp counter");
    // Datagrams that crossed the link but found the counter's socket buffer full (the
    // counter thread waiting for a core on a busy machine) are not the link's loss.
    let overflowed = udp_receive_buffer_errors().saturating_sub(overflowed_before);
    1.0 - (received as u64 + overflowed).min(SENT as u64) as f64 / SENT as f64
}

/// This network namespace's count of UDP datagrams dropped because a socket's receive
/// buffer was full (`RcvbufErrors` in /proc/net/snmp).
fn udp_receive_buffer_errors() -> u64 {
    let snmp = std::fs::read_to_string("/proc/net/snmp").expect("read /proc/net/snmp");
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp: "));
    let (Some(names), Some(values)) = (udp.next(), udp.next()) else {
        panic!("no Udp lines in /proc/net/snmp");
    };
    let column = names
        .split_whitespace()
        .position(|n| n == "RcvbufErrors")
        .expect("RcvbufErrors in /proc/net/snmp");
    values
        .split_whitespace()
        .nth(column)
        .and_then(|v| v.parse().ok())
        .expect("a RcvbufErrors count")
}

/// What the links do, measured from host c: the round trip of one line through a
/// delaying relay to an echo server on the bridge (ms, the median of 5), and the rate
/// of an 8 MB bulk transfer to a sink on the bridge (Mbit/s).
fn measure_link(hosts: &Hosts) -> (f64, f64) {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::net::TcpListener;
    let bridge = hosts.bridge();
    let echo = TcpListener::bind((bridge.as_str(), 7600)).expect("echo bind");
    std::thread::spawn(move || {
        for s in echo.incoming().flatten() {
            std::thread::spawn(move || {
                let mut w = s.try_clone().expect("clone");
                for line in BufReader::new(s).lines().map_while(Result::ok) {
                    if writeln!(w, "{line}").is_err() {
                        break;
                    }
                }
            });
        }
    });
    let _relay = DelayRelay::start(
        format!("{bridge}:7601").parse().unwrap(),
        format!("{bridge}:7600").parse().unwrap(),
        DELAY,
    );
    let mut rtts: Vec<f64> = (0..5)
        .map(|_| {
            let us = in_host(
                hosts,
                'c',
                &format!(
                    "exec 3<>/dev/tcp/{bridge}/7601; echo warm >&3; read -r l <&3; \
                     s=$(date +%s%N); echo ping >&3; read -r l <&3; e=$(date +%s%N); \
                     echo $(( (e - s) / 1000 ))"
                ),
            );
            us.trim().parse::<f64>().expect("round trip µs") / 1e3
        })
        .collect();
    rtts.sort_by(f64::total_cmp);
    let sink = TcpListener::bind((bridge.as_str(), 7602)).expect("sink bind");
    let counted = std::thread::spawn(move || {
        let (mut s, _) = sink.accept().expect("sink accept");
        let mut buf = vec![0u8; 1 << 16];
        let (mut n, mut first) = (0usize, None);
        while let Ok(k) = s.read(&mut buf) {
            if k == 0 {
                break;
            }
            first.get_or_insert_with(std::time::Instant::now);
            n += k;
        }
        (n, first.map(|t| t.elapsed()).unwrap_or_default())
    });
    let bytes = 8_000_000;
    in_host(
        hosts,
        'c',
        &format!("head -c {bytes} /dev/zero > /dev/tcp/{bridge}/7602"),
    );
    let (n, took) = counted.join().expect("sink");
    assert_eq!(n, bytes, "bulk transfer incomplete");
    (rtts[2], n as f64 * 8.0 / took.as_secs_f64() / 1e6)
}
