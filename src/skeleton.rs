//! The result of synthesis: the solved joints (geometry in the segments' frames), the motion
//! of every frame, and the fit statistics. Joints are stored parents before children in the
//! order of the [`Topology`].

use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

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
    /// Per frame, the child's rotation relative to the parent in the parent's frame (absolute,
    /// not relative to the reference frame). For a revolute joint it is a rotation about the
    /// axis composed with `zero_rotation`.
    pub relative_rotations: Vec<UnitQuaternion<f64>>,
    /// Revolute joints only: per frame, the absolute hinge angle in radians.
    pub hinge_angles: Vec<f64>,
}

impl SolvedJoint {
    /// The joint type.
    pub fn joint_type(&self) -> JointType {
        match self.kind {
            JointKind::Spherical => JointType::Spherical,
            JointKind::Revolute { .. } => JointType::Revolute,
        }
    }

    /// The child's pose in the parent's frame at `frame`.
    pub fn relative_pose(&self, frame: usize) -> Isometry3<f64> {
        let q = self.relative_rotations[frame];
        Isometry3::from_parts((self.center_in_parent - q * self.center_in_child).into(), q)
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
    pub warnings: Vec<String>,
    /// What reading the input established (a BVH's units and joint mapping, say).
    pub notes: Vec<String>,
}

impl Skeleton {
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
        Some(self.joints.iter().map(|j| poses[j.parent] * Point3::from(j.center_in_parent)).collect())
    }

    /// The revolute angle of `joint` at `frame` relative to the reference frame, in radians
    /// (continuous over the capture, not wrapped).
    pub fn angle_from_reference(&self, joint: usize, frame: usize) -> f64 {
        let a = &self.joints[joint].hinge_angles;
        a[frame] - a[self.reference_frame]
    }

    /// The spherical rotation of `joint` at `frame` relative to the reference frame, in the
    /// parent's frame: `R(frame) · R(reference)⁻¹`.
    pub fn rotation_from_reference(&self, joint: usize, frame: usize) -> UnitQuaternion<f64> {
        let r = &self.joints[joint].relative_rotations;
        r[frame] * r[self.reference_frame].inverse()
    }
}

/// An angle in radians brought into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}
