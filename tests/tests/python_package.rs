//! The Python package (`actor/python`): its pytest suite against the installed module —
//! Gymnasium's `check_env` on both environments, same seed → same trajectory, the
//! vectorised pick-place env, configuration keys and errors, and a short
//! stable-baselines3 SAC run on pick-place hybrid.
//!
//! `.ci/run` installs the package (`pip install ./actor/python`) into `target/ci-venv`;
//! elsewhere, install it into that environment or put a Python with `armada` on `PATH`
//! as `ARMADA_PYTHON`. Without one the test fails: it never skips.

#[test]
fn the_python_package_passes_its_tests() {
    armada_tests::pytest(
        "armada, gymnasium, pytest, stable_baselines3",
        "target/ci-venv/bin/pip install pytest stable-baselines3 ./actor/python",
        "actor/python/tests",
        &[],
    );
}
