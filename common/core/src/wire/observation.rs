//! Compact observations: u8 colour, u16 depth in 0.1 mm, optional lz4.
//!
//! An observation is encoded once by the actor and then kept in that form: the replay
//! stores the blobs as they arrived and returns them in sample replies; only the
//! learner expands them.

use serde::{Deserialize, Serialize};
use serde_bytes::ByteBuf;

/// Depth quantum on the wire: 0.1 mm (so u16 covers 0–6.5535 m).
pub const DEPTH_UNIT_M: f32 = 1e-4;
/// The packed depth of a cell no camera pixel sees (a depth shadow): [`HeightmapObs::depth_m`]
/// reads it as 0 (docs/reference.md §2's valid heightmap), [`HeightmapObs::seen_depth_m`]
/// as NaN. Data packed before this read 0 there and count as seen.
pub const DEPTH_UNSEEN: u16 = u16::MAX;
/// docs/reference.md §2's valid heightmap of a depth map read with
/// [`HeightmapObs::seen_depth_m`]: unseen (non-finite) cells read as 0, as
/// [`HeightmapObs::depth_m`] reads them.
pub fn valid_depth(seen_m: &[f32]) -> Vec<f32> {
    seen_m
        .iter()
        .map(|&v| if v.is_finite() { v } else { 0.0 })
        .collect()
}

/// Largest image side accepted on the wire.
pub const MAX_SIDE: u16 = 4096;
/// Dimension of the pick-place state vector (seed 001).
pub const PICK_PLACE_STATE_DIM: usize = 26;

/// Most an lz4 block can expand (the format's bound; see `Blob::check`).
pub const MAX_LZ4_RATIO: usize = 255;

/// How a blob's bytes are coded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Codec {
    Raw,
    Lz4,
}

/// A byte array that may be lz4-compressed; `raw_len` is the expanded size.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Blob {
    pub codec: Codec,
    pub raw_len: u32,
    pub data: ByteBuf,
}

impl Blob {
    /// Wraps `raw`, compressing it when `compress` is set and it pays off.
    pub fn new(raw: &[u8], compress: bool) -> Self {
        if compress {
            let packed = lz4_flex::compress(raw);
            if packed.len() < raw.len() {
                return Self {
                    codec: Codec::Lz4,
                    raw_len: raw.len() as u32,
                    data: ByteBuf::from(packed),
                };
            }
        }
        Self {
            codec: Codec::Raw,
            raw_len: raw.len() as u32,
            data: ByteBuf::from(raw.to_vec()),
        }
    }

    /// The expanded bytes; refuses data that does not expand to exactly `raw_len`.
    pub fn expand(&self) -> Result<Vec<u8>, String> {
        match self.codec {
            Codec::Raw => {
                if self.data.len() != self.raw_len as usize {
                    return Err(format!(
                        "raw blob holds {} bytes, header says {}",
                        self.data.len(),
                        self.raw_len
                    ));
                }
                Ok(self.data.to_vec())
            }
            Codec::Lz4 => {
                if self.raw_len as usize > self.data.len().saturating_mul(MAX_LZ4_RATIO) + 64 {
                    return Err(format!(
                        "lz4 blob of {} bytes cannot expand to {}",
                        self.data.len(),
                        self.raw_len
                    ));
                }
                let out = lz4_flex::decompress(&self.data, self.raw_len as usize)
                    .map_err(|e| format!("lz4: {e}"))?;
                if out.len() != self.raw_len as usize {
                    return Err(format!(
                        "lz4 blob expands to {} bytes, header says {}",
                        out.len(),
                        self.raw_len
                    ));
                }
                Ok(out)
            }
        }
    }

    /// Bytes on the wire.
    pub fn stored_len(&self) -> usize {
        self.data.len()
    }

    fn check(&self, expected_raw: usize, what: &str) -> Result<(), String> {
        if self.raw_len as usize != expected_raw {
            return Err(format!(
                "{what}: {} bytes, expected {expected_raw}",
                self.raw_len
            ));
        }
        if self.codec == Codec::Raw && self.data.len() != expected_raw {
            return Err(format!("{what}: raw data of {} bytes", self.data.len()));
        }
        // An lz4 block expands by at most 255× (a 15-bit run per 255-byte length
        // byte, plus a short header); anything claiming more is not lz4, and is refused
        // here, before `expand` allocates `raw_len` bytes for it.
        if self.codec == Codec::Lz4
            && (self.data.is_empty()
                || self.data.len() > expected_raw + 16
                || expected_raw > self.data.len().saturating_mul(MAX_LZ4_RATIO) + 64)
        {
            return Err(format!(
                "{what}: implausible lz4 size {} for {expected_raw} bytes",
                self.data.len()
            ));
        }
        Ok(())
    }
}

/// Push-grasp observation: colour and depth heightmaps (docs/reference.md §2), rows index y.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeightmapObs {
    pub height: u16,
    pub width: u16,
    /// `height × width × 3` u8 RGB.
    pub colour: Blob,
    /// `height × width` little-endian u16, metres above z_min in units of 0.1 mm.
    pub depth: Blob,
}

impl HeightmapObs {
    /// Packs heightmaps; depth in metres is clamped to the u16 range and rounded, a
    /// non-finite depth (an unseen cell) packs as [`DEPTH_UNSEEN`].
    pub fn pack(height: u16, width: u16, colour: &[u8], depth_m: &[f32], compress: bool) -> Self {
        assert_eq!(colour.len(), height as usize * width as usize * 3);
        assert_eq!(depth_m.len(), height as usize * width as usize);
        let mut depth = Vec::with_capacity(depth_m.len() * 2);
        for &d in depth_m {
            let q = if d.is_finite() {
                (d / DEPTH_UNIT_M)
                    .round()
                    .clamp(0.0, (DEPTH_UNSEEN - 1) as f32) as u16
            } else {
                DEPTH_UNSEEN
            };
            depth.extend_from_slice(&q.to_le_bytes());
        }
        Self {
            height,
            width,
            colour: Blob::new(colour, compress),
            depth: Blob::new(&depth, compress),
        }
    }

    /// The colour heightmap, `H × W × 3`.
    pub fn colour(&self) -> Result<Vec<u8>, String> {
        self.colour.expand()
    }

    /// The depth heightmap in metres, `H × W`.
    pub fn depth_m(&self) -> Result<Vec<f32>, String> {
        self.decode_depth(0.0)
    }

    /// The same with NaN where no camera pixel sees the cell (for the action mask).
    pub fn seen_depth_m(&self) -> Result<Vec<f32>, String> {
        self.decode_depth(f32::NAN)
    }

    fn decode_depth(&self, unseen: f32) -> Result<Vec<f32>, String> {
        let raw = self.depth.expand()?;
        Ok(raw
            .chunks_exact(2)
            .map(|b| match u16::from_le_bytes([b[0], b[1]]) {
                DEPTH_UNSEEN => unseen,
                q => q as f32 * DEPTH_UNIT_M,
            })
            .collect())
    }

    fn validate(&self) -> Result<(), String> {
        if self.height == 0 || self.width == 0 || self.height > MAX_SIDE || self.width > MAX_SIDE {
            return Err(format!("heightmap size {}x{}", self.height, self.width));
        }
        let n = self.height as usize * self.width as usize;
        self.colour.check(n * 3, "colour heightmap")?;
        self.depth.check(n * 2, "depth heightmap")
    }
}

/// Pick-place observation: the policy's RGB image and the 26-d state vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageStateObs {
    /// Side of the square image (64 by default).
    pub side: u16,
    /// `side × side × 3` u8 RGB.
    pub rgb: Blob,
    /// The state vector (layout documented by the pick-place environment).
    pub state: Vec<f32>,
}

impl ImageStateObs {
    pub fn pack(side: u16, rgb: &[u8], state: &[f32], compress: bool) -> Self {
        assert_eq!(rgb.len(), side as usize * side as usize * 3);
        Self {
            side,
            rgb: Blob::new(rgb, compress),
            state: state.to_vec(),
        }
    }

    fn validate(&self) -> Result<(), String> {
        if self.side == 0 || self.side > MAX_SIDE {
            return Err(format!("image side {}", self.side));
        }
        let n = self.side as usize * self.side as usize * 3;
        self.rgb.check(n, "policy image")?;
        if self.state.len() != PICK_PLACE_STATE_DIM {
            return Err(format!(
                "state has {} entries, expected {PICK_PLACE_STATE_DIM}",
                self.state.len()
            ));
        }
        if self.state.iter().any(|v| !v.is_finite()) {
            return Err("state holds a non-finite value".into());
        }
        Ok(())
    }
}

/// An observation of either task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Observation {
    PushGrasp(HeightmapObs),
    PickPlace(ImageStateObs),
}

impl Observation {
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Observation::PushGrasp(o) => o.validate(),
            Observation::PickPlace(o) => o.validate(),
        }
    }

    /// Bytes held (compressed), for `armada_replay_bytes`.
    pub fn stored_len(&self) -> usize {
        match self {
            Observation::PushGrasp(o) => o.colour.stored_len() + o.depth.stored_len() + 4,
            Observation::PickPlace(o) => o.rgb.stored_len() + o.state.len() * 4 + 2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heightmap_round_trip_quantises_to_a_tenth_of_a_millimetre() {
        let (h, w) = (8u16, 5u16);
        let colour: Vec<u8> = (0..h as usize * w as usize * 3).map(|i| i as u8).collect();
        let depth: Vec<f32> = (0..h as usize * w as usize)
            .map(|i| i as f32 * 0.00123)
            .collect();
        for compress in [false, true] {
            let o = HeightmapObs::pack(h, w, &colour, &depth, compress);
            o.validate().unwrap();
            assert_eq!(o.colour().unwrap(), colour);
            for (a, b) in o.depth_m().unwrap().iter().zip(&depth) {
                assert!((a - b).abs() <= DEPTH_UNIT_M / 2.0 + 1e-7, "{a} vs {b}");
            }
        }
    }

    /// A cell no camera pixel sees (NaN) packs as unseen: 0 for the network, NaN for
    /// the action mask; the largest real depths stay below the marker.
    #[test]
    fn unseen_cells_read_as_zero_or_nan() {
        let depth = [0.02, f32::NAN, 1e6, f32::INFINITY];
        let o = HeightmapObs::pack(2, 2, &[0; 12], &depth, false);
        let valid = o.depth_m().unwrap();
        assert!((valid[0] - 0.02).abs() < DEPTH_UNIT_M && valid[1] == 0.0 && valid[3] == 0.0);
        let seen = o.seen_depth_m().unwrap();
        assert!((seen[0] - 0.02).abs() < DEPTH_UNIT_M && seen[1].is_nan() && seen[3].is_nan());
        assert_eq!(seen[2], (DEPTH_UNSEEN - 1) as f32 * DEPTH_UNIT_M);
        assert_eq!(valid_depth(&seen), valid);
    }

    #[test]
    fn lz4_shrinks_flat_maps() {
        let colour = vec![0u8; 224 * 224 * 3];
        let depth = vec![0.0f32; 224 * 224];
        let o = HeightmapObs::pack(224, 224, &colour, &depth, true);
        assert_eq!(o.colour.codec, Codec::Lz4);
        assert!(o.colour.stored_len() < 2000);
    }

    #[test]
    fn lying_blobs_are_refused() {
        let mut b = Blob::new(&[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12], true);
        b.raw_len = 10_000;
        assert!(b.expand().is_err());
        let raw = Blob {
            codec: Codec::Raw,
            raw_len: 3,
            data: ByteBuf::from(vec![1, 2]),
        };
        assert!(raw.expand().is_err());
    }
}
