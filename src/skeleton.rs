//! The result of synthesis: the solved joints (geometry in the segments' frames), the motion
//! of every frame, and the fit statistics. Joints are stored parents before children in the
//! order of the [`Topology`].

use crate::frame_set::FrameSet;
use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};

/// The geometry of a joint, fixed over the capture.
#[derive(Debug, Clone, PartialEq)]
pub enum JointKind {
    /// A ball joint; its point is the centre.
    Spherical,
    /// A hinge about `axis_in_parent` (in the parent segment's frame, unit length), which is
    /// `axis_in_child` in the child segment's frame.
    Revolute {
        axis_in_parent: Vector3<f64>,
        axis_in_child: Vector3<f64>,
        /// The child's rotation relative to the parent, in the parent's frame, at angle zero:
        /// the relative rotation at angle θ is `Rot(axis_in_parent, θ) · zero_rotation`.
        zero_rotation: UnitQuaternion<f64>,
    },
    /// No motion: the child keeps `rotation` relative to the parent (in the parent's frame) in
    /// every frame; its point is the child's origin.
    Fixed { rotation: UnitQuaternion<f64> },
    /// Six degrees of freedom: the child's whole pose relative to the parent is free in every
    /// frame ([`SolvedJoint::relative_rotations`] and [`SolvedJoint::relative_translations`]);
    /// its point is the child's origin.
    Free,
}

/// Why a joint got its type when the type was synthesized from the motion (`--topology auto`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TypeChoice {
    /// RMS over the frames of the child's rotation relative to the parent, from its mean, in
    /// degrees: at most `tolerance_deg` makes the joint fixed.
    pub rotation_rms_deg: f64,
    /// RMS over the frames of the rotation the best single hinge leaves unexplained, in
    /// degrees: at most `tolerance_deg` makes the joint revolute.
    pub off_axis_rms_deg: f64,
    /// The tolerance both are held to, in degrees (from the estimated noise, or given).
    pub tolerance_deg: f64,
}

/// One solved joint: its geometry, its motion over all frames and how well it fits.
#[derive(Debug, Clone)]
pub struct SolvedJoint {
    pub name: String,
    /// Index of the parent segment in [`Topology::segments`].
    pub parent: usize,
    /// Index of the child segment.
    pub child: usize,
    pub chain: String,
    pub kind: JointKind,
    /// The joint point in the parent segment's frame, in metres.
    pub center_in_parent: Vector3<f64>,
    /// The joint point in the child segment's frame, in metres.
    pub center_in_child: Vector3<f64>,
    /// RMS over the frames of the distance between the joint point carried by the measured
    /// parent and by the measured child pose, in metres.
    pub residual_rms_m: f64,
    /// Spherical and free joints only (empty for the others, see
    /// [`SolvedJoint::relative_rotation`]): per frame, the child's rotation relative to the
    /// parent in the parent's frame (absolute, not relative to the reference frame).
    pub relative_rotations: Vec<UnitQuaternion<f64>>,
    /// Free joints only (empty for the others): per frame, the child's origin in the parent's
    /// frame, in metres (absolute; `center_in_parent` is the reference frame's).
    pub relative_translations: Vec<Vector3<f64>>,
    /// Revolute joints only: per frame, the absolute hinge angle in radians.
    pub hinge_angles: Vec<f64>,
    /// Where the type was synthesized from the motion: the figures it was chosen by.
    pub type_choice: Option<TypeChoice>,
}

impl SolvedJoint {
    /// The joint type.
    pub fn joint_type(&self) -> JointType {
        match self.kind {
            JointKind::Spherical => JointType::Spherical,
            JointKind::Revolute { .. } => JointType::Revolute,
            JointKind::Fixed { .. } => JointType::Fixed,
            JointKind::Free => JointType::Free,
        }
    }

    /// The child's rotation relative to the parent, in the parent's frame, at `frame`: for a
    /// revolute joint the rotation by its hinge angle about the axis composed with
    /// `zero_rotation`, for a fixed joint its one rotation.
    pub fn relative_rotation(&self, frame: usize) -> UnitQuaternion<f64> {
        match &self.kind {
            JointKind::Spherical | JointKind::Free => self.relative_rotations[frame],
            JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                UnitQuaternion::from_axis_angle(&Unit::new_unchecked(*axis_in_parent), self.hinge_angles[frame])
                    * zero_rotation
            }
            JointKind::Fixed { rotation } => *rotation,
        }
    }

    /// The child's pose in the parent's frame at `frame`.
    pub fn relative_pose(&self, frame: usize) -> Isometry3<f64> {
        let q = self.relative_rotation(frame);
        Isometry3::from_parts((self.point_in_parent(frame) - q * self.center_in_child).into(), q)
    }

    /// The joint point in the parent's frame at `frame`, in metres: `center_in_parent`, or for
    /// a free joint the child's origin in that frame.
    pub fn point_in_parent(&self, frame: usize) -> Vector3<f64> {
        match self.kind {
            JointKind::Free => self.relative_translations[frame],
            _ => self.center_in_parent,
        }
    }
}

/// A chain's end: a point fixed in its last segment.
#[derive(Debug, Clone)]
pub struct SolvedEnd {
    pub segment: usize,
    pub chain: String,
    /// In the segment's frame, in metres.
    pub point_in_segment: Vector3<f64>,
}

impl SolvedEnd {
    /// The chain ends of `topo`: each chain's last segment with its end point (SPEC: the
    /// segment's origin unless the topology gives one).
    pub fn of_topology(topo: &Topology) -> Vec<SolvedEnd> {
        topo.chains
            .iter()
            .map(|c| SolvedEnd {
                segment: c.end_segment,
                chain: c.name.clone(),
                point_in_segment: topo.end_points[c.end_segment],
            })
            .collect()
    }
}

/// Residuals between the solved skeleton's segment poses and the measured ones.
#[derive(Debug, Clone, Default)]
pub struct SegmentFit {
    /// RMS distance of the segment origin, in metres.
    pub position_rms_m: f64,
    /// RMS orientation difference, in degrees.
    pub orientation_rms_deg: f64,
    /// Samples that entered these figures.
    pub samples: usize,
    /// Samples treated as outliers (left out of the fit and of these figures).
    pub outliers: usize,
}

/// The solved skeleton and its motion.
#[derive(Debug, Clone)]
pub struct Skeleton {
    pub topology: Topology,
    pub frame_rate: f64,
    pub frame_count: usize,
    pub reference_frame: usize,
    pub joints: Vec<SolvedJoint>,
    pub ends: Vec<SolvedEnd>,
    /// The root segment's solved pose in every frame (`None` where the frame could not be solved).
    pub root_poses: Vec<Option<Isometry3<f64>>>,
    /// Per segment (topology order), the overall fit.
    pub segment_fit: Vec<SegmentFit>,
    pub warnings: Vec<Warning>,
    /// What reading the input established (a BVH's units and joint mapping, say).
    pub notes: Vec<String>,
    /// For a humanoid capture, the segment that plays each `human-pelvis` segment.
    pub roles: std::collections::BTreeMap<String, String>,
    /// For several characters in one capture: each one's first segment and roles (`roles`
    /// holds the first one's); empty otherwise.
    pub characters: Vec<crate::capture::Character>,
    /// Segment names that differ from the input's own joint names: segment → input name.
    pub source_names: std::collections::BTreeMap<String, String>,
    /// Per-frame figures of the fit, for the fit plot; empty unless the solve asked for them.
    pub diagnostics: Diagnostics,
}

/// What a warning is about, so that the summary can gather warnings of one kind in a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum WarningKind {
    /// A joint never moved: placed at its child's origin.
    Still,
    /// Too few frames to fit a joint: placed at its child's origin.
    TooFewFrames,
    /// A hinge's captured motion also turns about other axes.
    OffHinge,
    /// A spherical centre is poorly determined.
    LooseCentre,
    /// A revolute axis is poorly determined.
    LooseAxis,
    /// Samples of a segment were left out as outliers.
    Outliers,
    /// A segment was not measured in some frames (gaps filled).
    Gaps,
    /// Nothing of a part beyond a free joint (or of the root's part) was measured in some
    /// frames: its pose there is interpolated.
    PartGaps,
    /// Frames that could not be solved at all.
    Unsolved,
    /// Anything else.
    Other,
}

/// One thing a user should know about the solve: the full sentence for the report, and its
/// subject and figure for a grouped line in the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    pub kind: WarningKind,
    /// The joint or segment it is about (empty where it is about the whole capture).
    pub subject: String,
    /// The figure that goes with the subject in a grouped line, e.g. `3.4°` or `12 frames`.
    pub figure: String,
    /// The whole sentence, as the report's `warnings` hold it.
    pub text: String,
}

impl Warning {
    pub fn new(kind: WarningKind, subject: &str, figure: impl Into<String>, text: impl Into<String>) -> Self {
        Warning { kind, subject: subject.to_owned(), figure: figure.into(), text: text.into() }
    }
}

impl std::ops::Deref for Warning {
    type Target = str;
    fn deref(&self) -> &str {
        &self.text
    }
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// Points per line of the fit plot at most: a longer capture's per-frame figures are kept as
/// the peak of each bin of consecutive frames, which is all a picture of it can show.
pub const PLOT_POINTS: usize = 600;

/// Figures of a solve for the fit plot, at the plot's resolution. Every outer vector is empty
/// when the solve did not ask for them.
#[derive(Debug, Clone, Default)]
pub struct Diagnostics {
    /// Consecutive frames per bin of the series below ([`Diagnostics::frames_per_bin`]).
    pub frames_per_bin: usize,
    /// Per joint, per bin: the largest distance between the joint point carried by the
    /// measured parent and by the measured child pose, in metres; `None` where no frame of the
    /// bin has both measured.
    pub joint_residual_m: Vec<Vec<Option<f32>>>,
    /// Per joint (empty for a spherical or fixed joint), per bin: the largest angle by which
    /// the measured relative rotation turns off the hinge axis, in degrees; `None` where no
    /// frame of the bin has both segments measured.
    pub off_axis_deg: Vec<Vec<Option<f32>>>,
    /// Per segment: the frames whose sample was left out as an outlier.
    pub outlier: Vec<FrameSet>,
    /// Per segment: the frames where the segment was not measured.
    pub missing: Vec<FrameSet>,
}

impl Diagnostics {
    /// True when the solve kept no figures.
    pub fn is_empty(&self) -> bool {
        self.joint_residual_m.is_empty()
    }

    /// Frames per bin of a capture of `frames` frames: one, or as many as keep a line to
    /// [`PLOT_POINTS`] points.
    pub fn frames_per_bin(frames: usize) -> usize {
        frames.div_ceil(PLOT_POINTS).max(1)
    }

    /// The largest finite value in each bin of [`Diagnostics::frames_per_bin`]`(frames)`
    /// consecutive values of `values` (one per frame), `None` for a bin without one.
    pub fn peaks(values: impl Iterator<Item = Option<f32>>, frames: usize) -> Vec<Option<f32>> {
        let per_bin = Self::frames_per_bin(frames);
        let mut out = Vec::with_capacity(frames.div_ceil(per_bin));
        for (f, v) in values.enumerate() {
            if f % per_bin == 0 {
                out.push(None);
            }
            if let (Some(v), Some(peak)) = (v.filter(|v| v.is_finite()), out.last_mut()) {
                *peak = Some(peak.map_or(v, |p: f32| p.max(v)));
            }
        }
        out
    }
}

impl Skeleton {
    /// The fit over all segments and frames: position RMS in metres and orientation RMS in
    /// degrees, each sample weighted alike.
    pub fn overall_fit(&self) -> (f64, f64) {
        let (mut pos2, mut rot2, mut n) = (0.0, 0.0, 0usize);
        for f in &self.segment_fit {
            pos2 += f.position_rms_m.powi(2) * f.samples as f64;
            rot2 += f.orientation_rms_deg.powi(2) * f.samples as f64;
            n += f.samples;
        }
        if n == 0 { (0.0, 0.0) } else { ((pos2 / n as f64).sqrt(), (rot2 / n as f64).sqrt()) }
    }

    /// The world poses of the segments `wanted` in every frame (`None` where the frame is
    /// unsolved): the products of [`segment_poses`](Self::segment_poses), taken only along the
    /// joints that lead to them. Reads the joints alone (a tree: one segment more than joints).
    pub fn poses_of(&self, wanted: &[usize]) -> Vec<Vec<Option<Isometry3<f64>>>> {
        let ns = self.joints.len() + 1;
        let mut into = vec![None; ns];
        for (j, joint) in self.joints.iter().enumerate() {
            into[joint.child] = Some(j);
        }
        let mut on_way = vec![false; ns];
        for &w in wanted {
            let mut at = w;
            while !on_way[at] {
                on_way[at] = true;
                match into[at] {
                    Some(j) => at = self.joints[j].parent,
                    None => break,
                }
            }
        }
        let way: Vec<&SolvedJoint> = self.joints.iter().filter(|j| on_way[j.child]).collect();
        let mut out: Vec<Vec<Option<Isometry3<f64>>>> =
            wanted.iter().map(|_| Vec::with_capacity(self.frame_count)).collect();
        let mut poses = vec![Isometry3::identity(); ns];
        for f in 0..self.frame_count {
            let root = self.root_poses[f];
            if let Some(root) = root {
                poses[0] = root;
                for j in &way {
                    poses[j.child] = poses[j.parent] * j.relative_pose(f);
                }
            }
            for (o, &w) in out.iter_mut().zip(wanted) {
                o.push(root.map(|_| poses[w]));
            }
        }
        out
    }

    /// World poses of every segment at `frame` (topology order), by forward kinematics from the
    /// root pose and the joints' relative rotations; `None` where the frame is unsolved.
    pub fn segment_poses(&self, frame: usize) -> Option<Vec<Isometry3<f64>>> {
        let root = self.root_poses[frame]?;
        let mut poses = vec![root; self.topology.segments.len()];
        for j in &self.joints {
            poses[j.child] = poses[j.parent] * j.relative_pose(frame);
        }
        Some(poses)
    }

    /// The world position of every joint point at `frame`.
    pub fn joint_positions(&self, frame: usize) -> Option<Vec<Point3<f64>>> {
        let poses = self.segment_poses(frame)?;
        Some(self.joints.iter().map(|j| poses[j.parent] * Point3::from(j.point_in_parent(frame))).collect())
    }

    /// The revolute angle of `joint` at `frame` relative to the reference frame, in radians
    /// (continuous over the capture, not wrapped).
    pub fn angle_from_reference(&self, joint: usize, frame: usize) -> f64 {
        let a = &self.joints[joint].hinge_angles;
        a[frame] - a[self.reference_frame]
    }

    /// The free joint `joint`'s translation at `frame` relative to the reference frame, in the
    /// parent's frame, in metres: where its point is from where it was at the reference frame.
    pub fn translation_from_reference(&self, joint: usize, frame: usize) -> Vector3<f64> {
        let j = &self.joints[joint];
        j.point_in_parent(frame) - j.point_in_parent(self.reference_frame)
    }

    /// The spherical rotation of `joint` at `frame` relative to the reference frame, in the
    /// parent's frame: `R(frame) · R(reference)⁻¹`.
    pub fn rotation_from_reference(&self, joint: usize, frame: usize) -> UnitQuaternion<f64> {
        let j = &self.joints[joint];
        j.relative_rotation(frame) * j.relative_rotation(self.reference_frame).inverse()
    }
}

/// An angle in radians brought into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

#[cfg(test)]
mod tests {
    use crate::generate::{GenerateOptions, generate};
    use crate::topology::Topology;

    /// `poses_of` gives the very poses `segment_poses` does, frame by frame, for any segments
    /// (the root, one deep in a chain, two of one chain), and `None` where a frame is unsolved.
    #[test]
    fn poses_of_some_segments_are_those_of_all() {
        let topo = Topology::human();
        let mut sk = generate(&topo, &GenerateOptions { frames: 20, ..Default::default() }).truth;
        sk.root_poses[7] = None;
        let last = topo.segments.len() - 1;
        let wanted = [last, 0, topo.joints[topo.parent_joint[last].unwrap()].parent];
        let got = sk.poses_of(&wanted);
        assert_eq!(got.len(), wanted.len());
        for f in 0..sk.frame_count {
            let all = sk.segment_poses(f);
            for (k, &w) in wanted.iter().enumerate() {
                assert_eq!(got[k][f], all.as_ref().map(|a| a[w]), "segment {w}, frame {f}");
            }
        }
        assert!(got.iter().all(|p| p[7].is_none()));
    }
}
