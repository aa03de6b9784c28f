//! What every evaluation hands back and writes, whatever its task.

use anyhow::Context;
use std::path::Path;

/// A finished evaluation: the object `--json` prints and the summary printed otherwise.
pub struct Evaluated {
    pub json: serde_json::Value,
    pub summary: String,
}

/// Writes one evaluation's `metrics.json` (pretty JSON) and `report.md` into `out`.
pub fn write_report(out: &Path, json: &serde_json::Value, md: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let write = |name: &str, text: &str| {
        std::fs::write(out.join(name), text)
            .with_context(|| format!("cannot write {}", out.join(name).display()))
    };
    write("metrics.json", &serde_json::to_string_pretty(json)?)?;
    write("report.md", md)
}
