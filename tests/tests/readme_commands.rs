//! Every command block of `README.md` and `deploy/secure/README.md`, run as written.
//!
//! A command block is a fenced code block marked `sh`. The blocks run in order, each as
//! one bash script (`set -euo pipefail`), in one scratch folder that holds the repository's
//! `deploy/` and `scenarios/` and, at `target/release/armada`, the `armada` binary this
//! test was built with. What is added, and nothing else:
//!
//! * `ARMADA_SMOKE_SECONDS` in the environment: every long-running `armada` command
//!   stops after that many seconds as on Ctrl-C (`src/smoke.rs`), benchmarks run small;
//! * `cargo run --release --` is replaced by `target/release/armada` (the same binary),
//!   and `cargo build --release` by nothing (it is built);
//! * `cargo test --workspace` is this test suite itself and is not run again;
//! * a line ending in `&` is a background process; the block waits for it and fails if
//!   it failed.
//!
//! Each command is then checked for progress by what it is: `train`, `learner` and
//! `deploy/local.sh` made learner updates (their run's `learner.jsonl` grew), `actor`
//! acted, `eval` and `report` wrote `report.md`, `sim snapshot` wrote pictures, `bench`
//! printed its JSON lines, `config` printed the configuration, `detector train` wrote its
//! weights and `detector eval` printed its table. A command of any other
//! kind fails the test: a README command nobody checks is not allowed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

const BIN: &str = env!("CARGO_BIN_EXE_armada");
/// Seconds each long-running command may run.
const SMOKE_SECONDS: &str = "25";
/// A whole block is killed after this long.
const BLOCK_TIMEOUT: Duration = Duration::from_secs(420);

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fenced `sh` block: where it starts and its logical lines (continuations joined).
#[derive(Debug)]
struct Block {
    origin: String,
    lines: Vec<String>,
}

fn blocks(file: &str) -> Vec<Block> {
    let text = std::fs::read_to_string(repo().join(file)).expect("read the markdown");
    let mut out = vec![];
    let mut current: Option<(usize, Vec<String>)> = None;
    let mut fence_lang: Option<String> = None;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix("```") {
            match (&fence_lang, current.take()) {
                (None, _) => {
                    let lang = rest.trim().to_string();
                    if lang == "sh" {
                        current = Some((i + 1, vec![]));
                    }
                    fence_lang = Some(lang);
                }
                (Some(_), cur) => {
                    if let Some((start, lines)) = cur {
                        out.push(Block {
                            origin: format!("{file}:{start}"),
                            lines: join_continuations(&lines),
                        });
                    }
                    fence_lang = None;
                }
            }
            continue;
        }
        match (&fence_lang, current.as_mut()) {
            (Some(_), Some((_, lines))) => lines.push(line.to_string()),
            (Some(lang), None) => {
                // Commands may only live in `sh` blocks, where this test sees them.
                assert!(
                    !(looks_like_command(t) && lang != "toml"),
                    "{file}:{}: a command in a ```{lang} block; commands go in ```sh blocks",
                    i + 1
                );
            }
            (None, _) => {
                assert!(
                    !(line.starts_with("    ") && looks_like_command(t)),
                    "{file}:{}: an indented command; commands go in ```sh blocks",
                    i + 1
                );
            }
        }
    }
    out
}

fn looks_like_command(t: &str) -> bool {
    ["armada ", "cargo ", "target/release/armada", "deploy/"]
        .iter()
        .any(|p| t.starts_with(p))
}

fn join_continuations(lines: &[String]) -> Vec<String> {
    let mut out = vec![];
    let mut acc = String::new();
    for l in lines {
        let l = l.trim_end();
        if let Some(head) = l.strip_suffix('\\') {
            acc.push_str(head);
            acc.push(' ');
            continue;
        }
        acc.push_str(l);
        let logical = std::mem::take(&mut acc);
        let trimmed = logical.trim();
        if !trimmed.is_empty() && !trimmed.starts_with('#') {
            out.push(trimmed.to_string());
        }
    }
    out
}

/// Splits a command line into words, honouring simple quotes, up to a `#` comment.
fn words(line: &str) -> Vec<String> {
    let mut out = vec![];
    let mut cur = String::new();
    let mut quote: Option<char> = None;
    let mut started = false;
    for c in line.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => cur.push(c),
            (None, '\'' | '"') => {
                quote = Some(c);
                started = true;
            }
            (None, '#') if !started => break,
            (None, c) if c.is_whitespace() => {
                if started {
                    out.push(std::mem::take(&mut cur));
                    started = false;
                }
            }
            (None, c) => {
                cur.push(c);
                started = true;
            }
        }
    }
    if started {
        out.push(cur);
    }
    out
}

/// The first of these words in a command line names what it is (`detector train` is a
/// `detector` command, not a `train`).
const SUBCOMMANDS: [&str; 11] = [
    "train", "actor", "learner", "replay", "eval", "report", "sim", "bench", "config", "status",
    "detector",
];

/// What one command is and what must show that it made progress.
#[derive(Debug, Clone, PartialEq)]
enum Check {
    /// `<run>/learner.jsonl` grew.
    LearnerUpdates(PathBuf),
    /// An `actions-*` or `episodes-*` log of the run grew.
    Acted(PathBuf),
    /// The file exists and was written by this block.
    Wrote(PathBuf),
    /// A `.png` in this folder was written by this block.
    Pictures(PathBuf),
    /// The block printed `{"bench", "value", "unit"}` JSON lines.
    BenchLines,
    /// The block printed the configuration.
    ConfigPrinted,
    /// The block printed a line that contains this text.
    Printed(&'static str),
    /// It exited 0 (the block's own status).
    ExitsCleanly,
}

fn flag(w: &[String], name: &str) -> Option<String> {
    w.iter()
        .position(|x| x == name)
        .and_then(|i| w.get(i + 1).cloned())
        .or_else(|| {
            w.iter()
                .find_map(|x| x.strip_prefix(&format!("{name}=")).map(str::to_string))
        })
}

fn run_folder(w: &[String], default_id: &str) -> PathBuf {
    let dir = flag(w, "--run-dir").unwrap_or_else(|| "runs".into());
    let id = flag(w, "--run-id").unwrap_or_else(|| default_id.into());
    PathBuf::from(dir).join(id)
}

/// The checks of one (substituted) command line; Err if nobody checks such a command.
fn checks(line: &str) -> Result<Vec<Check>, String> {
    let mut w = words(line.trim_end_matches('&').trim());
    // Leading environment assignments (`RAYON_NUM_THREADS=1 armada ...`).
    while w
        .first()
        .is_some_and(|x| x.contains('=') && !x.starts_with('-') && !x.contains('/'))
    {
        w.remove(0);
    }
    let Some(prog) = w.first().cloned() else {
        return Ok(vec![]); // only assignments
    };
    match prog.as_str() {
        "true" => return Ok(vec![]), // the substituted `cargo build --release`
        "deploy/local.sh" => {
            return Ok(match w.get(1).map(String::as_str) {
                Some("stop" | "status") => vec![Check::ExitsCleanly],
                _ => vec![Check::LearnerUpdates(run_folder(&w, "local"))],
            });
        }
        "deploy/secure/make-certs.sh" => {
            let dir = w.get(1).ok_or("make-certs.sh without a folder")?;
            return Ok(vec![Check::Wrote(PathBuf::from(dir).join("ca.pem"))]);
        }
        p if p.ends_with("target/release/armada") => {}
        other => return Err(format!("`{other}`: no check for this kind of command")),
    }
    let sub = w
        .iter()
        .find(|x| SUBCOMMANDS.contains(&x.as_str()))
        .ok_or_else(|| format!("`{line}`: no armada subcommand"))?
        .clone();
    Ok(match sub.as_str() {
        "train" | "learner" => vec![Check::LearnerUpdates(run_folder(&w, "default"))],
        "actor" => vec![Check::Acted(run_folder(&w, "default"))],
        "replay" => vec![Check::ExitsCleanly],
        "eval" => {
            let out = flag(&w, "--out").ok_or("eval without --out")?;
            vec![Check::Wrote(PathBuf::from(out).join("report.md"))]
        }
        "report" => {
            let run = flag(&w, "--run").ok_or("report without --run")?;
            vec![Check::Wrote(PathBuf::from(run).join("report.md"))]
        }
        "sim" => {
            let out = flag(&w, "--out").ok_or("sim without --out")?;
            vec![Check::Pictures(PathBuf::from(out))]
        }
        "bench" => {
            if !w.iter().any(|x| x == "--json") {
                return Err(format!("`{line}`: a bench command without --json"));
            }
            vec![Check::BenchLines]
        }
        "config" => vec![Check::ConfigPrinted],
        "status" => vec![Check::ExitsCleanly],
        "detector" => match w
            .iter()
            .skip_while(|x| *x != "detector")
            .nth(1)
            .map(String::as_str)
        {
            Some("train") => {
                let out = flag(&w, "--out").unwrap_or_else(|| "runs/detector".into());
                vec![Check::Wrote(
                    PathBuf::from(out).join("detector.safetensors"),
                )]
            }
            Some("eval") => vec![Check::Printed("mAP@0.5")],
            _ => return Err(format!("`{line}`: no check for this detector command")),
        },
        _ => unreachable!(),
    })
}

/// Substitutes what the module doc lists; None for the test command itself.
fn substitute(line: &str) -> Option<String> {
    if line == "cargo test --workspace" || line.starts_with("cargo test --workspace ") {
        return None;
    }
    if line.starts_with("cargo build --release") {
        return Some("true".into());
    }
    Some(line.replace("cargo run --release --", "target/release/armada"))
}

/// Sizes and times of the files under `dir`, to tell what a block wrote.
fn files(dir: &Path) -> BTreeMap<PathBuf, (u64, SystemTime)> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            let Ok(m) = std::fs::symlink_metadata(&p) else {
                continue;
            };
            if m.is_symlink() {
                continue;
            } else if m.is_dir() {
                stack.push(p);
            } else if let Ok(t) = m.modified() {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), (m.len(), t));
            }
        }
    }
    out
}

fn lines_of(p: &Path) -> usize {
    std::fs::read_to_string(p).map_or(0, |s| s.lines().count())
}

struct Outcome {
    ok: bool,
    stdout: String,
    stderr: String,
}

fn run_script(dir: &Path, script: &str) -> Outcome {
    use std::os::unix::process::CommandExt;
    let mut child = Command::new("bash")
        .arg("-c")
        .arg(script)
        .current_dir(dir)
        .env("ARMADA_SMOKE_SECONDS", SMOKE_SECONDS)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("start bash");
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for bash") {
            break Some(s);
        }
        if start.elapsed() > BLOCK_TIMEOUT {
            // SAFETY-free: signal the whole process group the block started.
            let _ = Command::new("kill")
                .args(["-KILL", "--", &format!("-{}", child.id())])
                .status();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    Outcome {
        ok: status.is_some_and(|s| s.success()),
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    }
}

fn prepare_scratch() -> tempfile::TempDir {
    let d = tempfile::tempdir().expect("scratch folder");
    for name in ["deploy", "scenarios"] {
        std::os::unix::fs::symlink(repo().join(name), d.path().join(name)).unwrap();
    }
    std::fs::create_dir_all(d.path().join("target/release")).unwrap();
    std::os::unix::fs::symlink(BIN, d.path().join("target/release/armada")).unwrap();
    d
}

#[test]
fn every_readme_command_runs_as_written_and_makes_progress() {
    let scratch = prepare_scratch();
    let dir = scratch.path();
    let all: Vec<Block> = ["README.md", "deploy/secure/README.md"]
        .iter()
        .flat_map(|f| blocks(f))
        .collect();
    assert!(all.len() >= 5, "found only {} command blocks", all.len());
    let mut ran = 0;
    for block in &all {
        let mut script = String::from("set -euo pipefail\npids=()\n");
        let mut wanted = vec![];
        for line in &block.lines {
            let Some(cmd) = substitute(line) else {
                continue;
            };
            match checks(&cmd) {
                Ok(c) => wanted.extend(c),
                Err(e) => panic!("{}: {e}", block.origin),
            }
            if let Some(bg) = cmd.strip_suffix('&') {
                script.push_str(&format!("{bg} &\npids+=($!)\nsleep 2\n"));
            } else {
                script.push_str(&cmd);
                script.push('\n');
            }
        }
        if wanted.is_empty() && !script.contains("target/release/armada") {
            continue; // only the test command itself
        }
        script.push_str("for p in \"${pids[@]}\"; do wait \"$p\"; done\n");
        let before = files(dir);
        let learner_lines: BTreeMap<PathBuf, usize> = wanted
            .iter()
            .filter_map(|c| match c {
                Check::LearnerUpdates(run) => {
                    let p = run.join("learner.jsonl");
                    Some((p.clone(), lines_of(&dir.join(p))))
                }
                _ => None,
            })
            .collect();
        let started = SystemTime::now();
        let t0 = Instant::now();
        let out = run_script(dir, &script);
        eprintln!(
            "{}: {} command(s) in {:.0} s",
            block.origin,
            block.lines.len(),
            t0.elapsed().as_secs_f64()
        );
        let context = || {
            format!(
                "{}\n--- script ---\n{script}--- stdout ---\n{}\n--- stderr (last 4000 bytes) ---\n{}",
                block.origin,
                out.stdout,
                &out.stderr[out.stderr.len().saturating_sub(4000)..]
            )
        };
        assert!(out.ok, "the block failed: {}", context());
        let after = files(dir);
        let written = |p: &Path| {
            after
                .get(p)
                .is_some_and(|(_, t)| *t >= started && before.get(p) != after.get(p))
        };
        for c in &wanted {
            match c {
                Check::LearnerUpdates(run) => {
                    let p = run.join("learner.jsonl");
                    let now = lines_of(&dir.join(&p));
                    assert!(
                        now > learner_lines[&p],
                        "no learner update in {}: {}",
                        p.display(),
                        context()
                    );
                }
                Check::Acted(run) => {
                    let grew = after.iter().any(|(p, v)| {
                        p.starts_with(run)
                            && p.file_name().is_some_and(|n| {
                                let n = n.to_string_lossy();
                                n.starts_with("actions-") || n.starts_with("episodes-")
                            })
                            && before.get(p) != Some(v)
                            && v.0 > 0
                    });
                    assert!(
                        grew,
                        "the actor of {} did not act: {}",
                        run.display(),
                        context()
                    );
                }
                Check::Wrote(p) => {
                    assert!(written(p), "{} was not written: {}", p.display(), context())
                }
                Check::Pictures(d) => {
                    let any = after.keys().any(|p| {
                        p.starts_with(d) && p.extension().is_some_and(|e| e == "png") && written(p)
                    });
                    assert!(any, "no picture in {}: {}", d.display(), context());
                }
                Check::BenchLines => {
                    let n = out
                        .stdout
                        .lines()
                        .filter(|l| {
                            serde_json::from_str::<serde_json::Value>(l).is_ok_and(|v| {
                                v["bench"].is_string()
                                    && v["value"].is_number()
                                    && v["unit"].is_string()
                            })
                        })
                        .count();
                    assert!(n > 0, "no bench JSON lines: {}", context());
                }
                Check::ConfigPrinted => assert!(
                    out.stdout.contains("[replay") && out.stdout.contains("[learner"),
                    "no configuration printed: {}",
                    context()
                ),
                Check::Printed(text) => assert!(
                    out.stdout.contains(text),
                    "`{text}` was not printed: {}",
                    context()
                ),
                Check::ExitsCleanly => {}
            }
        }
        ran += 1;
    }
    assert!(ran >= 5, "ran only {ran} blocks");
}

#[test]
fn an_unchecked_command_is_refused() {
    assert!(checks("ls -l").is_err());
    assert!(
        checks("target/release/armada bench sim").is_err(),
        "bench needs --json"
    );
    assert!(
        checks("target/release/armada eval --random 3").is_err(),
        "eval needs --out"
    );
    assert_eq!(
        checks("target/release/armada --task pick-place --run-id pp train").unwrap(),
        vec![Check::LearnerUpdates(PathBuf::from("runs/pp"))]
    );
    assert_eq!(
        checks("RAYON_NUM_THREADS=1 target/release/armada bench sim --json").unwrap(),
        vec![Check::BenchLines]
    );
    assert_eq!(
        checks("target/release/armada detector train --data d --epochs 2").unwrap(),
        vec![Check::Wrote(PathBuf::from(
            "runs/detector/detector.safetensors"
        ))],
        "`detector train` is not a `train`"
    );
    assert_eq!(
        checks("target/release/armada detector eval --scenes 5").unwrap(),
        vec![Check::Printed("mAP@0.5")]
    );
    assert!(checks("target/release/armada detector").is_err());
    assert_eq!(substitute("cargo test --workspace"), None);
    assert_eq!(
        substitute("cargo run --release -- train").as_deref(),
        Some("target/release/armada train")
    );
    assert_eq!(
        join_continuations(&["a \\".into(), "  b".into(), "# c".into()]),
        vec!["a    b".to_string()]
    );
}
