//! Synthetic captures of a known skeleton: the ground truth for tests and benchmarks.
//!
//! The subject has random proportions and joint axes (from the seed), walks a curved path
//! while turning and bobbing, and moves every joint through a smooth range of motion. Each
//! segment is "measured" by a frame offset from its joints as a marker cluster is, with
//! Gaussian noise, optional outliers (glitches) and optional gaps.

use crate::capture::{Capture, Poses, SegmentTrack};
use crate::skeleton::{JointKind, SegmentFit, Skeleton, SolvedEnd, SolvedJoint};
use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use std::f64::consts::{PI, TAU};
use std::path::PathBuf;

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    pub frames: usize,
    pub fps: f64,
    pub seed: u64,
    /// Translation noise σ per axis, in millimetres.
    pub noise_mm: f64,
    /// Rotation noise σ per axis, in degrees.
    pub noise_deg: f64,
    /// The share of segment samples displaced by 3–10 cm and turned by 10–30°.
    pub outliers: f64,
    /// How many gaps (5–30 frames of one segment missing).
    pub gaps: usize,
    /// When set, every joint moves at most this many degrees from its rest pose per axis.
    pub range_deg: Option<f64>,
    /// Every hinge axis perpendicular to the bones on either side of it (its previous joint
    /// and its next joint or chain end lie in the plane of the hinge's motion), as keypoints
    /// at joint centres need: an axis tilted towards a bone turns nothing that joint centres
    /// can show.
    pub planar_hinges: bool,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        GenerateOptions {
            frames: 300,
            fps: 60.0,
            seed: 1,
            noise_mm: 0.0,
            noise_deg: 0.0,
            outliers: 0.0,
            gaps: 0,
            range_deg: None,
            planar_hinges: false,
        }
    }
}

/// A generated capture and the true skeleton behind it.
pub struct Generated {
    pub capture: Capture,
    pub truth: Skeleton,
    /// Per segment, its end point in its own frame (the head's top, a hand's or foot's tip;
    /// the origin for segments inside a chain), in metres.
    pub end_points: Vec<Vector3<f64>>,
}

/// The rest-pose layout of one joint: its point in world at rest, its axis (revolute), and its
/// range of motion (degrees).
struct JointLayout {
    point: Vector3<f64>,
    axis: Vector3<f64>,
    /// Revolute: (lowest, highest) angle; spherical: amplitude per axis.
    range: (f64, f64),
}

fn unit_random(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal));
        if let Some(u) = v.try_normalize(1e-6) {
            return u;
        }
    }
}

/// `axis` turned by a random angle of up to `max_deg` degrees.
fn tilt(rng: &mut ChaCha8Rng, axis: Vector3<f64>, max_deg: f64) -> Vector3<f64> {
    let perp = unit_random(rng).cross(&axis).normalize();
    let angle = rng.random_range(0.0..max_deg).to_radians();
    UnitQuaternion::from_axis_angle(&Unit::new_normalize(perp), angle) * axis
}

/// Rest layout of the human topologies (Y up, facing +Z, left is +X), scaled at random.
fn human_layout(topo: &Topology, rng: &mut ChaCha8Rng) -> Option<(Vec<JointLayout>, Vec<Vector3<f64>>)> {
    let body = rng.random_range(0.9..1.1);
    let mut s = || body * rng.random_range(0.92..1.08);
    let (neck, head_top) = (0.20 * s(), 0.22 * s());
    let (sh_x, sh_y) = (0.17 * s(), 0.15 * s());
    let (upper, fore, hand) = (0.29 * s(), 0.26 * s(), 0.09 * s());
    let (hip_x, hip_y) = (0.09 * s(), -0.48 * s());
    let (thigh, shank, foot) = (0.43 * s(), 0.42 * s(), 0.15 * s());
    let spine = -0.26 * s();
    let mut joints = Vec::new();
    let mut ends = vec![Vector3::zeros(); topo.segments.len()];
    for tj in &topo.joints {
        let side = if tj.name.starts_with("right_") { -1.0 } else { 1.0 };
        let limb = tj.name.trim_start_matches("left_").trim_start_matches("right_");
        let x = Vector3::x();
        let (point, axis, range) = match limb {
            "spine" => (Vector3::new(0.0, spine, 0.0), x, (0.0, 25.0)),
            "neck" => (Vector3::new(0.0, neck, 0.0), x, (0.0, 35.0)),
            "shoulder" => (Vector3::new(side * sh_x, sh_y, 0.0), x, (0.0, 55.0)),
            "elbow" => (Vector3::new(side * (sh_x + 0.02), sh_y - upper, 0.0), tilt(rng, x, 10.0), (5.0, 130.0)),
            "wrist" => {
                let axis = tilt(rng, UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.4 * side) * x, 12.0);
                (Vector3::new(side * (sh_x + 0.03), sh_y - upper - fore, 0.01), axis, (-50.0, 50.0))
            }
            "hip" => (Vector3::new(side * hip_x, hip_y, 0.0), x, (0.0, 45.0)),
            "knee" => (Vector3::new(side * hip_x, hip_y - thigh, 0.0), tilt(rng, x, 8.0), (0.0, 110.0)),
            "ankle" => (Vector3::new(side * hip_x, hip_y - thigh - shank, -0.01), tilt(rng, x, 10.0), (-30.0, 30.0)),
            _ => return None,
        };
        joints.push(JointLayout {
            point,
            axis: if side < 0.0 { Vector3::new(axis.x, -axis.y, -axis.z) } else { axis },
            range,
        });
    }
    for (i, name) in topo.segments.iter().enumerate() {
        let side = if name.starts_with("right_") { -1.0 } else { 1.0 };
        let j = topo.parent_joint[i];
        ends[i] = match name.trim_start_matches("left_").trim_start_matches("right_") {
            "head" => Vector3::new(0.0, neck + head_top, 0.02),
            "hand" => joints[j?].point + Vector3::new(side * 0.005, -hand, 0.0),
            "foot" => joints[j?].point + Vector3::new(0.0, -0.05, foot),
            _ => Vector3::zeros(),
        };
    }
    Some((joints, ends))
}

/// A random tree layout for a topology file: each joint 15–35 cm from the one before it.
fn random_layout(topo: &Topology, rng: &mut ChaCha8Rng) -> (Vec<JointLayout>, Vec<Vector3<f64>>) {
    let mut joints: Vec<JointLayout> = Vec::new();
    for (j, tj) in topo.joints.iter().enumerate() {
        let base = topo.previous_joint(j).map(|p| joints[p].point).unwrap_or_else(Vector3::zeros);
        let point = base + unit_random(rng) * rng.random_range(0.15..0.35);
        let range = match tj.kind {
            JointType::Spherical | JointType::Free => (0.0, 40.0),
            JointType::Revolute => (-45.0, 45.0),
            JointType::Fixed => (0.0, 0.0),
        };
        joints.push(JointLayout { point, axis: unit_random(rng), range });
    }
    let mut ends = vec![Vector3::zeros(); topo.segments.len()];
    for (s, end) in ends.iter_mut().enumerate() {
        if let Some(j) = topo.parent_joint[s] {
            *end = joints[j].point + unit_random(rng) * rng.random_range(0.1..0.2);
        }
    }
    (joints, ends)
}

/// A smooth random signal in [−1, 1]: three sinusoids of 0.1–0.6 Hz.
struct Wave {
    parts: [(f64, f64, f64); 3],
}

impl Wave {
    fn new(rng: &mut ChaCha8Rng) -> Wave {
        let mut parts = [(0.0, 0.0, 0.0); 3];
        let mut total = 0.0;
        for p in &mut parts {
            *p = (rng.random_range(0.3..1.0), rng.random_range(0.1..0.6), rng.random_range(0.0..TAU));
            total += p.0;
        }
        for p in &mut parts {
            p.0 /= total;
        }
        Wave { parts }
    }
    fn at(&self, t: f64) -> f64 {
        self.parts.iter().map(|(a, f, ph)| a * (TAU * f * t + ph).sin()).sum()
    }
}

/// Generates a capture of `topo` and its truth.
pub fn generate(topo: &Topology, opts: &GenerateOptions) -> Generated {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (mut layout, mut ends) = human_layout(topo, &mut rng).unwrap_or_else(|| random_layout(topo, &mut rng));
    if opts.planar_hinges {
        make_hinges_planar(topo, &mut layout, &mut ends);
    }
    let ns = topo.segments.len();
    let nj = topo.joints.len();

    // Measured frames: a random orientation, the origin near the middle of the segment and
    // 3–6 cm off the line between its joints, as a marker cluster on the skin.
    let mut rest: Vec<Isometry3<f64>> = Vec::with_capacity(ns);
    for s in 0..ns {
        let start = topo.parent_joint[s].map(|j| layout[j].point).unwrap_or_else(Vector3::zeros);
        let next: Vec<Vector3<f64>> = topo.child_joints[s].iter().map(|&j| layout[j].point).collect();
        let end = if next.is_empty() { ends[s] } else { next.iter().sum::<Vector3<f64>>() / next.len() as f64 };
        let mid = if topo.parent_joint[s].is_some() { 0.5 * (start + end) } else { start };
        let offset = unit_random(&mut rng) * rng.random_range(0.03..0.06);
        let rot =
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(unit_random(&mut rng)), rng.random_range(0.0..PI));
        rest.push(Isometry3::from_parts(Translation3::from(mid + offset), rot));
    }
    // True joint geometry in the segments' frames.
    let mut geometry: Vec<(JointKind, Vector3<f64>, Vector3<f64>)> = Vec::with_capacity(nj);
    for (j, tj) in topo.joints.iter().enumerate() {
        let (p, c) = (&rest[tj.parent], &rest[tj.child]);
        let point = Point3::from(layout[j].point);
        let mut u = (p.inverse() * point).coords;
        let mut v = (c.inverse() * point).coords;
        let kind = match tj.kind {
            JointType::Spherical => JointKind::Spherical,
            JointType::Revolute => {
                let a_p = p.rotation.inverse() * layout[j].axis;
                let a_c = c.rotation.inverse() * layout[j].axis;
                // SPEC: the point on the axis nearest the previous joint's point.
                let prev = topo.previous_joint(j).map(|q| geometry[q].2).unwrap_or_else(Vector3::zeros);
                let shift = a_p.dot(&(prev - u));
                u += shift * a_p;
                v += shift * a_c;
                JointKind::Revolute {
                    axis_in_parent: a_p,
                    axis_in_child: a_c,
                    zero_rotation: p.rotation.inverse() * c.rotation,
                }
            }
            JointType::Fixed => {
                // SPEC: a fixed joint's point is its child's origin.
                u = (p.inverse() * Point3::from(c.translation.vector)).coords;
                v = Vector3::zeros();
                JointKind::Fixed { rotation: p.rotation.inverse() * c.rotation }
            }
            JointType::Free => {
                // A free joint's point is its child's origin too; it slides from there.
                u = (p.inverse() * Point3::from(c.translation.vector)).coords;
                v = Vector3::zeros();
                JointKind::Free
            }
        };
        geometry.push((kind, u, v));
    }
    let range_cap = opts.range_deg.map(f64::to_radians);
    let spherical_waves: Vec<[Wave; 3]> =
        (0..nj).map(|_| [Wave::new(&mut rng), Wave::new(&mut rng), Wave::new(&mut rng)]).collect();
    let hinge_waves: Vec<Wave> = (0..nj).map(|_| Wave::new(&mut rng)).collect();
    // A free joint's slide, from a stream of its own: topologies without one draw as before.
    let mut slide_rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x0073_6c69_6465);
    let slide_waves: Vec<[Wave; 3]> = (0..nj)
        .map(|j| {
            let free = topo.joints[j].kind == JointType::Free;
            std::array::from_fn(|_| if free { Wave::new(&mut slide_rng) } else { Wave { parts: [(0.0, 0.0, 0.0); 3] } })
        })
        .collect();
    let mut rel_trans = vec![Vec::with_capacity(opts.frames); nj];
    let root_phase = rng.random_range(0.0..TAU);
    let walk_radius = rng.random_range(2.0..4.0);
    let root_waves = [Wave::new(&mut rng), Wave::new(&mut rng), Wave::new(&mut rng)];
    let root_rest = rest[0];

    let nf = opts.frames;
    let mut root_poses = Vec::with_capacity(nf);
    let mut rel_rot = vec![Vec::with_capacity(nf); nj];
    let mut hinge = vec![Vec::with_capacity(nf); nj];
    let mut tracks: Vec<Poses> = (0..ns).map(|_| Poses::with_capacity(nf)).collect();
    // Glitches and gaps draw from streams of their own, so that the same seed gives the same
    // noise with and without them.
    let mut glitch_rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x6c69_7463_6865_7321);
    let mut gap_rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x0067_6170_7321);
    let n_t = Normal::new(0.0, (opts.noise_mm * 1e-3).max(0.0)).expect("finite noise");
    let n_r = Normal::new(0.0, opts.noise_deg.to_radians().max(0.0)).expect("finite noise");
    for f in 0..nf {
        let t = f as f64 / opts.fps;
        // Walk a circle at about 1 m/s, turning with it, bobbing and swaying.
        let phase = root_phase + t / walk_radius;
        let pos = Vector3::new(walk_radius * phase.cos(), 1.3 + 0.03 * root_waves[0].at(t), walk_radius * phase.sin());
        let sway = UnitQuaternion::from_euler_angles(0.15 * root_waves[1].at(t), 0.0, 0.15 * root_waves[2].at(t));
        let heading = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -phase);
        let root = Isometry3::from_parts(Translation3::from(pos), heading * sway) * root_rest;
        let mut poses = vec![root; ns];
        for (j, tj) in topo.joints.iter().enumerate() {
            let (kind, u, v) = &geometry[j];
            let parent_rest = rest[tj.parent].rotation;
            let mut point = *u;
            let q = match kind {
                JointKind::Free => {
                    let amp = layout[j].range.1.to_radians();
                    let amp = range_cap.map_or(amp, |c| amp.min(c));
                    let w = Vector3::from_fn(|k, _| amp * spherical_waves[j][k].at(t));
                    // Up to 0.5 m each way along world-at-rest axes, from its rest place.
                    let slide = Vector3::from_fn(|k, _| 0.5 * (slide_waves[j][k].at(t) - slide_waves[j][k].at(0.0)));
                    point = u + parent_rest.inverse() * slide;
                    rel_trans[j].push(point);
                    hinge[j].push(0.0);
                    UnitQuaternion::from_scaled_axis(parent_rest.inverse() * w)
                        * parent_rest.inverse()
                        * rest[tj.child].rotation
                }
                JointKind::Spherical => {
                    let amp = layout[j].range.1.to_radians();
                    let amp = range_cap.map_or(amp, |c| amp.min(c));
                    // Rotation vector in world-at-rest axes, carried into the parent's frame.
                    let w = Vector3::from_fn(|k, _| amp * spherical_waves[j][k].at(t));
                    let q = UnitQuaternion::from_scaled_axis(parent_rest.inverse() * w)
                        * parent_rest.inverse()
                        * rest[tj.child].rotation;
                    hinge[j].push(0.0);
                    q
                }
                JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                    let (lo, hi) = (layout[j].range.0.to_radians(), layout[j].range.1.to_radians());
                    let (mid, mut half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                    if let Some(c) = range_cap {
                        half = half.min(c);
                    }
                    let th = mid + half * hinge_waves[j].at(t);
                    hinge[j].push(th);
                    UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis_in_parent), th) * zero_rotation
                }
                JointKind::Fixed { rotation } => {
                    hinge[j].push(0.0);
                    *rotation
                }
            };
            rel_rot[j].push(q);
            poses[tj.child] = poses[tj.parent] * Isometry3::from_parts(Translation3::from(point - q * v), q);
        }
        root_poses.push(Some(root));
        for s in 0..ns {
            let p = poses[s];
            let mut rot = UnitQuaternion::from_scaled_axis(Vector3::from_fn(|_, _| n_r.sample(&mut rng))) * p.rotation;
            let mut pos = p.translation.vector + Vector3::from_fn(|_, _| n_t.sample(&mut rng));
            if glitch_rng.random::<f64>() < opts.outliers {
                pos += unit_random(&mut glitch_rng) * glitch_rng.random_range(0.03..0.10);
                let axis = Unit::new_normalize(unit_random(&mut glitch_rng));
                rot = UnitQuaternion::from_axis_angle(&axis, glitch_rng.random_range(10.0..30.0f64).to_radians()) * rot;
            }
            tracks[s].push(Some(Isometry3::from_parts(Translation3::from(pos), rot)));
        }
    }
    for _ in 0..opts.gaps {
        if nf < 10 {
            break;
        }
        let s = gap_rng.random_range(0..ns);
        let len = gap_rng.random_range(5..=30.min(nf / 2));
        let start = gap_rng.random_range(0..nf - len);
        for f in start..start + len {
            tracks[s].set(f, None);
        }
    }
    let capture = Capture {
        source: PathBuf::from("generated"),
        frame_rate: opts.fps,
        frame_count: nf,
        segments: topo
            .segments
            .iter()
            .zip(tracks)
            .map(|(name, poses)| SegmentTrack { name: name.clone(), poses })
            .collect(),
    };
    let joints = topo
        .joints
        .iter()
        .enumerate()
        .zip(geometry)
        .map(|((j, tj), (kind, u, v))| SolvedJoint {
            type_choice: None,
            name: tj.name.clone(),
            parent: tj.parent,
            child: tj.child,
            chain: topo.chain_of(j).to_owned(),
            hinge_angles: if matches!(kind, JointKind::Revolute { .. }) {
                std::mem::take(&mut hinge[j])
            } else {
                Vec::new()
            },
            relative_rotations: if matches!(kind, JointKind::Spherical | JointKind::Free) {
                std::mem::take(&mut rel_rot[j])
            } else {
                Vec::new()
            },
            relative_translations: std::mem::take(&mut rel_trans[j]),
            kind,
            center_in_parent: u,
            center_in_child: v,
            residual_rms_m: 0.0,
        })
        .collect();
    let truth = Skeleton {
        frame_rate: opts.fps,
        frame_count: nf,
        reference_frame: 0,
        joints,
        // SPEC: a chain ends at its last segment's origin unless the topology says otherwise.
        ends: SolvedEnd::of_topology(topo),
        topology: topo.clone(),
        root_poses,
        segment_fit: vec![SegmentFit::default(); ns],
        warnings: Vec::new(),
        notes: Vec::new(),
        diagnostics: Default::default(),
        roles: Default::default(),
        characters: Vec::new(),
        source_names: Default::default(),
    };
    let end_points = (0..ns).map(|s| (rest[s].inverse() * Point3::from(ends[s])).coords).collect();
    Generated { capture, truth, end_points }
}

/// Turns each hinge axis perpendicular to the bone before it and moves the rest of the chain
/// so that the bone after it is perpendicular too (lengths kept), joint by joint from the root.
fn make_hinges_planar(topo: &Topology, layout: &mut [JointLayout], ends: &mut [Vector3<f64>]) {
    for j in 0..topo.joints.len() {
        if topo.joints[j].kind != JointType::Revolute {
            continue;
        }
        let prev = topo.previous_joint(j).map(|p| layout[p].point).unwrap_or_else(Vector3::zeros);
        let here = layout[j].point;
        if let Some(u) = (here - prev).try_normalize(1e-9) {
            let a = layout[j].axis - u * layout[j].axis.dot(&u);
            layout[j].axis = a.try_normalize(1e-9).unwrap_or(layout[j].axis);
        }
        let a = layout[j].axis;
        let child = topo.joints[j].child;
        let next = topo.child_joints[child].first().map(|&k| layout[k].point).unwrap_or(ends[child]);
        let bone = next - here;
        let flat = bone - a * a.dot(&bone);
        let Some(dir) = flat.try_normalize(1e-9) else { continue };
        let shift = here + dir * bone.norm() - next;
        // Everything below the child segment moves with the next point.
        let mut below = vec![child];
        let mut k = 0;
        while k < below.len() {
            for &c in &topo.child_joints[below[k]] {
                layout[c].point += shift;
                below.push(topo.joints[c].child);
            }
            k += 1;
        }
        for &s in &below {
            if topo.child_joints[s].is_empty() {
                ends[s] += shift;
            }
        }
    }
}

/// What `generate` writes as points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointKind {
    /// Keypoints at the joint centres and chain ends, labelled by joint (`left_knee`) and
    /// `SEGMENT_end`.
    Keypoints,
    /// Three or four markers per segment, 3–8 cm off its bone, labelled `SEGMENT_M1`...
    Markers,
}

/// Point trajectories of a generated capture and the truth behind them.
pub struct GeneratedPoints {
    pub points: crate::input::points::Points,
    /// The true skeleton; its chain ends are the true end points.
    pub truth: Skeleton,
    /// The same motion as segment poses (noise as `opts` says), for comparisons.
    pub poses: Capture,
}

/// Generates point trajectories of `topo`: each point gets Gaussian noise of `opts.noise_mm`
/// per axis, `opts.outliers` of the samples jump by 3–10 cm and `dropouts` of them are left
/// out. Keypoints come with hinges made planar (see [`GenerateOptions::planar_hinges`]).
pub fn generate_points(topo: &Topology, opts: &GenerateOptions, kind: PointKind, dropouts: f64) -> GeneratedPoints {
    let mut o = opts.clone();
    if kind == PointKind::Keypoints {
        o.planar_hinges = true;
    }
    let g = generate(topo, &o);
    let mut truth = g.truth;
    for e in &mut truth.ends {
        e.point_in_segment = g.end_points[e.segment];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x706f_696e_7473);
    // Each point: (label, segment, point in the segment's frame).
    let mut defs: Vec<(String, usize, Vector3<f64>)> = Vec::new();
    match kind {
        PointKind::Keypoints => {
            for j in &truth.joints {
                // A free joint's point moves in its parent: it is fixed only in the child.
                let (s, p) = if j.kind == JointKind::Free {
                    (j.child, j.center_in_child)
                } else {
                    (j.parent, j.center_in_parent)
                };
                defs.push((j.name.clone(), s, p));
            }
            for e in &truth.ends {
                defs.push((format!("{}_end", topo.segments[e.segment]), e.segment, e.point_in_segment));
            }
        }
        PointKind::Markers => {
            for s in 0..topo.segments.len() {
                let start = topo.parent_joint[s].map(|j| truth.joints[j].center_in_child);
                let next: Vec<Vector3<f64>> =
                    topo.child_joints[s].iter().map(|&j| truth.joints[j].center_in_parent).collect();
                let end = if next.is_empty() {
                    g.end_points[s]
                } else {
                    next.iter().sum::<Vector3<f64>>() / next.len() as f64
                };
                let start = start.unwrap_or(end);
                let axis = (end - start).try_normalize(1e-9).unwrap_or_else(Vector3::y);
                let n = rng.random_range(3..=4);
                // Spread around the bone and along it, as clusters are laid out: no three in a line.
                let side = axis.cross(&if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::z() }).normalize();
                let turn0 = rng.random_range(0.0..TAU);
                for k in 0..n {
                    let turn = turn0 + TAU * k as f64 / n as f64 + rng.random_range(-0.3..0.3);
                    let off = UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), turn) * side;
                    let t = 0.2 + 0.6 * (k as f64 + rng.random_range(0.0..1.0)) / n as f64;
                    let mut p = start + (end - start) * t + off * rng.random_range(0.04..0.08);
                    if topo.parent_joint[s].is_none() {
                        p += axis * rng.random_range(-0.04..0.04);
                    }
                    defs.push((format!("{}_M{}", topo.segments[s], k + 1), s, p));
                }
            }
        }
    }
    let nf = opts.frames;
    let noise = Normal::new(0.0, (opts.noise_mm * 1e-3).max(0.0)).expect("finite noise");
    let mut positions = vec![Vec::with_capacity(nf); defs.len()];
    for f in 0..nf {
        let poses = truth.segment_poses(f).expect("generated frames are solved");
        for (k, (_, s, local)) in defs.iter().enumerate() {
            let mut p = (poses[*s] * Point3::from(*local)).coords + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            if rng.random::<f64>() < opts.outliers {
                p += unit_random(&mut rng) * rng.random_range(0.03..0.10);
            }
            let dropped = rng.random::<f64>() < dropouts;
            positions[k].push((!dropped).then_some(p));
        }
    }
    let points = crate::input::points::Points {
        source: PathBuf::from("generated"),
        labels: defs.into_iter().map(|d| d.0).collect(),
        positions,
        frame_rate: opts.fps,
        frames: nf,
        units: Some((1.0, "m".into())),
        y_up: Some(true),
        notes: Vec::new(),
    };
    GeneratedPoints { points, truth, poses: g.capture }
}
