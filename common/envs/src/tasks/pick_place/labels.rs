//! Auto-labels for object detection: every object seen in a rendered frame, its box
//! from the renderer's object ids and the image point of its top-face centre from the
//! simulator's pose, written as a YOLO pose label line (class, box, one keypoint).

use super::perception::ObjectEstimate;
use crate::sim::camera::{Camera, RgbdFrame};
use crate::sim::scene::Scene;
use rapier3d::prelude::Vector;

/// Objects with fewer visible pixels than this get no label (a sliver at the image edge
/// or behind the arm is not a detection anyone can make).
pub const MIN_LABEL_PIXELS: usize = 12;

/// Whether a keypoint can be seen (YOLO pose visibility flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeypointVisibility {
    /// Outside the image (0).
    Outside = 0,
    /// In the image but behind something else (1).
    Occluded = 1,
    /// The pixel sees the object (2).
    Visible = 2,
}

/// One object in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectLabel {
    pub id: u32,
    /// Pixel box of the visible pixels, [u0, v0, u1, v1) (exclusive maxima).
    pub bbox: [u32; 4],
    pub pixels: usize,
    /// Image point of the top-face centre, pixels.
    pub keypoint: [f32; 2],
    pub visibility: KeypointVisibility,
}

/// The labels of `frame`, rendered by `camera` from `scene`, in object-id order.
pub fn labels(frame: &RgbdFrame, camera: &Camera, scene: &Scene) -> Vec<ObjectLabel> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    // One pass over the ids: each object's visible box and pixel count.
    let mut seen: std::collections::BTreeMap<u32, ([u32; 4], usize)> = Default::default();
    for v in 0..h {
        for u in 0..w {
            let id = frame.ids[v * w + u];
            if id == 0 {
                continue;
            }
            let (b, n) = seen.entry(id).or_insert(([u32::MAX, u32::MAX, 0, 0], 0));
            *b = [
                b[0].min(u as u32),
                b[1].min(v as u32),
                b[2].max(u as u32 + 1),
                b[3].max(v as u32 + 1),
            ];
            *n += 1;
        }
    }
    let mut out = vec![];
    for o in &scene.objects {
        let Some(&(bbox, pixels)) = seen.get(&o.id) else {
            continue;
        };
        if pixels < MIN_LABEL_PIXELS {
            continue;
        }
        let Some(truth) = ObjectEstimate::ground_truth(scene, o.id) else {
            continue;
        };
        let top = truth.centre + nalgebra::Vector3::new(0.0, 0.0, truth.half_height);
        let Some((ku, kv)) = camera.project(Vector::new(top.x as f32, top.y as f32, top.z as f32))
        else {
            continue;
        };
        let visibility = if ku < 0.0 || kv < 0.0 || ku >= w as f32 || kv >= h as f32 {
            KeypointVisibility::Outside
        } else if frame.ids[kv as usize * w + ku as usize] == o.id {
            KeypointVisibility::Visible
        } else {
            KeypointVisibility::Occluded
        };
        out.push(ObjectLabel {
            id: o.id,
            bbox,
            pixels,
            keypoint: [ku, kv],
            visibility,
        });
    }
    out
}

/// One YOLO pose label line: `class cx cy w h kx ky visibility`, coordinates divided
/// by the image size (a keypoint outside the image is written as 0 0 0).
pub fn yolo_line(l: &ObjectLabel, width: u32, height: u32) -> String {
    let (wf, hf) = (width as f32, height as f32);
    let [u0, v0, u1, v1] = l.bbox.map(|x| x as f32);
    let (kx, ky) = match l.visibility {
        KeypointVisibility::Outside => (0.0, 0.0),
        _ => (l.keypoint[0] / wf, l.keypoint[1] / hf),
    };
    format!(
        "0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {}",
        (u0 + u1) / 2.0 / wf,
        (v0 + v1) / 2.0 / hf,
        (u1 - u0) / wf,
        (v1 - v0) / hf,
        kx,
        ky,
        l.visibility as u8
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::pick_place::PickPlaceEnv;
    use armada_core::config::{ObjectAppearance, PickPlaceSimConfig};
    use rand::SeedableRng;

    #[test]
    fn every_object_in_view_gets_a_box_around_its_pixels_and_its_top_centre() {
        let cfg = PickPlaceSimConfig {
            num_objects: 4,
            appearance: ObjectAppearance::Textured,
            ..Default::default()
        };
        let mut env = PickPlaceEnv::new(&cfg, 3);
        env.reset(3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for cam in &env.stereo.cameras {
            let frame = cam.render(&env.scene, 0.0, &mut rng);
            let ls = labels(&frame, cam, &env.scene);
            assert_eq!(ls.len(), 4, "{ls:?}");
            for l in &ls {
                let [u0, v0, u1, v1] = l.bbox;
                assert!(u0 < u1 && v0 < v1 && u1 <= frame.width && v1 <= frame.height);
                // The top face is seen from above: its centre lies in the box.
                let [ku, kv] = l.keypoint;
                assert!(
                    (u0 as f32..u1 as f32).contains(&ku) && (v0 as f32..v1 as f32).contains(&kv),
                    "{l:?}"
                );
                assert_eq!(l.visibility, KeypointVisibility::Visible, "{l:?}");
                let line = yolo_line(l, frame.width, frame.height);
                let v: Vec<f32> = line
                    .split(' ')
                    .skip(1)
                    .map(|x| x.parse().unwrap())
                    .collect();
                assert_eq!(v.len(), 7);
                assert!(v[..6].iter().all(|x| (0.0..=1.0).contains(x)), "{line}");
            }
        }
    }

    #[test]
    fn textured_objects_show_both_colours_and_same_colour_ones_one() {
        let render = |appearance| {
            let cfg = PickPlaceSimConfig {
                num_objects: 3,
                appearance,
                randomise_backdrop: false,
                ..Default::default()
            };
            let mut env = PickPlaceEnv::new(&cfg, 5);
            env.reset(5);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let cam = &env.stereo.cameras[0];
            let frame = cam.render(&env.scene, 0.0, &mut rng);
            // Distinct base colours (unshaded) per object, read back from the scene, and
            // the number of distinct rendered colours of the first object's pixels.
            let bases: std::collections::BTreeSet<[u8; 3]> =
                env.scene.objects.iter().map(|o| o.colour).collect();
            let first = env.scene.objects[0].id;
            let mut hue = std::collections::BTreeSet::new();
            for (i, &id) in frame.ids.iter().enumerate() {
                if id == first {
                    let c = &frame.colour[i * 3..i * 3 + 3];
                    // Chromaticity, so shading does not count as a second colour.
                    let s = (c[0] as u32 + c[1] as u32 + c[2] as u32).max(1);
                    hue.insert((c[0] as u32 * 20 / s, c[1] as u32 * 20 / s));
                }
            }
            (bases.len(), hue.len(), env.scene.look)
        };
        let (bases, _, look) = render(ObjectAppearance::SameColour);
        assert_eq!(bases, 1);
        assert_eq!(look, crate::sim::appearance::Look::default());
        let (_, hues, _) = render(ObjectAppearance::Textured);
        assert!(hues >= 2, "{hues} chromaticities on a striped object");
        let (bases, _, _) = render(ObjectAppearance::Distinct);
        assert_eq!(bases, 3);
    }
}
