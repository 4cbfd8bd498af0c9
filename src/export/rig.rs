//! The animated rig that the glTF and BVH writers share: one node for the root segment, one
//! per joint at its joint point, one per chain end, each fixed to a segment and moving with
//! it. Rest pose = the reference frame.

use crate::skeleton::{JointKind, Skeleton};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// What a rig node stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeKind {
    Root,
    /// Index into [`Skeleton::joints`].
    Joint(usize),
    /// Index into [`Skeleton::ends`].
    End(usize),
}

/// One node of the rig.
#[derive(Debug, Clone)]
pub struct RigNode {
    pub name: String,
    pub kind: NodeKind,
    /// The node it hangs from (`None` for the root).
    pub parent: Option<usize>,
    /// The segment it is fixed to (topology index).
    pub segment: usize,
    /// Its world frame at the reference frame (Y-up, metres). A joint node's +Y points at its
    /// next joint (their mean where there are several, or the chain end); a revolute joint
    /// node's +X is exactly its axis.
    pub rest: Isometry3<f64>,
    /// Distance to what its +Y points at, in metres (0 for chain ends).
    pub length: f64,
}

/// The rig of a skeleton and its motion. The motion is not copied: each frame's segment
/// poses are computed from the skeleton when asked for ([`Rig::segment_poses`]).
pub struct Rig<'a> {
    pub nodes: Vec<RigNode>,
    skeleton: &'a Skeleton,
    /// Segment poses at the reference frame.
    reference: Vec<Isometry3<f64>>,
    /// The frames that could be solved, in order.
    solved: Vec<usize>,
}

/// A right-handed rotation whose y axis is `y` and whose x axis is `x_hint` made
/// perpendicular to it (`y` is then kept exactly when `keep_x` is false, `x_hint` exactly
/// when it is true).
fn frame(x_hint: &Vector3<f64>, y: &Vector3<f64>, keep_x: bool) -> UnitQuaternion<f64> {
    let any_perpendicular = |v: &Vector3<f64>| {
        let other = if v.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        (other - v * v.dot(&other)).normalize()
    };
    let (x, y) = if keep_x {
        let x = x_hint.normalize();
        let y = (y - x * x.dot(y)).try_normalize(1e-9).unwrap_or_else(|| any_perpendicular(&x));
        (x, y)
    } else {
        let y = y.try_normalize(1e-12).unwrap_or_else(Vector3::y);
        let x = (x_hint - y * y.dot(x_hint)).try_normalize(1e-9).unwrap_or_else(|| any_perpendicular(&y));
        (x, y)
    };
    let z = x.cross(&y);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]))
}

impl<'a> Rig<'a> {
    pub fn new(sk: &'a Skeleton) -> Rig<'a> {
        let topo = &sk.topology;
        let nf = sk.frame_count;
        let solved: Vec<usize> = (0..nf).filter(|&f| sk.root_poses[f].is_some()).collect();
        let mut rig = Rig { nodes: Vec::new(), skeleton: sk, reference: Vec::new(), solved };
        // The rest pose is the frame the reference frame takes its poses from: a free joint's
        // point there is where it is in that frame.
        let rest_frame = rig.source_frame(sk.reference_frame);
        let reference = rig.segment_poses(sk.reference_frame);
        rig.reference = reference.clone();
        let point = |seg: usize, p: &Vector3<f64>| (reference[seg] * Point3::from(*p)).coords;
        let joint_point = |j: usize| point(sk.joints[j].parent, &sk.joints[j].point_in_parent(rest_frame));

        let mut nodes = Vec::with_capacity(1 + sk.joints.len() + sk.ends.len());
        let root_targets: Vec<Vector3<f64>> = topo.child_joints[0].iter().map(|&j| joint_point(j)).collect();
        let root_origin = reference[0].translation.vector;
        let root_length = if root_targets.is_empty() {
            0.0
        } else {
            (root_targets.iter().sum::<Vector3<f64>>() / root_targets.len() as f64 - root_origin).norm()
        };
        nodes.push(RigNode {
            name: topo.segments[0].clone(),
            kind: NodeKind::Root,
            parent: None,
            segment: 0,
            rest: reference[0],
            length: root_length,
        });
        for (j, joint) in sk.joints.iter().enumerate() {
            let origin = joint_point(j);
            let next: Vec<Vector3<f64>> = topo.child_joints[joint.child].iter().map(|&k| joint_point(k)).collect();
            let target = if next.is_empty() {
                point(joint.child, &topo.end_points[joint.child])
            } else {
                next.iter().sum::<Vector3<f64>>() / next.len() as f64
            };
            let dir = target - origin;
            let rotation = match &joint.kind {
                JointKind::Revolute { axis_in_parent, .. } => {
                    frame(&(reference[joint.parent].rotation * axis_in_parent), &dir, true)
                }
                JointKind::Spherical | JointKind::Fixed { .. } | JointKind::Free => {
                    frame(&(reference[joint.child].rotation * Vector3::x()), &dir, false)
                }
            };
            let parent = topo.previous_joint(j).map(|p| p + 1).unwrap_or(0);
            nodes.push(RigNode {
                name: joint.name.clone(),
                kind: NodeKind::Joint(j),
                parent: Some(parent),
                segment: joint.child,
                rest: Isometry3::from_parts(Translation3::from(origin), rotation),
                length: dir.norm(),
            });
        }
        for (e, end) in sk.ends.iter().enumerate() {
            let parent = topo.parent_joint[end.segment].map(|j| j + 1).unwrap_or(0);
            let origin = point(end.segment, &end.point_in_segment);
            nodes.push(RigNode {
                name: format!("{}_end", topo.segments[end.segment]),
                kind: NodeKind::End(e),
                parent: Some(parent),
                segment: end.segment,
                rest: Isometry3::from_parts(Translation3::from(origin), nodes[parent].rest.rotation),
                length: 0.0,
            });
        }
        rig.nodes = nodes;
        rig
    }

    /// Every segment's world pose at `frame` (topology order); a frame that could not be
    /// solved takes the nearest solved frame's poses (the earlier one on a tie).
    pub fn segment_poses(&self, frame: usize) -> Vec<Isometry3<f64>> {
        let sk = self.skeleton;
        sk.segment_poses(self.source_frame(frame))
            .unwrap_or_else(|| vec![Isometry3::identity(); sk.topology.segments.len()])
    }

    /// The frame whose poses [`segment_poses`](Self::segment_poses) gives for `frame`: itself
    /// where it was solved, else the nearest solved frame (the earlier one on a tie).
    fn source_frame(&self, frame: usize) -> usize {
        if self.skeleton.root_poses[frame].is_some() {
            return frame;
        }
        crate::frame_set::nearest(&self.solved, frame).unwrap_or(frame)
    }

    /// Segment poses at the reference frame (topology order).
    pub fn reference_poses(&self) -> &[Isometry3<f64>] {
        &self.reference
    }

    /// Every node's world transform at `frame`: fixed in its segment since the reference.
    pub fn world(&self, frame: usize) -> Vec<Isometry3<f64>> {
        self.world_at(&self.segment_poses(frame))
    }

    /// Every node's world transform when the segments have `poses`.
    pub fn world_at(&self, poses: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
        self.nodes.iter().map(|n| poses[n.segment] * self.reference[n.segment].inverse() * n.rest).collect()
    }

    /// Every node's transform relative to its parent node at `frame` (world for the root).
    pub fn local(&self, frame: usize) -> Vec<Isometry3<f64>> {
        self.local_at(&self.segment_poses(frame))
    }

    /// Every node's transform relative to its parent node when the segments have `poses`.
    pub fn local_at(&self, poses: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
        let world = self.world_at(poses);
        self.nodes
            .iter()
            .enumerate()
            .map(|(i, n)| match n.parent {
                Some(p) => world[p].inverse() * world[i],
                None => world[i],
            })
            .collect()
    }
}
