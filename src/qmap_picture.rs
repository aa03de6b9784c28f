//! The reference's visualisation of a decision: the colour heightmap with the push and
//! grasp Q maps (maximum over rotations) overlaid as heat maps, and the chosen action
//! drawn — a push arrow along (cos θ, sin θ), or the grasp jaws closing along it.

use anyhow::Context;
use armada_actor::policy::Choice;
use armada_core::wire::Primitive;
use armada_nets::QMaps;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use std::path::Path;

const SCALE: usize = 2;
const HEADER: usize = 46;

/// What to draw besides the maps.
pub struct Decision<'a> {
    pub choice: &'a Choice,
    /// Push length and gripper opening in heightmap pixels.
    pub push_px: f64,
    pub jaw_px: f64,
    pub caption: String,
}

pub fn draw(
    path: &Path,
    colour: &[u8],
    rows: usize,
    cols: usize,
    maps: &QMaps,
    d: &Decision,
) -> anyhow::Result<()> {
    let (pw, ph) = (cols * SCALE, rows * SCALE);
    let (w, h) = (2 * pw + 8, ph + HEADER);
    let mut buf = vec![255u8; w * h * 3];
    let per = |map: &[f32]| -> Vec<f32> {
        (0..rows * cols)
            .map(|i| {
                (0..maps.rotations)
                    .map(|k| map[k * rows * cols + i])
                    .fold(f32::NEG_INFINITY, f32::max)
            })
            .collect()
    };
    let (pm, gm) = (per(&maps.push), per(&maps.grasp));
    let finite = |v: &f32| v.is_finite();
    let lo = pm
        .iter()
        .chain(&gm)
        .copied()
        .filter(finite)
        .fold(f32::INFINITY, f32::min);
    let hi = pm
        .iter()
        .chain(&gm)
        .copied()
        .filter(finite)
        .fold(f32::NEG_INFINITY, f32::max);
    for (panel, m) in [pm, gm].iter().enumerate() {
        let x0 = panel * (pw + 8);
        for y in 0..ph {
            for x in 0..pw {
                let i = (y / SCALE) * cols + x / SCALE;
                let q = if m[i].is_finite() { m[i] } else { lo };
                let heat = ViridisRGB::get_color_normalized(q, lo, hi.max(lo + 1e-6));
                let o = ((y + HEADER) * w + x0 + x) * 3;
                for (c, hc) in [heat.0, heat.1, heat.2].into_iter().enumerate() {
                    buf[o + c] = ((colour[i * 3 + c] as u16 + hc as u16) / 2) as u8;
                }
            }
        }
    }
    {
        crate::plots::register_font();
        let root = BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
        let text = ("sans-serif", 15).into_font().color(&BLACK);
        let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("{e}");
        root.draw(&Text::new(d.caption.clone(), (4, 4), text.clone()))
            .map_err(err)?;
        root.draw(&Text::new(
            "push Q (max over rotations)".to_string(),
            (4, 24),
            text.clone(),
        ))
        .map_err(err)?;
        root.draw(&Text::new(
            format!("grasp Q (colour range {lo:.3} … {hi:.3})"),
            ((pw + 12) as i32, 24),
            text,
        ))
        .map_err(err)?;
        let c = d.choice;
        let th = c.rotation as f64 * std::f64::consts::TAU / maps.rotations as f64;
        let (dx, dy) = (th.cos(), th.sin());
        let panel = if c.primitive == Primitive::Push {
            0
        } else {
            pw + 8
        };
        let px = |col: f64, row: f64| -> (i32, i32) {
            (
                (panel as f64 + (col + 0.5) * SCALE as f64) as i32,
                (HEADER as f64 + (row + 0.5) * SCALE as f64) as i32,
            )
        };
        let (r, q) = (c.row as f64, c.col as f64);
        let style = RED.stroke_width(3);
        match c.primitive {
            Primitive::Push => {
                let (er, eq) = (r + d.push_px * dy, q + d.push_px * dx);
                root.draw(&PathElement::new(vec![px(q, r), px(eq, er)], style))
                    .map_err(err)?;
                // Arrow head.
                for s in [-1.0f64, 1.0] {
                    let a = th + std::f64::consts::PI + s * 0.5;
                    let tip = (eq + 8.0 * a.cos(), er + 8.0 * a.sin());
                    root.draw(&PathElement::new(vec![px(eq, er), px(tip.0, tip.1)], style))
                        .map_err(err)?;
                }
            }
            Primitive::Grasp => {
                // Two jaws at ± half the opening along d, each drawn across d.
                let half = d.jaw_px / 2.0;
                let (nx, ny) = (-dy, dx);
                for s in [-1.0, 1.0] {
                    let (cq, cr) = (q + s * half * dx, r + s * half * dy);
                    root.draw(&PathElement::new(
                        vec![
                            px(cq - 6.0 * nx, cr - 6.0 * ny),
                            px(cq + 6.0 * nx, cr + 6.0 * ny),
                        ],
                        style,
                    ))
                    .map_err(err)?;
                }
                root.draw(&Circle::new(px(q, r), 3, RED.filled()))
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    image::save_buffer(path, &buf, w as u32, h as u32, image::ColorType::Rgb8)
        .with_context(|| format!("cannot write {}", path.display()))
}
