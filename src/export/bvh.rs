//! The BVH writer. BVH has no rest rotation: every joint's rest frame is world-aligned, its
//! OFFSET is where its joint point sits from its parent's at the reference frame, and its
//! channels carry the change of its segment's orientation since the reference frame,
//! relative to its parent's. A free joint also has position channels: where its joint point
//! is from its parent's, in the parent's frame. Degrees, and metres or centimetres.
//!
//! The text is written here rather than through `bvh_anim`: its 0.4 `Builder` drops every
//! joint (`build()` is an unfinished stub) and `Bvh`'s fields are private, so the only way to
//! hand it a skeleton would be to format and re-parse the whole file, rounding the motion to
//! f32 on the way. The tests read our files back with `bvh_anim`'s reader instead.

use super::finite::check_f64s;
use super::rig::{NodeKind, Rig, RigNode};
use crate::skeleton::{JointKind, Skeleton};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::fmt::Write as _;

/// Units of the BVH's lengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BvhUnits {
    Metres,
    Centimetres,
}

impl BvhUnits {
    fn scale(self) -> f64 {
        match self {
            BvhUnits::Metres => 1.0,
            BvhUnits::Centimetres => 100.0,
        }
    }
}

/// A rotation order: BVH channels `a b c` mean `R = R_a · R_b · R_c` (axes 0 = X, 1 = Y, 2 = Z).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EulerOrder(pub [usize; 3]);

impl EulerOrder {
    /// The root's order as SPEC fixes it: `Zrotation Xrotation Yrotation`.
    pub const ZXY: EulerOrder = EulerOrder([2, 0, 1]);

    /// An order that does not put `axis`'s dominant direction in the middle, so that a hinge
    /// about it never reaches gimbal lock: that direction first.
    pub fn for_hinge(axis: &Vector3<f64>) -> EulerOrder {
        match axis.iamax() {
            0 => EulerOrder([0, 2, 1]),
            1 => EulerOrder([1, 0, 2]),
            _ => EulerOrder([2, 0, 1]),
        }
    }

    /// The channel names, e.g. `Zrotation Xrotation Yrotation`.
    pub fn channels(self) -> String {
        self.0.iter().map(|&a| format!("{}rotation", ["X", "Y", "Z"][a])).collect::<Vec<_>>().join(" ")
    }

    /// The angles (radians) of `q` in this order.
    pub fn angles(self, q: &UnitQuaternion<f64>) -> [f64; 3] {
        let r: Matrix3<f64> = q.to_rotation_matrix().into_inner();
        let [i, j, k] = self.0;
        // +1 for a cyclic order (XYZ, YZX, ZXY), −1 otherwise.
        let s = if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 };
        let b = (s * r[(i, k)]).clamp(-1.0, 1.0).asin();
        if r[(i, k)].abs() < 1.0 - 1e-12 {
            let a = (-s * r[(j, k)]).atan2(r[(k, k)]);
            let c = (-s * r[(i, j)]).atan2(r[(i, i)]);
            [a, b, c]
        } else {
            // Gimbal lock: fold the first angle into the last.
            let c = (s * r[(k, j)]).atan2(r[(j, j)]);
            [0.0, b, c]
        }
    }

    /// The rotation of angles `a` (radians) in this order.
    pub fn rotation(self, a: &[f64; 3]) -> UnitQuaternion<f64> {
        let axis = |k: usize| match k {
            0 => Vector3::x_axis(),
            1 => Vector3::y_axis(),
            _ => Vector3::z_axis(),
        };
        UnitQuaternion::from_axis_angle(&axis(self.0[0]), a[0])
            * UnitQuaternion::from_axis_angle(&axis(self.0[1]), a[1])
            * UnitQuaternion::from_axis_angle(&axis(self.0[2]), a[2])
    }
}

/// The HIERARCHY section being written, depth-first; it records the nodes with channels in
/// file order.
struct Hierarchy<'a> {
    nodes: &'a [RigNode],
    /// Per node, whether it has position channels (the root and free joints).
    sliding: &'a [bool],
    children: &'a [Vec<usize>],
    order: &'a [EulerOrder],
    scale: f64,
    text: &'a mut String,
    channel_nodes: Vec<usize>,
}

impl Hierarchy<'_> {
    fn origin(&self, i: usize) -> Vector3<f64> {
        self.nodes[i].rest.translation.vector
    }

    fn offset_from_parent(&self, i: usize) -> Vector3<f64> {
        self.origin(i) - self.origin(self.nodes[i].parent.unwrap_or(0))
    }

    /// Writes node `root` and everything below it, depth-first, children in order. Iterative:
    /// a chain thousands of joints deep must not overflow the stack of the thread writing it.
    fn emit(&mut self, root: usize) {
        // (node, depth, whether it is to be closed: its children are written)
        let mut todo = vec![(root, 0usize, false)];
        while let Some((i, depth, close)) = todo.pop() {
            let pad = "  ".repeat(depth.min(MAX_INDENT));
            if close {
                let _ = writeln!(self.text, "{pad}}}");
                continue;
            }
            let n = &self.nodes[i];
            match n.kind {
                NodeKind::Root => {
                    // OFFSET 0 and absolute position channels: both readings of the root (offset
                    // plus channels, or channels alone) then agree.
                    let _ = write!(self.text, "ROOT {}\n{pad}{{\n{pad}  OFFSET ", n.name);
                    push_vec(self.text, &Vector3::zeros(), self.scale);
                    let _ = writeln!(
                        self.text,
                        "\n{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
                    );
                }
                NodeKind::Joint(_) => {
                    let _ = write!(self.text, "{pad}JOINT {}\n{pad}{{\n{pad}  OFFSET ", n.name);
                    push_vec(self.text, &self.offset_from_parent(i), self.scale);
                    let channels = self.order[i].channels();
                    if self.sliding[i] {
                        let _ = writeln!(self.text, "\n{pad}  CHANNELS 6 Xposition Yposition Zposition {channels}");
                    } else {
                        let _ = writeln!(self.text, "\n{pad}  CHANNELS 3 {channels}");
                    }
                }
                NodeKind::End(_) => {
                    let _ = write!(self.text, "{pad}End Site\n{pad}{{\n{pad}  OFFSET ");
                    push_vec(self.text, &self.offset_from_parent(i), self.scale);
                    let _ = writeln!(self.text, "\n{pad}}}");
                    continue;
                }
            }
            self.channel_nodes.push(i);
            todo.push((i, depth, true));
            todo.extend(self.children[i].iter().rev().map(|&c| (c, depth + 1, false)));
        }
    }
}

/// The deepest nesting indented: below it lines keep this indent (BVH readers ignore the
/// whitespace, and a chain thousands of joints deep would otherwise write gigabytes of it).
const MAX_INDENT: usize = 64;

fn push_vec(out: &mut String, v: &Vector3<f64>, scale: f64) {
    let _ = write!(out, "{:.9} {:.9} {:.9}", v.x * scale, v.y * scale, v.z * scale);
}

/// Fails when an OFFSET of the hierarchy text or the frame time is not a finite number.
fn check_hierarchy(text: &str, frame_time: f64) -> std::io::Result<()> {
    check_f64s(&[frame_time], "BVH frame time")?;
    for line in text.lines() {
        let mut t = line.split_whitespace();
        if t.next() == Some("OFFSET") {
            let v: Vec<f64> = t.map(|x| x.parse::<f64>().unwrap_or(f64::NAN)).collect();
            check_f64s(&v, "BVH hierarchy")?;
        }
    }
    Ok(())
}

/// Writes the BVH of `sk`; fails rather than write a non-finite number.
pub fn write(sk: &Skeleton, rig: &Rig, units: BvhUnits, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let scale = units.scale();
    let nodes = &rig.nodes;
    let nn = nodes.len();
    let mut children = vec![Vec::new(); nn];
    for (i, n) in nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            children[p].push(i);
        }
    }
    // Every joint's Euler order: hinges put their axis first.
    let mut order = vec![EulerOrder::ZXY; nn];
    for (i, n) in nodes.iter().enumerate() {
        if let NodeKind::Joint(j) = n.kind
            && let JointKind::Revolute { axis_in_parent, .. } = &sk.joints[j].kind
        {
            let parent_ref = rig.reference_poses()[sk.joints[j].parent];
            order[i] = EulerOrder::for_hinge(&(parent_ref.rotation * axis_in_parent));
        }
    }
    let sliding: Vec<bool> = nodes
        .iter()
        .map(|n| match n.kind {
            NodeKind::Root => true,
            NodeKind::Joint(j) => matches!(sk.joints[j].kind, JointKind::Free),
            NodeKind::End(_) => false,
        })
        .collect();
    let free_nodes = sliding.iter().skip(1).any(|&s| s);
    let mut text = String::with_capacity(128 * nn);
    text.push_str("HIERARCHY\n");
    let mut h = Hierarchy {
        nodes,
        sliding: &sliding,
        children: &children,
        order: &order,
        scale,
        text: &mut text,
        channel_nodes: Vec::new(),
    };
    h.emit(0);
    let channel_nodes = h.channel_nodes;
    let _ = write!(text, "MOTION\nFrames: {}\nFrame Time: {}\n", sk.frame_count, frame_time_text(1.0 / sk.frame_rate));
    check_hierarchy(&text, 1.0 / sk.frame_rate)?;
    out.write_all(text.as_bytes())?;

    // Each segment's rotation since the reference frame, relative to its parent's.
    let reference: Vec<UnitQuaternion<f64>> = rig.reference_poses().iter().map(|p| p.rotation).collect();
    // Every channel node's raw angles at `frame` (radians, each in (−π, π]), and the positions
    // of those with position channels in file order (the root's first: its world position;
    // a free joint's from its parent node, in the parent's frame).
    let raw = |frame: usize| {
        let poses = rig.segment_poses(frame);
        let delta = |i: usize| poses[nodes[i].segment].rotation * reference[nodes[i].segment].inverse();
        let world = if free_nodes { rig.world_at(&poses) } else { Vec::new() };
        let positions: Vec<Vector3<f64>> = channel_nodes
            .iter()
            .filter(|&&i| sliding[i])
            .map(|&i| match nodes[i].parent {
                Some(p) => delta(p).inverse() * (world[i].translation.vector - world[p].translation.vector),
                None => poses[0].translation.vector,
            })
            .collect();
        let angles: Vec<[f64; 3]> = channel_nodes
            .iter()
            .map(|&i| {
                let local = match nodes[i].parent {
                    Some(p) => delta(p).inverse() * delta(i),
                    None => delta(i),
                };
                order[i].angles(&local)
            })
            .collect();
        (angles, positions)
    };
    // Each channel is kept continuous: a frame's angle is its raw angle plus as many full
    // turns as bring it nearest the previous frame's. The turns are whole numbers summed
    // over the frames, so each chunk of frames can be written knowing only the sum before it.
    let turn = std::f64::consts::TAU;
    let turns_between = |before: &[[f64; 3]], after: &[[f64; 3]], turns: &mut [[i64; 3]]| {
        for ((b, a), t) in before.iter().zip(after).zip(turns.iter_mut()) {
            for c in 0..3 {
                t[c] += ((b[c] - a[c]) / turn).round() as i64;
            }
        }
    };
    let nc = channel_nodes.len();
    let nf = sk.frame_count;
    let chunks = nf.div_ceil(super::FRAME_CHUNK);
    let chunk_range = |c: usize| c * super::FRAME_CHUNK..((c + 1) * super::FRAME_CHUNK).min(nf);
    // The turns each chunk adds, from the frame before it to its last frame.
    let added: Vec<Vec<[i64; 3]>> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let range = chunk_range(c);
            let mut turns = vec![[0i64; 3]; nc];
            let mut previous = (range.start > 0).then(|| raw(range.start - 1).0);
            for f in range {
                let (a, _) = raw(f);
                if let Some(p) = &previous {
                    turns_between(p, &a, &mut turns);
                }
                previous = Some(a);
            }
            turns
        })
        .collect();
    let mut before = Vec::with_capacity(chunks);
    let mut sum = vec![[0i64; 3]; nc];
    for add in &added {
        before.push(sum.clone());
        for (s, a) in sum.iter_mut().zip(add) {
            for c in 0..3 {
                s[c] += a[c];
            }
        }
    }
    super::write_chunks(out, chunks, |c, buf| {
        let range = chunk_range(c);
        let mut turns = before[c].clone();
        let mut previous = (range.start > 0).then(|| raw(range.start - 1).0);
        let mut line = String::with_capacity(nc * 40);
        for f in range {
            line.clear();
            let (a, positions) = raw(f);
            if let Some(p) = &previous {
                turns_between(p, &a, &mut turns);
            }
            check_f64s(positions.iter().flat_map(|p| p.iter()), "BVH motion")?;
            let mut positions = positions.iter();
            for (k, (raw_angles, t)) in a.iter().zip(&turns).enumerate() {
                if sliding[channel_nodes[k]]
                    && let Some(p) = positions.next()
                {
                    push_vec(&mut line, p, scale);
                    line.push(' ');
                }
                let mut angles = *raw_angles;
                if f > 0 {
                    for c in 0..3 {
                        angles[c] += turn * t[c] as f64;
                    }
                }
                check_f64s(angles.iter(), "BVH motion")?;
                let _ = write!(
                    line,
                    "{:.6} {:.6} {:.6}",
                    angles[0].to_degrees(),
                    angles[1].to_degrees(),
                    angles[2].to_degrees()
                );
                line.push(if k + 1 == nc { '\n' } else { ' ' });
            }
            buf.extend_from_slice(line.as_bytes());
            previous = Some(a);
        }
        Ok(())
    })
}

/// A frame time in plain decimals (no exponent, which some BVH readers refuse) with at least
/// nine significant digits: 12 decimals, more for times under a millisecond.
fn frame_time_text(seconds: f64) -> String {
    let leading_zeros = if seconds > 0.0 && seconds < 1.0 { (-seconds.log10()).floor() as usize } else { 0 };
    format!("{seconds:.*}", (leading_zeros + 9).max(12))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain 20 000 joints deep (a user's BVH nested so) is written on a thread of 256 KiB
    /// of stack: each joint opened and closed once, in order, its indent capped.
    #[test]
    fn a_deep_chain_is_written_without_recursion() {
        let depth = 20_000;
        let node = |i: usize, kind: NodeKind| RigNode {
            name: format!("j{i}"),
            kind,
            parent: i.checked_sub(1),
            segment: i,
            rest: nalgebra::Isometry3::translation(0.0, i as f64, 0.0),
            length: 1.0,
        };
        let mut nodes: Vec<RigNode> =
            (0..depth).map(|i| node(i, if i == 0 { NodeKind::Root } else { NodeKind::Joint(i - 1) })).collect();
        nodes.push(node(depth, NodeKind::End(0)));
        let children: Vec<Vec<usize>> = (0..=depth).map(|i| if i < depth { vec![i + 1] } else { Vec::new() }).collect();
        let text = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(move || {
                let (sliding, order) = (vec![false; depth + 1], vec![EulerOrder::ZXY; depth + 1]);
                let mut text = String::new();
                let mut h = Hierarchy {
                    nodes: &nodes,
                    sliding: &sliding,
                    children: &children,
                    order: &order,
                    scale: 100.0,
                    text: &mut text,
                    channel_nodes: Vec::new(),
                };
                h.emit(0);
                assert_eq!(h.channel_nodes, (0..depth).collect::<Vec<_>>());
                text
            })
            .expect("a thread")
            .join()
            .expect("written");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.iter().filter(|l| l.trim_start().starts_with("JOINT j")).count(), depth - 1);
        assert_eq!(lines.iter().filter(|l| l.trim() == "{").count(), depth + 1);
        assert_eq!(lines.iter().filter(|l| l.trim() == "}").count(), depth + 1);
        assert_eq!(lines[lines.len() - 1], "}");
        assert!(lines.iter().all(|l| l.len() - l.trim_start().len() <= 2 * MAX_INDENT + 2));
        let j5 = lines.iter().position(|l| l.trim() == "JOINT j5").expect("j5");
        assert_eq!(lines[j5], format!("{}JOINT j5", "  ".repeat(5)));
        assert_eq!(lines[j5 + 2].trim(), "OFFSET 0.000000000 100.000000000 0.000000000");
    }

    #[test]
    fn frame_times_keep_nine_significant_digits() {
        assert_eq!(frame_time_text(1.0 / 60.0), "0.016666666667");
        assert_eq!(frame_time_text(1.0 / 120.0), "0.008333333333");
        assert_eq!(frame_time_text(1e-6), "0.000001000000000");
        assert_eq!(frame_time_text(1.0 / 3e5), "0.00000333333333");
        assert_eq!(frame_time_text(1000.0), "1000.000000000000");
    }
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn euler_angles_rebuild_the_rotation(x in -3.0..3.0f64, y in -3.0..3.0f64, z in -3.0..3.0f64, o in 0usize..6) {
            let orders = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
            let order = EulerOrder(orders[o]);
            let q = UnitQuaternion::from_scaled_axis(Vector3::new(x, y, z) * 0.5);
            let back = order.rotation(&order.angles(&q));
            prop_assert!(back.angle_to(&q) < 1e-9, "{:?} {:?}", order, q);
        }
    }

    #[test]
    fn a_hinge_about_its_first_axis_stays_away_from_gimbal_lock() {
        let axis = Vector3::new(0.98, 0.1, -0.17).normalize();
        let order = EulerOrder::for_hinge(&axis);
        for deg in [0.0, 45.0, 90.0, 135.0] {
            let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), f64::to_radians(deg));
            let a = order.angles(&q);
            assert!(a[1].abs() < 30f64.to_radians(), "{deg}: middle angle {:?}", a);
            assert_relative_eq!(order.rotation(&a).angle_to(&q), 0.0, epsilon = 1e-12);
        }
    }
}
