//! The Kubernetes deployment (`deploy/k8s/`) validated offline: every manifest against
//! the Kubernetes schemas with `kubernetes-validate --strict` (PyPI; `.ci/run` installs
//! it), and the ConfigMap generated from `deploy/secure/` is up to date, so that a
//! cluster runs exactly the mTLS and access-control configuration the other tests use.
//! Nothing here starts a cluster.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// `kubernetes-validate` on PATH, or in the virtual environment `.ci/run` makes.
fn validator() -> PathBuf {
    let venv = Path::new(ROOT).join("target/ci-venv/bin/kubernetes-validate");
    if venv.exists() {
        return venv;
    }
    let on_path = Command::new("kubernetes-validate")
        .arg("--version")
        .output();
    assert!(
        on_path.is_ok_and(|o| o.status.success()),
        "kubernetes-validate is not installed: `pip install kubernetes-validate` (or run .ci/run)"
    );
    PathBuf::from("kubernetes-validate")
}

fn manifests() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(Path::new(ROOT).join("deploy/k8s"))
        .expect("deploy/k8s")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .filter(|p| !p.ends_with("kustomization.yaml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_manifest_passes_the_kubernetes_schemas() {
    let files = manifests();
    assert!(files.len() >= 5, "manifests: {files:?}");
    let out = Command::new(validator())
        .arg("--strict")
        .args(&files)
        .output()
        .expect("run kubernetes-validate");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    // One "passed" line per resource: namespace, 2 config maps, replay + service,
    // checkpoint claim + learner, actors + service.
    assert_eq!(text.matches(" passed ").count(), 9, "{text}");
}

#[test]
fn the_kustomization_lists_every_manifest() {
    let k = std::fs::read_to_string(Path::new(ROOT).join("deploy/k8s/kustomization.yaml"))
        .expect("kustomization.yaml");
    for f in manifests() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            k.contains(&format!("- {name}")),
            "{name} is not in kustomization.yaml"
        );
    }
}

#[test]
fn the_config_map_is_generated_from_deploy_secure() {
    let out = Command::new("bash")
        .arg(Path::new(ROOT).join("deploy/k8s/make-configmap.sh"))
        .output()
        .expect("run make-configmap.sh");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let committed = std::fs::read_to_string(Path::new(ROOT).join("deploy/k8s/configmap.yaml"))
        .expect("configmap.yaml");
    assert!(
        String::from_utf8_lossy(&out.stdout) == committed,
        "deploy/k8s/configmap.yaml is stale: run deploy/k8s/make-configmap.sh > deploy/k8s/configmap.yaml"
    );
}
