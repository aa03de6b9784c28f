//! The action mask's parameters in heightmap units (the mask itself is
//! `armada_nets::action_mask`); built from the scene by
//! [`super::PushGraspSimConfig::action_mask_params`].

/// Where the open fingers land, in heightmap units (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerCheck {
    /// Inner and outer edge of a finger's footprint from the grasp point along the
    /// jaw axis (cells): opening/2 and opening/2 + finger thickness, widened by the
    /// margin on each side.
    pub along_cells: [f32; 2],
    /// Half the finger's width across the jaw axis, plus the margin (cells).
    pub half_width_cells: f32,
    /// The fingertip's target: surface − `depth_m`, at least `min_tip_m` (metres).
    pub depth_m: f32,
    pub min_tip_m: f32,
    /// A footprint cell may be this much higher than the target (metres).
    pub clearance_m: f32,
    /// The margin included in `along_cells` and `half_width_cells` (cells); grasps that
    /// enclose a hollow object, the last resort before a push-only scene, check the
    /// footprints without it.
    pub margin_cells: f32,
    /// The palm above the fingers (None: not checked).
    pub palm: Option<PalmCheck>,
    /// How steep the faces the closing fingers meet must be (None: not checked).
    pub steep_contact: Option<SteepContact>,
}

/// Each closing finger must meet a face, not a ramp: along the line from the finger's
/// outer edge to the grasp point, the surface first rises `touch_m` above the
/// fingertips' target at some cell; that cell must stand `face_m` above the target (a
/// face from the fingertips up; a lower step may be the edge of a block raised on
/// another, with nothing under it that the heightmap can see), or within `run_cells`
/// after it the surface must climb `rise_m` above that cell (a slope of at least `rise_m / run_cells`; a finger whose
/// footprint overlaps a ramp's low end meets the ramp there). A finger pressing on a
/// slope flatter than the friction cone pushes the block down out of the jaw as it
/// lifts (a wedge's ramp, a prism's 46° faces). The run is a distance along the line
/// (an oblique line's rounded cells step up to √2 apart), and the check reads the 3×3
/// median of the heights, so that a millimetre of depth noise does not decide it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteepContact {
    pub run_cells: f32,
    pub touch_m: f32,
    pub rise_m: f32,
    pub face_m: f32,
    /// Where the finger first touches, the surface's normal (its height gradient) must
    /// lie within this angle of the closing direction (None: not checked).
    pub max_normal_angle_rad: Option<f32>,
}

/// The palm's footprint, in heightmap units: no cell under it may reach the palm's
/// underside, the fingertips' target plus the finger length (a standing long block or a
/// stack beside the grasped block stops the descent there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PalmCheck {
    /// Half the palm's extent along the jaw axis and across it (cells).
    pub half_cells: [f32; 2],
    /// From the fingertips to the palm's underside (metres).
    pub finger_length_m: f32,
}

impl FingerCheck {
    /// The same footprint without its margin.
    pub fn without_margin(&self) -> Self {
        self.with_margin(0.0)
    }

    /// The same footprint grown by `margin_cells` instead of its own margin.
    pub fn with_margin(&self, margin_cells: f32) -> Self {
        let d = margin_cells - self.margin_cells;
        Self {
            along_cells: [(self.along_cells[0] - d).max(0.0), self.along_cells[1] + d],
            half_width_cells: (self.half_width_cells + d).max(0.0),
            margin_cells,
            ..*self
        }
    }
}

/// Grasps of one part of an object (a ring's bar, a cup's wall, a cross's arm), the
/// tier the mask tries when no grasp has room with the full margin and inset: the
/// footprints grow by a smaller margin and the grasp pixel may lie nearer an object's
/// edge, so that a finger fits in a hole or gap narrower than the strict check needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartGrasps {
    /// The finger footprints' margin (cells).
    pub margin_cells: f32,
    /// The grasp pixel's inset (cells, as `grasp_inset_cells`).
    pub inset_cells: usize,
    /// With a [`FaceCheck`], the largest angle between the jaw axis and the nearest face
    /// normal (radians; at most the face check's own): with the smaller margin, the
    /// fingers of an oblique grasp fit beside a packed group's corner and close on its
    /// edges.
    pub max_angle_rad: f32,
    /// Cells higher than the grasp pixel by more than this (metres) still keep the full
    /// margin from the finger footprints (None: the small margin for every cell): the
    /// small margin is for a finger beside the grasped part's own walls, not beside a
    /// taller neighbour, whose top edge the descending finger meets.
    pub taller_step_m: Option<f32>,
}

/// Grasps square to the block faces around the grasp point (the mask's face check,
/// `armada_nets::face_orientation`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceCheck {
    /// Largest angle between the jaw axis and the nearest face normal (radians).
    pub max_angle_rad: f32,
    /// The check applies where the edges in the window agree on one orientation at
    /// least this much (0–1); elsewhere (round objects, mixed clutter) every angle is
    /// allowed.
    pub min_coherence: f32,
    /// Side of the window around the grasp point (cells).
    pub window_cells: usize,
    /// A cell is an edge where the height steps by more than this (metres).
    pub edge_step_m: f32,
}

/// Mask parameters in heightmap units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionMaskParams {
    /// A grasp pixel is higher than this above the table (metres).
    pub grasp_min_height_m: f32,
    /// A grasp pixel has only object cells within this many cells (Chebyshev): it lies
    /// inside an object, not on its edge (0: any object cell).
    pub grasp_inset_cells: usize,
    /// A push pixel is at most this many cells from a cell on an object.
    pub push_radius_cells: usize,
    /// Rotations of the action space (θ_k = k·360°/n).
    pub rotations: usize,
    /// Room for the fingers (None: every cell on an object, at every rotation).
    pub fingers: Option<FingerCheck>,
    /// What the mask allows when no grasp leaves room for the fingers.
    pub blocked: BlockedGrasps,
    /// Pushes must end inside the workspace (None: any push near an object).
    pub push_edge: Option<PushEdge>,
    /// Pushes must run into an object (None: any push near an object).
    pub push_contact: Option<PushContact>,
    /// When no grasp on an object has room, allow grasps at pixels off the objects that
    /// enclose one between the open fingers (a ring or cup grasped across its hole).
    pub enclosing: bool,
    /// When no grasp on an object has room with the full margin and inset, try these
    /// smaller ones before the enclosing grasps and a push-only scene (None: don't).
    pub part_grasps: Option<PartGrasps>,
    /// Grasps square to the faces around the grasp point (None: at every angle).
    pub faces: Option<FaceCheck>,
}

/// Where a push may end, in heightmap units: the push runs `length_cells` along
/// (cos θ, sin θ) from its pixel and must end at least `margin_cells` inside the
/// heightmap (the workspace), so that the block it moves stays inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushEdge {
    pub length_cells: f32,
    pub margin_cells: f32,
    /// Also keep the objects the push drives ahead of it inside (None: only the margin).
    pub chain: Option<PushChain>,
}

/// The objects a push drives: every cell of its path that an object occupies, and the
/// objects touching them ahead of its end, end up packed in front of the fingertip; they
/// must fit between the push's end and the heightmap's edge. Occupied: the maximum over
/// the `window_half_cells` window (the fingertip's width) is above `min_height_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushChain {
    pub window_half_cells: usize,
    pub min_height_m: f32,
}

/// Pushes that run into an object, in heightmap units. The push primitive's closed
/// fingertip starts at the highest cell of the `window_half_cells` window around its
/// pixel plus `clearance_m`, and runs `length_cells` along (cos θ, sin θ) at that
/// height: a push starting on or beside an object rides over it. The mask keeps the
/// pushes whose path (`reach_half_cells` each side of its centre line) meets a cell at
/// least `rise_m` above the fingertip. The fingertip's start is also at least as high as
/// the highest cell under the closed fingers' square of half-side `footprint_half_cells`
/// turned by θ (0: the window alone), where its guarded descent stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushContact {
    pub window_half_cells: usize,
    pub reach_half_cells: usize,
    pub clearance_m: f32,
    pub length_cells: f32,
    pub rise_m: f32,
    pub footprint_half_cells: f32,
}

/// What the action mask allows when the finger check leaves no grasp at all (tight
/// clutter: every block has a neighbour where a finger would land).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockedGrasps {
    /// Push: the policy may only push until a push makes room for a grasp; grasps keep
    /// every cell on an object for policies that never push (`grasp-only`,
    /// `masked-grasp`). Not in docs/reference.md.
    #[default]
    Push,
    /// Grasps anywhere on an object, pushes as usual: the network decides.
    Objects,
}
