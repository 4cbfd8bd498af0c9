//! Refinement of the joint points over the whole skeleton: approximate finite-position
//! synthesis jointly over the joint points and the per-frame angles.
//!
//! A joint's own two segments pin its point only as well as their noise allows; a hip, say,
//! sits half a metre from the chest's markers, so half a degree of chest noise is 4 mm at the
//! hip in every frame. The whole-tree fit of each frame knows the chest's orientation far
//! better, from all five chains. So this alternates: fit every frame over the whole tree, then
//! move each joint's point (in both its segments' frames) to best fit every segment beyond it,
//! with the frames' angles held; the moves of a point translate its whole subtree, so each is a
//! 6×6 linear least-squares problem. Both steps lower the same cost, the weighted distance of
//! model and measured segment poses, so the alternation descends to its joint minimum.

use super::FrameInput;
use super::frames::JointGeometry;
use super::joint::JointFit;
use crate::capture::{Poses, Track};
use crate::skeleton::JointKind;
use crate::topology::Topology;
use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

/// The held angles absorb part of each move, so the plain alternation creeps towards the
/// minimum; stretching each move speeds it up (stable for any factor below 2).
const OVER_RELAX: f64 = 1.9;

/// Fits every solved frame of `motion` again, from its own solution, for the new geometry.
fn refit(
    topo: &Topology,
    geom: &[JointGeometry],
    noise: &[super::noise::Noise],
    meas: &[Poses],
    motion: &mut super::frames::Motion,
) {
    let ns = topo.segments.len();
    let nj = topo.joints.len();
    let mut solver = super::frames::FrameSolver::new(topo, geom, noise);
    let mut frame_meas = vec![None; ns];
    let mut used = vec![false; ns];
    let mut st = super::frames::FrameState {
        root: Isometry3::identity(),
        rotations: vec![nalgebra::UnitQuaternion::identity(); nj],
        angles: vec![0.0; nj],
    };
    for k in 0..motion.root.len() {
        let Some(root) = motion.root[k] else { continue };
        st.root = root;
        motion.load_joints(k, &mut st);
        for s in 0..ns {
            frame_meas[s] = meas[s].get(k).copied();
            used[s] = motion.used[s].get(k);
        }
        solver.hold(&st);
        solver.fit(&mut st, &frame_meas, &used);
        motion.store(k, &st);
    }
}

/// Refines the points of `geom` on at most `max_frames` evenly spread frames, `rounds` times.
pub(crate) fn refine_points(
    topo: &Topology,
    geom: &mut [JointGeometry],
    fits: &[JointFit],
    input: &FrameInput,
    max_frames: usize,
    rounds: usize,
) {
    let FrameInput { meas, noise, flagged, jumps, .. } = *input;
    let nf = meas[0].len();
    let nj = topo.joints.len();
    let ns = topo.segments.len();
    let stride = nf.div_ceil(max_frames).max(1);
    let picked: Vec<usize> = (0..nf).step_by(stride).collect();
    let sub: Vec<Poses> = meas.iter().map(|m| picked.iter().map(|&f| m.get(f).copied()).collect()).collect();
    let sub_refs: Vec<Track> = sub.iter().map(Poses::track).collect();
    let mut sub_flags = Vec::with_capacity(picked.len() * nj);
    let mut sub_jumps = Vec::with_capacity(picked.len() * ns);
    for &f in &picked {
        sub_flags.extend_from_slice(&flagged[f * nj..(f + 1) * nj]);
        sub_jumps.extend_from_slice(&jumps[f * ns..(f + 1) * ns]);
    }
    let subtree: Vec<Vec<usize>> =
        (0..nj).map(|j| (0..ns).filter(|&s| topo.path_to(s).contains(&j)).collect()).collect();
    let w2: Vec<f64> = noise.iter().map(|n| n.translation_m.powi(-2)).collect();
    let sub_input = FrameInput {
        meas: &sub_refs,
        noise,
        flagged: &sub_flags,
        jumps: &sub_jumps,
        frame_step: stride,
        progress: None,
        exact: input.exact,
    };
    let mut motion: Option<super::frames::Motion> = None;
    for _ in 0..rounds {
        // The first round solves the frames from scratch (glitches, gaps and all); later ones
        // start each frame from its last solution with the same segments, a step or two away.
        let motion = match motion.take() {
            None => motion.insert(super::solve_frames(topo, geom, &sub_input)),
            Some(mut m) => {
                refit(topo, geom, noise, &sub, &mut m);
                motion.insert(m)
            }
        };
        // Model poses of every segment in every picked frame.
        let mut poses: Vec<Vec<Isometry3<f64>>> = Vec::with_capacity(picked.len());
        let mut solved = Vec::with_capacity(picked.len());
        for k in 0..picked.len() {
            let Some(root) = motion.root[k] else {
                poses.push(Vec::new());
                solved.push(false);
                continue;
            };
            let mut p = vec![root; ns];
            for (j, tj) in topo.joints.iter().enumerate() {
                let q = motion.rotation(j, k);
                let g = &geom[j];
                p[tj.child] = p[tj.parent] * Isometry3::from_parts((g.u - q * g.v).into(), q);
            }
            poses.push(p);
            solved.push(true);
        }
        for (j, tj) in topo.joints.iter().enumerate() {
            // A spherical joint that never moved stays at its child's origin; a revolute joint
            // whose point the motion fixed keeps that centre, which a hinge model cannot refine.
            let spherical = matches!(geom[j].kind, JointKind::Spherical);
            if fits[j].fixed || spherical != fits[j].point_from_motion {
                continue;
            }
            let mut n = Matrix6::zeros();
            let mut rhs = Vector6::zeros();
            for k in 0..picked.len() {
                if !solved[k] {
                    continue;
                }
                let (mut w, mut e) = (0.0, Vector3::zeros());
                for &s in &subtree[j] {
                    if motion.used[s].get(k) {
                        let m = sub[s].get(k).expect("used samples are measured");
                        w += w2[s];
                        e += w2[s] * (m.translation.vector - poses[k][s].translation.vector);
                    }
                }
                if w == 0.0 {
                    continue;
                }
                let rp = poses[k][tj.parent].rotation.to_rotation_matrix().into_inner();
                let rc = poses[k][tj.child].rotation.to_rotation_matrix().into_inner();
                let q = rp.transpose() * rc;
                let mut block = Matrix6::zeros();
                block.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * w));
                block.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * w));
                block.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-w * q));
                block.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-w * q.transpose()));
                n += block;
                let (a, b) = (rp.transpose() * e, -(rc.transpose() * e));
                rhs += Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z);
            }
            let delta = match &geom[j].kind {
                JointKind::Spherical => n.lu().solve(&rhs),
                JointKind::Revolute { axis_in_parent: ap, axis_in_child: ac, .. } => {
                    // The point may not slide along the axis: a hinge leaves that free.
                    let nv = Vector6::new(ap.x, ap.y, ap.z, ac.x, ac.y, ac.z);
                    let mut kkt = SMatrix::<f64, 7, 7>::zeros();
                    kkt.fixed_view_mut::<6, 6>(0, 0).copy_from(&n);
                    kkt.fixed_view_mut::<6, 1>(0, 6).copy_from(&nv);
                    kkt.fixed_view_mut::<1, 6>(6, 0).copy_from(&nv.transpose());
                    let mut b = SVector::<f64, 7>::zeros();
                    b.fixed_rows_mut::<6>(0).copy_from(&rhs);
                    kkt.lu().solve(&b).map(|x| x.fixed_rows::<6>(0).into_owned())
                }
                JointKind::Fixed { .. } | JointKind::Free => None,
            };
            let Some(delta) = delta else { continue };
            if !delta.iter().all(|x| x.is_finite()) {
                continue;
            }
            let delta = delta * OVER_RELAX;
            let (du, dv) = (delta.fixed_rows::<3>(0).into_owned(), delta.fixed_rows::<3>(3).into_owned());
            geom[j].u += du;
            geom[j].v += dv;
            // Carry the move into the stored poses of the subtree for the joints after this one.
            for (k, p) in poses.iter_mut().enumerate() {
                if !solved[k] {
                    continue;
                }
                let shift = p[tj.parent].rotation * du - p[tj.child].rotation * dv;
                for &s in &subtree[j] {
                    p[s].translation.vector += shift;
                }
            }
        }
        // SPEC's convention for hinges: the point nearest the previous joint's point.
        for j in 0..nj {
            if let JointKind::Revolute { axis_in_parent: ap, axis_in_child: ac, .. } = &geom[j].kind {
                if fits[j].point_from_motion || fits[j].fixed {
                    continue;
                }
                let prev = topo.previous_joint(j).map(|p| geom[p].v).unwrap_or_else(Vector3::zeros);
                let s = ap.dot(&(prev - geom[j].u));
                let (ap, ac) = (*ap, *ac);
                geom[j].u += s * ap;
                geom[j].v += s * ac;
            }
        }
    }
}
