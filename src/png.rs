//! Raw frames written as PNG files (`armada sim snapshot`, `armada sim dataset`).

use anyhow::Context;
use image::{ImageBuffer, Luma, Rgb};
use std::path::Path;

/// Writes `data` (`w × h` RGB, row-major) to `dir/name` as a PNG.
pub(crate) fn save_rgb(dir: &Path, name: &str, w: u32, h: u32, data: &[u8]) -> anyhow::Result<()> {
    let img: ImageBuffer<Rgb<u8>, _> =
        ImageBuffer::from_raw(w, h, data.to_vec()).context("image size mismatch")?;
    let p = dir.join(name);
    img.save(&p)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// Writes `data` (`w × h` 16-bit grey, row-major) to `dir/name` as a PNG.
pub(crate) fn save_gray16(
    dir: &Path,
    name: &str,
    w: u32,
    h: u32,
    data: &[u16],
) -> anyhow::Result<()> {
    let img: ImageBuffer<Luma<u16>, _> =
        ImageBuffer::from_raw(w, h, data.to_vec()).context("image size mismatch")?;
    let p = dir.join(name);
    img.save(&p)
        .with_context(|| format!("cannot write {}", p.display()))
}
