//! Fixed joints at the leaves (a BVH's still fingers, face joints, end joints) take no part
//! in the frame fit: nothing beyond them moves, so they pin nothing the rest of the skeleton
//! does not already pin, and leaving them out keeps a 160-joint rig's solve near the cost of
//! its moving joints. Solved without them, they are put back as what they are: a constant
//! pose in their parent.
//!
//! So does a still chain at the top: the root and the segments below it that each carry the
//! rest of the moving part through one fixed joint (a still body's spine under a moving face).
//! The moving part is then solved from the chain's last segment, and the chain put back as a
//! constant pose in it.

use super::joint::{self, JointSamples};
use crate::capture::{Capture, Poses};
use crate::error::Result;
use crate::frame_set::FrameSet;
use crate::skeleton::{Diagnostics, SegmentFit, Skeleton, SolvedEnd, SolvedJoint, TypeChoice};
use crate::topology::{JointType, Topology};
use nalgebra::Point3;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// The segments that stay in the frame fit: all but those whose joint, and every joint beyond
/// it, is fixed, and but the still chain at the top, of segments measured in every frame
/// (`throughout`). `None` when every segment stays.
pub fn moving_part(topo: &Topology, throughout: impl Fn(usize) -> bool) -> Option<Vec<String>> {
    let nj = topo.joints.len();
    // Leaves first: a joint is prunable when it is fixed and so is everything beyond it.
    let mut prunable = vec![false; nj];
    for j in (0..nj).rev() {
        let tj = &topo.joints[j];
        prunable[j] = tj.kind == JointType::Fixed && topo.child_joints[tj.child].iter().all(|&k| prunable[k]);
    }
    // From the root down, while the segment's one joint that stays is fixed.
    let mut above = vec![false; topo.segments.len()];
    let mut top = 0;
    while throughout(top) {
        let mut staying = topo.child_joints[top].iter().filter(|&&j| !prunable[j]);
        match (staying.next(), staying.next()) {
            (Some(&j), None) if topo.joints[j].kind == JointType::Fixed && throughout(topo.joints[j].child) => {
                above[top] = true;
                top = topo.joints[j].child;
            }
            _ => break,
        }
    }
    let keep: Vec<String> = topo
        .segments
        .iter()
        .enumerate()
        .filter(|&(s, _)| !above[s] && topo.parent_joint[s].is_none_or(|j| !prunable[j]))
        .map(|(_, n)| n.clone())
        .collect();
    // A skeleton needs a joint to solve; a wholly still one is solved whole.
    (keep.len() < topo.segments.len() && keep.len() >= 2).then_some(keep)
}

/// Each segment's measured poses in `capture`, in `full`'s segment order: what
/// [`left_out_fits`] and [`graft`] read.
pub fn tracks<'a>(full: &Topology, capture: &'a Capture) -> Vec<Option<&'a Poses>> {
    let segment = capture.segment_finder();
    full.segments.iter().map(|n| segment(n).map(|t| &t.poses)).collect()
}

/// The left-out part of `full` (all but `reduced`, its moving part), made ready for
/// [`graft`] while the moving part is solved: it needs nothing of that solution.
pub struct LeftOut {
    /// Per joint of `full`, the left-out fixed joint fitted to its measured relative poses
    /// (`None` for a joint of `reduced`).
    fitted: Vec<Option<SolvedJoint>>,
    /// Per joint of `full`, its index in `reduced`, and for those the chain it is reported in.
    reduced_joint: Vec<Option<usize>>,
    kept_chain: Vec<Option<String>>,
    /// Per segment of `reduced`, its index in `full`; per segment of `full`, its index in
    /// `reduced`.
    full_segment: Vec<usize>,
    reduced_segment: Vec<Option<usize>>,
    ends: Vec<SolvedEnd>,
    /// The left-out segments, and each one's anchor: the kept segment whose pose, times the
    /// offset, is its pose.
    left_out: Vec<usize>,
    anchor: Vec<Option<(usize, nalgebra::Isometry3<f64>)>>,
    /// The kept segments some left-out one hangs from.
    anchors: Vec<usize>,
}

/// The [`LeftOut`] part of `full` beside `reduced`, over `nf` frames (`tracks` from
/// [`tracks`]): its fixed joints fitted side by side, each to its own measured relative
/// poses, and where each left-out segment hangs.
pub fn left_out(
    full: &Topology,
    reduced: &Topology,
    choices: &[Option<TypeChoice>],
    tracks: &[Option<&Poses>],
    nf: usize,
) -> LeftOut {
    // Segment s's measured pose at frame f.
    let pose = |s: usize, f: usize| tracks[s].and_then(|t| t.get(f)).copied();
    let by_name: FxHashMap<&str, usize> =
        reduced.joints.iter().enumerate().map(|(k, r)| (r.name.as_str(), k)).collect();
    let reduced_joint: Vec<Option<usize>> =
        full.joints.iter().map(|tj| by_name.get(tj.name.as_str()).copied()).collect();
    let chains = full.chain_names();
    let fitted: Vec<Option<SolvedJoint>> = full
        .joints
        .par_iter()
        .enumerate()
        .map(|(j, tj)| {
            if reduced_joint[j].is_some() {
                return None;
            }
            let (mut frames, mut relative) = (Vec::with_capacity(nf), Vec::with_capacity(nf));
            for f in 0..nf {
                if let (Some(p), Some(c)) = (pose(tj.parent, f), pose(tj.child, f)) {
                    // p⁻¹·c with one rotation of a vector instead of the two of an inverse
                    // and a product.
                    let to_parent = p.rotation.inverse();
                    frames.push(f);
                    relative.push(nalgebra::Isometry3::from_parts(
                        (to_parent * (c.translation.vector - p.translation.vector)).into(),
                        to_parent * c.rotation,
                    ));
                }
            }
            let fit = joint::fit_fixed(&JointSamples::without_matrices(frames, relative));
            Some(SolvedJoint {
                name: tj.name.clone(),
                parent: tj.parent,
                child: tj.child,
                chain: chains[j].to_owned(),
                kind: fit.kind,
                center_in_parent: fit.u,
                center_in_child: fit.v,
                residual_rms_m: fit.residual_rms_m,
                relative_rotations: Vec::new(),
                relative_translations: Vec::new(),
                hinge_angles: Vec::new(),
                type_choice: choices[j],
            })
        })
        .collect();
    let kept_chain = reduced_joint.iter().zip(&chains).map(|(k, c)| k.map(|_| (*c).to_owned())).collect();
    let segment_of: FxHashMap<&str, usize> = full.segments.iter().enumerate().map(|(s, n)| (n.as_str(), s)).collect();
    let full_segment: Vec<usize> = reduced.segments.iter().map(|n| segment_of[n.as_str()]).collect();
    let mut reduced_segment = vec![None; full.segments.len()];
    for (k, &s) in full_segment.iter().enumerate() {
        reduced_segment[s] = Some(k);
    }
    let left_out: Vec<usize> = (0..full.segments.len()).filter(|&s| reduced_segment[s].is_none()).collect();
    // Their poses come from their parents' alone, and their parents' poses are constant in
    // the nearest kept segment above them (their joints are fixed): each is that segment's
    // pose times a constant offset.
    let mut anchor: Vec<Option<(usize, nalgebra::Isometry3<f64>)>> = vec![None; full.segments.len()];
    let relative = |j: usize| fitted[j].as_ref().expect("a left-out joint is fitted").relative_pose(0);
    // The still chain above the moving part's root, if it was left out: each of its segments
    // is that root's pose times the inverse of the fixed joints down to it.
    let top = full_segment[0];
    let mut below = nalgebra::Isometry3::identity();
    for &j in full.path_to(top).iter().rev() {
        below = relative(j) * below;
        anchor[full.joints[j].parent] = Some((top, below.inverse()));
    }
    for &s in &left_out {
        if anchor[s].is_some() {
            continue;
        }
        let j = full.parent_joint[s].expect("a left-out segment below the root has a parent joint");
        let p = full.joints[j].parent;
        let rel = relative(j);
        anchor[s] = Some(match anchor[p] {
            Some((a, offset)) => (a, offset * rel),
            None => (p, rel),
        });
    }
    let mut is_anchor = vec![false; full.segments.len()];
    for &(a, _) in left_out.iter().filter_map(|&s| anchor[s].as_ref()) {
        is_anchor[a] = true;
    }
    let anchors: Vec<usize> = (0..full.segments.len()).filter(|&a| is_anchor[a]).collect();
    LeftOut {
        fitted,
        reduced_joint,
        kept_chain,
        full_segment,
        reduced_segment,
        ends: SolvedEnd::of_topology(full),
        left_out,
        anchor,
        anchors,
    }
}

/// The skeleton of `full` from `sk`, solved for `full` cut to its moving part, and `part`,
/// the left-out part from [`left_out`]: carried by the segments it hangs from (and the root
/// poses, where the still chain at the top was left out, by the moving part's root). `tracks`
/// as from [`tracks`].
pub fn graft(
    mut sk: Skeleton,
    full_topology: Topology,
    part: LeftOut,
    choices: &[Option<TypeChoice>],
    tracks: &[Option<&Poses>],
) -> Result<Skeleton> {
    let full = &full_topology;
    let nf = sk.frame_count;
    let LeftOut {
        fitted,
        reduced_joint,
        mut kept_chain,
        full_segment,
        reduced_segment,
        ends,
        left_out,
        anchor,
        anchors,
    } = part;
    // Segment s's measured pose at frame f.
    let pose = |s: usize, f: usize| tracks[s].and_then(|t| t.get(f)).copied();
    let mut solved: Vec<Option<SolvedJoint>> = std::mem::take(&mut sk.joints).into_iter().map(Some).collect();
    let mut joints = Vec::with_capacity(full.joints.len());
    for ((j, tj), fitted) in full.joints.iter().enumerate().zip(fitted) {
        if let Some(sj) = fitted {
            joints.push(sj);
            continue;
        }
        let k = reduced_joint[j].expect("a joint not left out is in the moving part");
        let mut sj = solved[k].take().expect("each joint once");
        sj.parent = tj.parent;
        sj.child = tj.child;
        sj.chain = kept_chain[j].take().expect("each joint once");
        sj.type_choice = choices[j];
        joints.push(sj);
    }
    let mut out = Skeleton {
        // `full` itself, moved in at the end.
        topology: Topology::default(),
        joints,
        ends,
        segment_fit: vec![SegmentFit::default(); full.segments.len()],
        diagnostics: Default::default(),
        ..sk
    };
    for (k, f) in sk.segment_fit.into_iter().enumerate() {
        out.segment_fit[full_segment[k]] = f;
    }
    if let Some((_, offset)) = anchor[0] {
        for p in out.root_poses.iter_mut().flatten() {
            *p *= offset;
        }
    }
    // The kept segments' poses where a left-out one hangs from them, frame by frame (the
    // forward kinematics only over the kept segments above them, `Skeleton::poses_of`); then
    // each left-out segment's figures on its own (its sums in frame order, as ever).
    let mut anchor_poses: Vec<Vec<Option<nalgebra::Isometry3<f64>>>> = vec![Vec::new(); full.segments.len()];
    for (&a, poses) in anchors.iter().zip(out.poses_of(&anchors)) {
        anchor_poses[a] = poses;
    }
    let figures: Vec<(usize, SegmentFit)> = left_out
        .par_iter()
        .filter_map(|&s| {
            let (a, offset) = anchor[s]?;
            let (mut p2, mut r2, mut n) = (0.0f64, 0.0f64, 0usize);
            for (f, at) in anchor_poses[a].iter().enumerate() {
                if let (Some(at), Some(m)) = (at, pose(s, f)) {
                    let at = at * offset;
                    let dp = (at.translation.vector - m.translation.vector).norm();
                    // The angle between them, by the log's series where it is small.
                    let dr = super::frames::log_rotation(&(at.rotation.inverse() * m.rotation)).norm();
                    p2 += dp * dp;
                    r2 += dr * dr;
                    n += 1;
                }
            }
            (n > 0).then(|| {
                let fit = SegmentFit {
                    position_rms_m: (p2 / n as f64).sqrt(),
                    orientation_rms_deg: (r2 / n as f64).sqrt().to_degrees(),
                    samples: n,
                    outliers: 0,
                };
                (s, fit)
            })
        })
        .collect();
    for (s, fit) in figures {
        out.segment_fit[s] = fit;
    }
    if !sk.diagnostics.is_empty() {
        let d = sk.diagnostics;
        let mut g = Diagnostics { frames_per_bin: d.frames_per_bin, ..Default::default() };
        for (j, tj) in full.joints.iter().enumerate() {
            match reduced_joint[j] {
                Some(k) => {
                    g.joint_residual_m.push(d.joint_residual_m[k].clone());
                    g.off_axis_deg.push(d.off_axis_deg.get(k).cloned().unwrap_or_default());
                }
                None => {
                    let sj = &out.joints[j];
                    let residual = (0..nf).map(|f| match (pose(tj.parent, f), pose(tj.child, f)) {
                        (Some(p), Some(c)) => Some(
                            ((p * Point3::from(sj.center_in_parent)) - (c * Point3::from(sj.center_in_child))).norm()
                                as f32,
                        ),
                        _ => None,
                    });
                    g.joint_residual_m.push(Diagnostics::peaks(residual, nf));
                    g.off_axis_deg.push(Vec::new());
                }
            }
        }
        for s in 0..full.segments.len() {
            match reduced_segment[s] {
                Some(k) => {
                    g.outlier.push(d.outlier[k].clone());
                    g.missing.push(d.missing[k].clone());
                }
                None => {
                    g.outlier.push(FrameSet::new(nf));
                    g.missing.push((0..nf).map(|f| pose(s, f).is_none()).collect());
                }
            }
        }
        out.diagnostics = g;
    }
    out.topology = full_topology;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// root -fixed- a -fixed- b -ball- c, and a still leaf x on a.
    fn topology() -> Topology {
        let j = |n: &str, k: JointType, p: &str, c: &str| (n.to_owned(), k, p.to_owned(), c.to_owned());
        let joints = vec![
            j("ja", JointType::Fixed, "root", "a"),
            j("jb", JointType::Fixed, "a", "b"),
            j("jc", JointType::Spherical, "b", "c"),
            j("jx", JointType::Fixed, "a", "x"),
        ];
        Topology::from_parts("test", "root", joints, Vec::new(), std::path::Path::new("test")).unwrap()
    }

    #[test]
    fn the_still_leaves_and_the_still_chain_above_are_left_out() {
        let topo = topology();
        assert_eq!(moving_part(&topo, |_| true).unwrap(), ["b", "c"]);
        // A segment of the chain that some frame lacks stays, with the segments below it.
        let a = topo.segments.iter().position(|s| s == "a").unwrap();
        assert_eq!(moving_part(&topo, |s| s != a).unwrap(), ["root", "a", "b", "c"]);
        let root = 0;
        assert_eq!(moving_part(&topo, |s| s != root).unwrap(), ["root", "a", "b", "c"]);
    }
}
