//! Fault 4 of the deployment issue: the link between the replay (router) and the other
//! processes is cut and restored, and the run recovers without a restart. The learner
//! and the actor reach the replay through a TCP proxy owned by the test; cutting closes
//! every proxied connection and stops listening, restoring listens again on the same
//! port.

use armada_tests::{Proc, free_port, loopback_args, records, wait_for};
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

/// A TCP forwarder from `listen` to `target` that can drop its connections.
struct Proxy {
    open: Arc<AtomicBool>,
    conns: Arc<Mutex<Vec<TcpStream>>>,
}

impl Proxy {
    fn start(listen: u16, target: u16) -> Proxy {
        let open = Arc::new(AtomicBool::new(true));
        let conns: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let p = Proxy { open, conns };
        p.serve(listen, target);
        p
    }

    fn serve(&self, listen: u16, target: u16) {
        let (open, conns) = (self.open.clone(), self.conns.clone());
        let listener = TcpListener::bind(("127.0.0.1", listen)).expect("proxy bind");
        listener.set_nonblocking(true).unwrap();
        std::thread::spawn(move || {
            while open.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((client, _)) => {
                        client.set_nonblocking(false).unwrap();
                        let Ok(server) = TcpStream::connect(("127.0.0.1", target)) else {
                            continue;
                        };
                        let mut c = conns.lock().unwrap();
                        c.push(client.try_clone().unwrap());
                        c.push(server.try_clone().unwrap());
                        for (mut from, mut to) in [
                            (client.try_clone().unwrap(), server.try_clone().unwrap()),
                            (server, client),
                        ] {
                            std::thread::spawn(move || {
                                let mut buf = [0u8; 65536];
                                while let Ok(n) = from.read(&mut buf) {
                                    if n == 0 || to.write_all(&buf[..n]).is_err() {
                                        break;
                                    }
                                }
                                let _ = to.shutdown(Shutdown::Both);
                            });
                        }
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
            // Dropping the listener stops accepting.
        });
    }

    /// Closes every proxied connection and stops listening.
    fn cut(&self) {
        self.open.store(false, Ordering::Relaxed);
        for c in self.conns.lock().unwrap().drain(..) {
            let _ = c.shutdown(Shutdown::Both);
        }
        std::thread::sleep(Duration::from_millis(100));
    }

    /// Listens again.
    fn restore(&self, listen: u16, target: u16) {
        self.open.store(true, Ordering::Relaxed);
        self.serve(listen, target);
    }
}

fn settings() -> Vec<String> {
    [
        "net.push-grasp.preset=tiny",
        "sim.push-grasp.num_objects=3",
        "learner.checkpoint_interval_s=1",
        "learner.broadcast_every=1",
        "replay.push-grasp.min_size_to_sample=2",
        "train.progress_every=1",
        "bus.max_message_bytes=1048576",
        "bus.chunk_bytes=65536",
    ]
    .iter()
    .flat_map(|s| ["--set".to_string(), s.to_string()])
    .collect()
}

#[test]
fn a_cut_link_is_restored_without_restarting_anything() {
    let dir = tempfile::tempdir().unwrap();
    let (router, proxied) = (free_port(), free_port());
    let base = |mode: &str, endpoint: String| -> Vec<String> {
        let mut a = loopback_args("c", dir.path(), mode, endpoint);
        a.extend(settings());
        a
    };
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut args = base("router", format!("tcp/127.0.0.1:{router}"));
    args.push("replay".into());
    let mut replay = Proc::spawn(Path::new(BIN), &args, &logs.join("replay.log"), "replay");
    std::thread::sleep(Duration::from_millis(500));
    let proxy = Proxy::start(proxied, router);
    let via = format!("tcp/127.0.0.1:{proxied}");
    let mut args = base("client", via.clone());
    args.push("learner".into());
    let mut learner = Proc::spawn(Path::new(BIN), &args, &logs.join("learner.log"), "learner");
    let mut args = base("client", via);
    args.push("actor".into());
    let mut actor = Proc::spawn(Path::new(BIN), &args, &logs.join("actor.log"), "actor");

    let run = dir.path().join("c");
    let actions = run.join("actions-actor-0.jsonl");
    let version = || {
        records(&actions)
            .iter()
            .filter_map(|v| v["policy_version"].as_u64())
            .max()
            .unwrap_or(0)
    };
    let ok = wait_for(Duration::from_secs(120), || version() >= 2);
    assert!(ok, "weights never reached the actor:\n{}", actor.log_text());

    proxy.cut();
    // Weights received just before the cut may still be swapped in by the next action:
    // take the reference version once two actions have finished after the cut (an
    // action takes a second or more on a busy machine).
    let n_at_cut = records(&actions).len();
    wait_for(Duration::from_secs(30), || {
        records(&actions).len() >= n_at_cut + 2
    });
    std::thread::sleep(Duration::from_millis(500));
    let v_start = version();
    std::thread::sleep(Duration::from_secs(4));
    let (v_cut, n_cut) = (version(), records(&actions).len());
    // The cut is real: no broadcast reaches the actor while it lasts.
    assert_eq!(v_cut, v_start, "weights arrived through a cut link");
    proxy.restore(proxied, router);

    // After the restore the actor acts with newer weights again: transitions reach the
    // replay, the learner samples them and its broadcasts reach the actor.
    let ok = wait_for(Duration::from_secs(90), || version() > v_cut + 1);
    assert!(
        ok,
        "no recovery after the link came back (version {} at the cut, {} now):\nactor:\n{}\nlearner:\n{}",
        v_cut,
        version(),
        actor.log_text(),
        learner.log_text()
    );
    assert!(records(&actions).len() > n_cut, "the actor kept acting");
    for p in [&mut replay, &mut learner, &mut actor] {
        assert!(
            !p.exited(),
            "{} restarted or died: {}",
            p.name,
            p.log_text()
        );
    }
    actor.terminate(Duration::from_secs(20));
    learner.terminate(Duration::from_secs(20));
    replay.terminate(Duration::from_secs(20));
}
