//! Free joints (six degrees of freedom: a character's hips sliding under a shared root, a prop
//! handed over). A free joint constrains nothing: its child's pose in its parent is free in
//! every frame. The noise-weighted least squares over the whole tree then falls apart into
//! independent fits, one per part of the tree between free joints, each with a root of its
//! own (the root segment, or a free joint's child) whose six degrees of freedom are that free
//! joint's. Each part is solved as a skeleton of its own, its glitches and gaps handled as in
//! any solve; a free joint's pose per frame is its child part's root pose in its parent's
//! solved pose. Where nothing of a part is measured in a frame that others solve, the free
//! joint's pose there is interpolated from the nearest frames that saw it (its joints within
//! held from the nearest one).

use super::noise::Noise;
use super::{SolveOptions, frame_ranges, plural};
use crate::capture::{Capture, Poses};
use crate::error::{Error, Location, Result};
use crate::frame_set::FrameSet;
use crate::skeleton::WarningKind;
use crate::skeleton::{Diagnostics, JointKind, SegmentFit, Skeleton, SolvedEnd, SolvedJoint, TypeChoice, Warning};
use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Translation3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// Whether `topo` has a free joint.
pub fn any(topo: &Topology) -> bool {
    topo.joints.iter().any(|j| j.kind == JointType::Free)
}

/// One part of the tree between free joints.
struct Part {
    /// Its root segment (topology index).
    root: usize,
    /// The free joint into it (`None` for the part holding the root).
    joint: Option<usize>,
    /// Its segments, in topology order.
    segments: Vec<usize>,
}

/// The parts of `topo`, parents before children (the root's part first).
fn parts(topo: &Topology) -> Vec<Part> {
    let ns = topo.segments.len();
    let mut part_of = vec![0usize; ns];
    let mut parts = vec![Part { root: 0, joint: None, segments: vec![0] }];
    for s in 1..ns {
        let j = topo.parent_joint[s].expect("a segment other than the root has a parent joint");
        let p = if topo.joints[j].kind == JointType::Free {
            parts.push(Part { root: s, joint: Some(j), segments: Vec::new() });
            parts.len() - 1
        } else {
            part_of[topo.joints[j].parent]
        };
        part_of[s] = p;
        parts[p].segments.push(s);
    }
    parts
}

/// A part solved: its root's world pose per frame (`None` where it could not be solved) and,
/// where it has joints, its skeleton; a lone segment's samples left out as glitches.
struct Solved {
    root: Vec<Option<Isometry3<f64>>>,
    skeleton: Option<Skeleton>,
    glitches: Vec<usize>,
}

/// Fills the `None` frames of `poses` from the nearest frames on either side (linear in
/// position, spherical-linear in rotation), holding the nearest at the ends. Gives the frames
/// filled, or `None` when no frame has a pose.
fn interpolate(poses: &mut [Option<Isometry3<f64>>]) -> Option<Vec<usize>> {
    let known: Vec<usize> = (0..poses.len()).filter(|&f| poses[f].is_some()).collect();
    let (&first, &last) = (known.first()?, known.last()?);
    let mut filled = Vec::new();
    let mut k = 0;
    for f in 0..poses.len() {
        if poses[f].is_some() {
            continue;
        }
        while k + 1 < known.len() && known[k + 1] < f {
            k += 1;
        }
        let (a, b) = if f < first {
            (first, first)
        } else if f > last {
            (last, last)
        } else {
            (known[k], known[k + 1])
        };
        let (pa, pb) = (poses[a].expect("known"), poses[b].expect("known"));
        let t = if b > a { (f - a) as f64 / (b - a) as f64 } else { 0.0 };
        let rotation = pa.rotation.try_slerp(&pb.rotation, t, 1e-9).unwrap_or(pa.rotation);
        let translation = pa.translation.vector.lerp(&pb.translation.vector, t);
        poses[f] = Some(Isometry3::from_parts(Translation3::from(translation), rotation));
        filled.push(f);
    }
    Some(filled)
}

/// Frame `f` takes each of `joint`'s per-frame values from the nearest frame of `solved` (the
/// earlier one on a tie).
fn hold_nearest(joint: &mut SolvedJoint, solved: &[usize], f: usize) {
    let Some(near) = crate::frame_set::nearest(solved, f) else { return };
    if let Some(&q) = joint.relative_rotations.get(near) {
        joint.relative_rotations[f] = q;
    }
    if let Some(&a) = joint.hinge_angles.get(near) {
        joint.hinge_angles[f] = a;
    }
}

/// Solves `topo`, which has free joints, part by part: each part with more than one segment
/// by `solve_part` (with the options of `opts` for that part), a part of one segment by its
/// measured poses. `noise` and `choices` are per segment and per joint of `topo`.
pub(super) fn solve(
    capture: &Capture,
    topo: &Topology,
    noise: &[Noise],
    choices: &[Option<TypeChoice>],
    opts: &SolveOptions,
    solve_part: impl Fn(&Topology, &SolveOptions) -> Result<Skeleton> + Sync,
) -> Result<Skeleton> {
    let nf = capture.frame_count;
    let ns = topo.segments.len();
    let path = &capture.source;
    let segment = capture.segment_finder();
    let tracks: Vec<&Poses> = topo
        .segments
        .iter()
        .map(|n| segment(n).map(|t| &t.poses))
        .collect::<Option<_>>()
        .ok_or_else(|| Error::input(path, Location::default(), "a segment of the topology is missing"))?;
    let parts = parts(topo);
    let segment_index: FxHashMap<&str, usize> =
        topo.segments.iter().enumerate().map(|(s, n)| (n.as_str(), s)).collect();
    let joint_index: FxHashMap<&str, usize> =
        topo.joints.iter().enumerate().map(|(j, t)| (t.name.as_str(), j)).collect();

    // One progress count: the largest part tells it.
    let told = (0..parts.len()).max_by_key(|&k| (parts[k].segments.len(), std::cmp::Reverse(k))).unwrap_or(0);
    let solve_one = |k: usize| -> Result<Solved> {
        let part = &parts[k];
        if part.segments.len() == 1 {
            // No joint checks a lone segment: a sample that jumps away from both its
            // neighbours in time is a glitch, left out and bridged like a gap, unless the
            // motion on one side carried on at its speed reaches it (a bounce, a hit).
            let track = tracks[part.root].track();
            let jumps = super::noise::jumps(track, &vec![true; nf]);
            let glitches: Vec<usize> = (0..nf).filter(|&f| jumps[f] && !carried_on(track, f)).collect();
            let root = (0..nf)
                .map(|f| if glitches.binary_search(&f).is_ok() { None } else { track.get(f).copied() })
                .collect();
            return Ok(Solved { root, skeleton: None, glitches });
        }
        let mut inside = vec![false; ns];
        for &s in &part.segments {
            inside[s] = true;
        }
        let sub = topo.part(part.root, &inside)?;
        let part_opts = SolveOptions {
            synthesize_types: false,
            noise: Some(sub.segments.iter().map(|n| noise[segment_index[n.as_str()]]).collect()),
            known_points: opts.known_points.as_ref().map(|known| {
                sub.joints.iter().map(|j| known.get(joint_index[j.name.as_str()]).copied().flatten()).collect()
            }),
            progress: if k == told { opts.progress.clone() } else { None },
            ..opts.clone()
        };
        let sk = solve_part(&sub, &part_opts)?;
        Ok(Solved { root: sk.root_poses.clone(), skeleton: Some(sk), glitches: Vec::new() })
    };
    // The parts side by side, largest first (each is solved the same on any thread, so the
    // result does not depend on their order or the number of threads); the first part in
    // tree order that cannot be solved tells the error.
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse(parts[k].segments.len()));
    let mut done: Vec<(usize, Result<Solved>)> =
        order.into_par_iter().with_max_len(1).map(|k| (k, solve_one(k))).collect();
    done.sort_by_key(|&(k, _)| k);
    let mut solved: Vec<Solved> = done.into_iter().map(|(_, r)| r).collect::<Result<_>>()?;

    let frame_solved: Vec<bool> = (0..nf).map(|f| solved.iter().any(|p| p.root[f].is_some())).collect();
    let mut warnings: Vec<Warning> = Vec::new();
    // Per free joint: the child's pose in the parent's frame, every frame.
    let mut relative: FxHashMap<usize, Vec<Isometry3<f64>>> = FxHashMap::default();
    // Per segment that a free joint hangs from, its world pose in every frame once its part is
    // placed (the child part is placed in it).
    let mut world: Vec<Vec<Isometry3<f64>>> = vec![Vec::new(); ns];
    let mut carries = vec![false; ns];
    for p in &parts {
        if let Some(j) = p.joint {
            carries[topo.joints[j].parent] = true;
        }
    }
    for (k, part) in parts.iter().enumerate() {
        let root_name = &topo.segments[part.root];
        // The frames of the part's own solve, before any was filled.
        let own: Vec<usize> = (0..nf).filter(|&f| solved[k].root[f].is_some()).collect();
        let filled = match part.joint {
            None => {
                let mut root = solved[k].root.clone();
                let filled = interpolate(&mut root).ok_or_else(|| never_measured(path, root_name, None))?;
                solved[k].root = root;
                filled
            }
            Some(j) => {
                let parent = topo.joints[j].parent;
                let mut rel: Vec<Option<Isometry3<f64>>> =
                    (0..nf).map(|f| solved[k].root[f].map(|r| world[parent][f].inverse() * r)).collect();
                let filled =
                    interpolate(&mut rel).ok_or_else(|| never_measured(path, root_name, Some(&topo.joints[j].name)))?;
                let rel: Vec<Isometry3<f64>> = rel.into_iter().map(|r| r.expect("filled")).collect();
                solved[k].root = (0..nf).map(|f| Some(world[parent][f] * rel[f])).collect();
                relative.insert(j, rel);
                filled
            }
        };
        let Solved { root, skeleton, glitches } = &mut solved[k];
        if !glitches.is_empty() {
            warnings.push(super::outlier_warning(root_name, glitches));
        }
        let filled: Vec<usize> =
            filled.into_iter().filter(|&f| frame_solved[f] && glitches.binary_search(&f).is_err()).collect();
        if let Some(sk) = skeleton {
            // Its joints where it was not solved: held from the nearest frame it was.
            for joint in &mut sk.joints {
                for &f in &filled {
                    hold_nearest(joint, &own, f);
                }
            }
            // Its own "could not be solved" is about the part, told below.
            sk.warnings.retain(|w| w.kind != WarningKind::Unsolved);
            warnings.append(&mut sk.warnings);
            sk.root_poses = root.clone();
            // The world poses of its segments that carry a free joint.
            let part_segment: Vec<usize> = sk.topology.segments.iter().map(|n| segment_index[n.as_str()]).collect();
            let wanted: Vec<usize> = (0..part_segment.len()).filter(|&s| carries[part_segment[s]]).collect();
            for (&w, poses) in wanted.iter().zip(sk.poses_of(&wanted)) {
                world[part_segment[w]] = poses.into_iter().map(|p| p.expect("every frame has a root pose")).collect();
            }
        } else {
            world[part.root] = root.iter().map(|r| r.expect("filled")).collect();
        }
        if !filled.is_empty() {
            let (subject, what) = match part.joint {
                Some(j) => (topo.joints[j].name.as_str(), format!("nothing at or beyond {root_name}")),
                None => (root_name.as_str(), format!("nothing from {root_name} to the free joints")),
            };
            warnings.push(Warning::new(
                WarningKind::PartGaps,
                subject,
                plural(filled.len(), "frame"),
                format!(
                    "{subject}: {what} was measured in {} ({}); its pose there is interpolated",
                    plural(filled.len(), "frame"),
                    frame_ranges(&filled, 6)
                ),
            ));
        }
    }
    let unsolved: Vec<usize> = (0..nf).filter(|&f| !frame_solved[f]).collect();
    warnings.extend(super::unsolved_warning(&unsolved));

    // The skeleton of the whole tree: each joint from its part, the free ones from `relative`.
    let mut part_joint: FxHashMap<&str, &SolvedJoint> = FxHashMap::default();
    let mut segment_fit = vec![SegmentFit::default(); ns];
    for (part, sol) in parts.iter().zip(&solved) {
        match &sol.skeleton {
            Some(sk) => {
                for j in &sk.joints {
                    part_joint.insert(j.name.as_str(), j);
                }
                for (s, fit) in sk.segment_fit.iter().enumerate() {
                    segment_fit[segment_index[sk.topology.segments[s].as_str()]] = fit.clone();
                }
            }
            None => {
                // A lone segment's model is its measurement, where it was not a glitch.
                let outliers = sol.glitches.len();
                let samples = tracks[part.root].iter().filter(|p| p.is_some()).count() - outliers;
                segment_fit[part.root] = SegmentFit { samples, outliers, ..SegmentFit::default() };
            }
        }
    }
    let chains = topo.chain_names();
    let reference = opts.reference_frame;
    let mut joints = Vec::with_capacity(topo.joints.len());
    for (j, tj) in topo.joints.iter().enumerate() {
        let joint = match relative.remove(&j) {
            Some(rel) => SolvedJoint {
                name: tj.name.clone(),
                parent: tj.parent,
                child: tj.child,
                chain: String::new(),
                kind: JointKind::Free,
                center_in_parent: rel[reference].translation.vector,
                center_in_child: nalgebra::Vector3::zeros(),
                residual_rms_m: 0.0,
                relative_rotations: rel.iter().map(|p| p.rotation).collect(),
                relative_translations: rel.iter().map(|p| p.translation.vector).collect(),
                hinge_angles: Vec::new(),
                type_choice: None,
            },
            None => {
                let mut joint = part_joint[tj.name.as_str()].clone();
                joint.parent = tj.parent;
                joint.child = tj.child;
                joint.type_choice = choices[j];
                joint
            }
        };
        joints.push(SolvedJoint { chain: chains[j].to_owned(), ..joint });
    }
    let diagnostics =
        if opts.diagnostics { diagnostics(topo, &parts, &solved, &tracks, nf) } else { Diagnostics::default() };
    let mut root_poses = std::mem::take(&mut solved[0].root);
    for (p, &ok) in root_poses.iter_mut().zip(&frame_solved) {
        if !ok {
            *p = None;
        }
    }
    let skeleton = Skeleton {
        topology: topo.clone(),
        frame_rate: capture.frame_rate,
        frame_count: nf,
        reference_frame: reference,
        joints,
        ends: SolvedEnd::of_topology(topo),
        root_poses,
        segment_fit,
        warnings,
        notes: Vec::new(),
        roles: Default::default(),
        characters: Vec::new(),
        source_names: Default::default(),
        diagnostics,
    };
    super::check_finite(&skeleton, path)?;
    Ok(skeleton)
}

/// The error for a part of the tree that no frame measured.
/// Whether sample `f` of a lone segment is where the motion of frames `f - 2, f - 1` or of
/// `f + 2, f + 1` carried on at its speed arrives: half as far from it or less as from the
/// mean of its neighbours, in position and in rotation (0.1 mm and 1 mrad aside). A ball that
/// bounces at `f` is, by either side; a glitch is far from both.
fn carried_on(track: crate::capture::Track, f: usize) -> bool {
    if f < 2 || f + 2 >= track.len() {
        return false;
    }
    let [Some(a0), Some(a), Some(b), Some(c), Some(c1)] =
        [f - 2, f - 1, f, f + 1, f + 2].map(|g| track.get(g).copied())
    else {
        return false;
    };
    let apart = |x: &Isometry3<f64>, y: &Isometry3<f64>| {
        ((x.translation.vector - y.translation.vector).norm(), x.rotation.angle_to(&y.rotation))
    };
    let (mid_t, mid_r) = apart(&b, &a.lerp_slerp(&c, 0.5));
    // The pose one more frame on at the speed from `from` to `to`.
    let on = |from: &Isometry3<f64>, to: &Isometry3<f64>| {
        Isometry3::from_parts(
            (2.0 * to.translation.vector - from.translation.vector).into(),
            to.rotation * from.rotation.inverse() * to.rotation,
        )
    };
    [on(&a0, &a), on(&c1, &c)].iter().any(|x| {
        let (t, r) = apart(&b, x);
        t <= 0.5 * mid_t + 1e-4 && r <= 0.5 * mid_r + 1e-3
    })
}

fn never_measured(path: &std::path::Path, segment: &str, joint: Option<&str>) -> Error {
    let at = match joint {
        Some(j) => Location::joint(j),
        None => Location::segment(segment),
    };
    Error::unsolvable(path, at, format!("nothing at or beyond segment {segment} is measured in any frame"))
}

/// The fit plot's figures of the whole tree from its parts': a free joint has no residual and
/// no hinge, a lone segment no outliers.
fn diagnostics(topo: &Topology, parts: &[Part], solved: &[Solved], tracks: &[&Poses], nf: usize) -> Diagnostics {
    let mut d = Diagnostics {
        frames_per_bin: Diagnostics::frames_per_bin(nf),
        joint_residual_m: vec![Vec::new(); topo.joints.len()],
        off_axis_deg: vec![Vec::new(); topo.joints.len()],
        outlier: vec![FrameSet::new(nf); topo.segments.len()],
        missing: tracks.iter().map(|t| t.iter().map(|p| p.is_none()).collect()).collect(),
    };
    let joint_index: FxHashMap<&str, usize> =
        topo.joints.iter().enumerate().map(|(j, t)| (t.name.as_str(), j)).collect();
    let segment_index: FxHashMap<&str, usize> =
        topo.segments.iter().enumerate().map(|(s, n)| (n.as_str(), s)).collect();
    for (part, sol) in parts.iter().zip(solved) {
        let Some(sk) = &sol.skeleton else {
            for &f in &sol.glitches {
                d.outlier[part.root].set(f, true);
            }
            continue;
        };
        let pd = &sk.diagnostics;
        if pd.is_empty() {
            continue;
        }
        for (k, j) in sk.topology.joints.iter().enumerate() {
            let full = joint_index[j.name.as_str()];
            d.joint_residual_m[full] = pd.joint_residual_m[k].clone();
            d.off_axis_deg[full] = pd.off_axis_deg.get(k).cloned().unwrap_or_default();
        }
        for (k, name) in sk.topology.segments.iter().enumerate() {
            d.outlier[segment_index[name.as_str()]] = pd.outlier[k].clone();
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{GenerateOptions, generate};
    use crate::synth::solve;

    fn topology() -> Topology {
        let joints = [
            ("j1", JointType::Spherical, "base", "a"),
            ("j2", JointType::Revolute, "a", "b"),
            ("ball", JointType::Free, "a", "ball_body"),
            ("prop", JointType::Free, "base", "stick"),
            ("tip", JointType::Spherical, "stick", "tip_part"),
        ];
        let joints = joints.iter().map(|&(n, k, p, c)| (n.into(), k, p.into(), c.into())).collect();
        Topology::from_parts("test", "base", joints, Vec::new(), std::path::Path::new("test")).unwrap()
    }

    /// The parts: the root's (base, a, b), the prop's (stick, tip_part) and the lone ball.
    #[test]
    fn the_tree_falls_into_parts_at_free_joints() {
        let topo = topology();
        let names = |p: &Part| p.segments.iter().map(|&s| topo.segments[s].as_str()).collect::<Vec<_>>();
        let parts = parts(&topo);
        assert_eq!(parts.len(), 3);
        let mut got: Vec<Vec<&str>> = parts.iter().map(names).collect();
        got.sort();
        assert_eq!(got, [vec!["ball_body"], vec!["base", "a", "b"], vec!["stick", "tip_part"]]);
        assert!(parts[0].joint.is_none() && parts[0].root == 0);
        for p in &parts[1..] {
            assert_eq!(topo.joints[p.joint.unwrap()].child, p.root);
        }
    }

    /// Exact poses: every segment's solved pose is the measured one, free joints and all; where
    /// the ball and the prop are not measured their free joints are interpolated, with a
    /// warning, and the rest of the skeleton is untouched. A glitch of the lone ball is left
    /// out and bridged.
    #[test]
    fn free_joints_follow_exact_poses_and_bridge_their_gaps() {
        let topo = topology();
        let mut g = generate(&topo, &GenerateOptions { frames: 200, ..Default::default() });
        let seg = |n: &str| topo.segments.iter().position(|s| s == n).unwrap();
        for f in 100..110 {
            for s in ["ball_body", "stick", "tip_part"] {
                g.capture.segments[seg(s)].poses.set(f, None);
            }
        }
        let ball = seg("ball_body");
        let glitch = g.capture.segments[ball].poses.get_mut(50).unwrap();
        glitch.translation.vector.x += 0.08;
        let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
        let w = sk.warnings.iter().find(|w| w.kind == WarningKind::Outliers).unwrap();
        assert_eq!(w.text, "ball_body: 1 sample treated as an outlier and left out (frame 50)");
        assert_eq!(sk.segment_fit[ball].outliers, 1);
        for f in 0..200 {
            let (got, want) = (sk.segment_poses(f).unwrap(), g.truth.segment_poses(f).unwrap());
            for s in 0..topo.segments.len() {
                let d = (got[s].translation.vector - want[s].translation.vector).norm();
                let gap = ((100..110).contains(&f) && [ball, seg("stick"), seg("tip_part")].contains(&s))
                    || (f == 50 && s == ball);
                // Interpolated across ten frames of a smooth slide: centimetres at most.
                let bound = if gap { 0.05 } else { 1e-6 };
                assert!(d < bound, "frame {f}, {}: {d} m off", topo.segments[s]);
            }
        }
        for joint in ["ball", "prop"] {
            let want = format!("{joint}: nothing at or beyond");
            let w =
                sk.warnings.iter().find(|w| w.text.starts_with(&want)).unwrap_or_else(|| panic!("{:?}", sk.warnings));
            assert!(w.text.ends_with("was measured in 10 frames (100–109); its pose there is interpolated"), "{w}");
        }
        assert_eq!(sk.joints.iter().filter(|j| j.kind == JointKind::Free).count(), 2);
        assert_eq!(sk.root_poses.iter().filter(|p| p.is_some()).count(), 200);
    }
    /// A lone ball that bounces (its height |sin|, turning as it goes) is followed through
    /// every bounce, which a glitch test on the neighbours alone took for glitches; a glitch
    /// between bounces is still left out.
    #[test]
    fn a_lone_ball_keeps_its_bounces_and_loses_its_glitch() {
        let topo = topology();
        let mut g = generate(&topo, &GenerateOptions { frames: 200, ..Default::default() });
        let ball = topo.segments.iter().position(|s| s == "ball_body").unwrap();
        let bounce = |f: usize| {
            let t = f as f64;
            Isometry3::new(
                nalgebra::Vector3::new(0.02 * t, 0.5 * (std::f64::consts::PI * t / 24.0).sin().abs(), 0.3),
                nalgebra::Vector3::new(0.0, 0.0, -0.1 * t),
            )
        };
        for f in 0..200 {
            *g.capture.segments[ball].poses.get_mut(f).unwrap() = bounce(f);
        }
        let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
        assert!(sk.warnings.iter().all(|w| w.kind != WarningKind::Outliers), "{:?}", sk.warnings);
        for f in (0..200).filter(|f| f % 24 == 0) {
            let d = sk.segment_poses(f).unwrap()[ball].translation.vector - bounce(f).translation.vector;
            assert!(d.norm() < 1e-6, "frame {f}: {} m off", d.norm());
        }
        g.capture.segments[ball].poses.get_mut(60).unwrap().translation.vector.x += 0.08;
        let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
        let w = sk.warnings.iter().find(|w| w.kind == WarningKind::Outliers).unwrap();
        assert_eq!(w.text, "ball_body: 1 sample treated as an outlier and left out (frame 60)");
    }
}
