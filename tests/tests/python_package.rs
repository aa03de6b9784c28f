//! The Python package (`actor/python`): its pytest suite against the installed module —
//! Gymnasium's `check_env` on both environments, same seed → same trajectory, the
//! vectorised pick-place env, configuration keys and errors, and a short
//! stable-baselines3 SAC run on pick-place hybrid.
//!
//! `.ci/run` installs the package (`pip install ./actor/python`) into `target/ci-venv`;
//! elsewhere, install it into that environment or put a Python with `armada` on `PATH`
//! as `ARMADA_PYTHON`. Without one the test fails: it never skips.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("ARMADA_PYTHON") {
        return PathBuf::from(p);
    }
    Path::new(ROOT).join("target/ci-venv/bin/python")
}

#[test]
fn the_python_package_passes_its_tests() {
    let py = python();
    let import = Command::new(&py)
        .args(["-c", "import armada, gymnasium, pytest, stable_baselines3"])
        .output();
    match import {
        Ok(o) if o.status.success() => {}
        other => panic!(
            "{} cannot import armada, gymnasium, pytest and stable_baselines3 ({other:?}): run \
             .ci/run, or `target/ci-venv/bin/pip install pytest stable-baselines3 ./actor/python`",
            py.display()
        ),
    }
    let out = Command::new(&py)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "actor/python/tests",
        ])
        .current_dir(ROOT)
        .output()
        .expect("run pytest");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "pytest failed:\n{text}");
    assert!(text.contains(" passed"), "pytest ran no tests:\n{text}");
}
