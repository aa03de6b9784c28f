//! The Python package (`actor/python`): its pytest suite against the installed module —
//! Gymnasium's `check_env` on both environments, same seed → same trajectory, the
//! vectorised pick-place env, configuration keys and errors, the learned detector as
//! the pick-place object source, and a short stable-baselines3 SAC run on pick-place
//! hybrid.
//!
//! `.ci/run` installs the package (`pip install ./actor/python`) into `target/ci-venv`;
//! elsewhere, install it into that environment or put a Python with `armada` on `PATH`
//! as `ARMADA_PYTHON`. Without one the test fails: it never skips.

use candle_nn::{VarBuilder, VarMap};

/// A detector's weights as `armada detector train` writes them, untrained: the Python
/// tests check that the environments load and run with them, not what they see.
fn untrained_detector_weights(path: &std::path::Path) {
    let vars = VarMap::new();
    let vb = VarBuilder::from_varmap(&vars, candle_core::DType::F32, &candle_core::Device::Cpu);
    armada_nets::detector::CentreNet::new(vb).expect("build the detector");
    let tensors = armada_nets::sac::snapshot(&vars).expect("snapshot");
    let bytes = armada_nets::checkpoint::to_bytes(&tensors).expect("serialise");
    std::fs::write(path, bytes).expect("write the weights");
}

#[test]
fn the_python_package_passes_its_tests() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let weights = dir.path().join("detector.safetensors");
    untrained_detector_weights(&weights);
    armada_tests::pytest(
        "armada, gymnasium, pytest, stable_baselines3",
        "target/ci-venv/bin/pip install pytest stable-baselines3 ./actor/python",
        "actor/python/tests",
        &[("ARMADA_DETECTOR_WEIGHTS", &weights)],
    );
}
