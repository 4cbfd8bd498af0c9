//! Synthesis from point trajectories, scored against generated truth: keypoints at joint
//! centres (markerless) and marker clusters (optical).

use kinsynth::generate::{GenerateOptions, GeneratedPoints, PointKind, generate_points};
use kinsynth::input::point_sets::assign;
use kinsynth::skeleton::{JointKind, Skeleton};
use kinsynth::synth::{points, solve};
use kinsynth::topology::Topology;
use nalgebra::Vector3;

/// Solves generated points as `kinsynth solve` does.
fn solve_points(g: &GeneratedPoints) -> Skeleton {
    let (roles, note) = assign(&g.points.labels, None);
    assert!(note.contains("kinsynth"), "{note}");
    let topo = Topology::human_pelvis();
    let pc = points::to_capture(&g.points, &roles, &topo).expect("points pose the skeleton");
    solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable")
}

/// RMS over joints and frames of the distance between solved and true joint positions.
fn joint_rms(solved: &Skeleton, truth: &Skeleton) -> f64 {
    let (mut s2, mut n) = (0.0, 0usize);
    for f in 0..truth.frame_count {
        let (Some(a), Some(b)) = (solved.joint_positions(f), truth.joint_positions(f)) else { continue };
        for (j, tj) in truth.joints.iter().enumerate() {
            if let Some(k) = solved.joints.iter().position(|x| x.name == tj.name) {
                s2 += (a[k] - b[j]).norm_squared();
                n += 1;
            }
        }
    }
    (s2 / n as f64).sqrt()
}

/// RMS over joint keypoints and seen frames of the raw keypoints' error.
fn raw_rms(g: &GeneratedPoints) -> f64 {
    let (mut s2, mut n) = (0.0, 0usize);
    for f in 0..g.truth.frame_count {
        let truth = g.truth.joint_positions(f).unwrap();
        for (j, tj) in g.truth.joints.iter().enumerate() {
            let k = g.points.labels.iter().position(|l| *l == tj.name).unwrap();
            if let Some(p) = g.points.positions[k][f] {
                s2 += (p - truth[j].coords).norm_squared();
                n += 1;
            }
        }
    }
    (s2 / n as f64).sqrt()
}

/// Link lengths by (from, to): consecutive joint points, and the last joint to the chain end.
fn links(sk: &Skeleton) -> Vec<(String, f64)> {
    let topo = &sk.topology;
    let mut out = Vec::new();
    for (j, joint) in sk.joints.iter().enumerate() {
        if let Some(p) = topo.previous_joint(j) {
            let len = (joint.center_in_parent - sk.joints[p].center_in_child).norm();
            out.push((format!("{}-{}", sk.joints[p].name, joint.name), len));
        }
    }
    for e in &sk.ends {
        if let Some(j) = topo.parent_joint[e.segment] {
            out.push((
                format!("{}-end", sk.joints[j].name),
                (e.point_in_segment - sk.joints[j].center_in_child).norm(),
            ));
        }
    }
    out
}

/// Largest difference between same-named link lengths.
fn worst_length_error(solved: &Skeleton, truth: &Skeleton) -> f64 {
    let t = links(truth);
    links(solved)
        .iter()
        .filter_map(|(name, l)| t.iter().find(|(n, _)| n == name).map(|(_, lt)| (l - lt).abs()))
        .fold(0.0, f64::max)
}

/// The angle between the solved and the true hinge axis in the parent segment's frame (sign-
/// free), the solved frame carried onto the true one by their mean rotation over the frames.
fn axis_error(solved: &Skeleton, truth: &Skeleton, joint: &str) -> f64 {
    let find = |sk: &Skeleton| sk.joints.iter().find(|j| j.name == joint).cloned();
    let (Some(a), Some(b)) = (find(solved), find(truth)) else { return f64::NAN };
    let (JointKind::Revolute { axis_in_parent: aa, .. }, JointKind::Revolute { axis_in_parent: ab, .. }) =
        (&a.kind, &b.kind)
    else {
        return f64::NAN;
    };
    let mut sum = nalgebra::Vector4::zeros();
    let mut first: Option<nalgebra::UnitQuaternion<f64>> = None;
    for f in 0..truth.frame_count {
        let (Some(ps), Some(pt)) = (solved.segment_poses(f), truth.segment_poses(f)) else { continue };
        let q = pt[b.parent].rotation.inverse() * ps[a.parent].rotation;
        let r = *first.get_or_insert(q);
        let c = q.coords * q.coords.dot(&r.coords).signum();
        sum += c;
    }
    let offset = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(sum));
    (offset * aa).normalize().dot(&ab.normalize()).abs().min(1.0).acos()
}

/// Mean over frames of the angle between the solved and the true hinge axis in world (sign-free).
fn axis_error_per_frame(solved: &Skeleton, truth: &Skeleton, joint: &str) -> f64 {
    let world = |sk: &Skeleton, f: usize| -> Option<Vector3<f64>> {
        let j = sk.joints.iter().find(|j| j.name == joint)?;
        let JointKind::Revolute { axis_in_parent, .. } = &j.kind else { return None };
        Some(sk.segment_poses(f)?[j.parent].rotation * axis_in_parent)
    };
    let (mut sum, mut n) = (0.0, 0.0);
    for f in 0..truth.frame_count {
        if let (Some(a), Some(b)) = (world(solved, f), world(truth, f)) {
            sum += a.normalize().dot(&b.normalize()).abs().min(1.0).acos();
            n += 1.0;
        }
    }
    sum / n
}

#[test]
fn keypoints_at_joint_centres_beat_the_raw_keypoints() {
    println!(
        "seed | raw keypoints RMS mm | solved joints RMS mm | ratio | worst length error mm | worst knee/elbow axis deg"
    );
    for seed in [1, 2, 3] {
        let opts = GenerateOptions { frames: 600, seed, noise_mm: 10.0, ..Default::default() };
        let g = generate_points(&Topology::human_pelvis(), &opts, PointKind::Keypoints, 0.05);
        let sk = solve_points(&g);
        let (raw, solved) = (raw_rms(&g), joint_rms(&sk, &g.truth));
        let lengths = worst_length_error(&sk, &g.truth);
        let axes = ["left_knee", "right_knee", "left_elbow", "right_elbow"]
            .iter()
            .map(|j| axis_error(&sk, &g.truth, j).to_degrees())
            .fold(0.0, f64::max);
        let per_frame = ["left_knee", "right_knee", "left_elbow", "right_elbow"]
            .iter()
            .map(|j| axis_error_per_frame(&sk, &g.truth, j).to_degrees())
            .fold(0.0, f64::max);
        println!(
            "{seed} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {:.2}",
            raw * 1e3,
            solved * 1e3,
            solved / raw,
            lengths * 1e3,
            axes,
            per_frame
        );
        assert!(solved <= 0.6 * raw, "seed {seed}: solved {solved} vs raw {raw}");
        assert!(lengths <= 0.003, "seed {seed}: a length is {lengths} m off");
        assert!(axes <= 3.0, "seed {seed}: a knee or elbow axis is {axes}° off");
    }
}

/// RMS over frames of the position error of one joint.
fn joint_position_rms(solved: &Skeleton, truth: &Skeleton, joint: &str) -> f64 {
    let (Some(a), Some(b)) =
        (solved.joints.iter().position(|j| j.name == joint), truth.joints.iter().position(|j| j.name == joint))
    else {
        return f64::NAN;
    };
    let (mut s2, mut n) = (0.0, 0.0);
    for f in 0..truth.frame_count {
        if let (Some(p), Some(q)) = (solved.joint_positions(f), truth.joint_positions(f)) {
            s2 += (p[a] - q[b]).norm_squared();
            n += 1.0;
        }
    }
    (s2 / n).sqrt()
}

/// RMS over joints and frames of the joint position error, where a revolute joint's error is
/// the distance of the true point from the solved axis line (where along its axis a hinge's
/// point sits is a convention: SPEC's point nearest the previous joint).
fn joint_line_rms(solved: &Skeleton, truth: &Skeleton) -> f64 {
    let (mut s2, mut n) = (0.0, 0usize);
    for f in 0..truth.frame_count {
        let (Some(a), Some(b), Some(poses)) =
            (solved.joint_positions(f), truth.joint_positions(f), solved.segment_poses(f))
        else {
            continue;
        };
        for (j, tj) in truth.joints.iter().enumerate() {
            let Some(k) = solved.joints.iter().position(|x| x.name == tj.name) else { continue };
            let d = b[j] - a[k];
            let d = match &solved.joints[k].kind {
                JointKind::Revolute { axis_in_parent, .. } => {
                    let ax = (poses[solved.joints[k].parent].rotation * axis_in_parent).normalize();
                    d - ax * ax.dot(&d)
                }
                JointKind::Spherical | JointKind::Fixed { .. } | JointKind::Free => d,
            };
            s2 += d.norm_squared();
            n += 1;
        }
    }
    (s2 / n as f64).sqrt()
}

/// For a hinge: the RMS over frames of the solved point's error along the solved axis, and
/// the lever of that error, the true distance from the previous joint's point to the hinge's.
/// SPEC puts a hinge's point on its axis nearest the previous joint's point, so an axis off by
/// a small angle ε moves the point along the axis by up to ε times that lever.
fn along_axis(solved: &Skeleton, truth: &Skeleton, joint: &str) -> (f64, f64) {
    let (Some(a), Some(b)) =
        (solved.joints.iter().position(|j| j.name == joint), truth.joints.iter().position(|j| j.name == joint))
    else {
        return (f64::NAN, f64::NAN);
    };
    let JointKind::Revolute { axis_in_parent, .. } = &solved.joints[a].kind else { return (f64::NAN, f64::NAN) };
    let prev = truth.topology.previous_joint(b).expect("every hinge here has a joint before it");
    let (mut s2, mut lever, mut n) = (0.0, 0.0, 0.0);
    for f in 0..truth.frame_count {
        let (Some(p), Some(q), Some(poses)) =
            (solved.joint_positions(f), truth.joint_positions(f), solved.segment_poses(f))
        else {
            continue;
        };
        let ax = (poses[solved.joints[a].parent].rotation * axis_in_parent).normalize();
        s2 += ax.dot(&(p[a] - q[b])).powi(2);
        lever += (q[b] - q[prev]).norm();
        n += 1.0;
    }
    ((s2 / n).sqrt(), lever / n)
}

#[test]
fn marker_clusters_solve_as_well_as_poses() {
    println!(
        "seed | joints RMS mm (revolute: from the axis line) | same, pose path | revolute axes RMS deg | worst axis deg | spherical RMS mm | same, pose path"
    );
    for seed in [1, 2, 3] {
        let opts = GenerateOptions { frames: 600, seed, noise_mm: 2.0, noise_deg: 1.0, ..Default::default() };
        let g = generate_points(&Topology::human_pelvis(), &opts, PointKind::Markers, 0.0);
        let sk = solve_points(&g);
        let pose = solve(&g.poses, &Topology::human_pelvis(), &Default::default()).expect("solvable");
        let rms = joint_line_rms(&sk, &g.truth);
        let axes: Vec<f64> = g
            .truth
            .joints
            .iter()
            .filter(|j| matches!(j.kind, JointKind::Revolute { .. }))
            .map(|j| axis_error(&sk, &g.truth, &j.name).to_degrees())
            .collect();
        let worst_axis = axes.iter().copied().fold(0.0, f64::max);
        let axes = (axes.iter().map(|a| a * a).sum::<f64>() / axes.len() as f64).sqrt();
        let spherical: Vec<&str> =
            g.truth.joints.iter().filter(|j| j.kind == JointKind::Spherical).map(|j| j.name.as_str()).collect();
        let mean = |sk: &Skeleton| {
            spherical.iter().map(|j| joint_position_rms(sk, &g.truth, j)).sum::<f64>() / spherical.len() as f64
        };
        let (sph_m, sph_p) = (mean(&sk), mean(&pose));
        println!(
            "{seed} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2}",
            rms * 1e3,
            joint_line_rms(&pose, &g.truth) * 1e3,
            axes,
            worst_axis,
            sph_m * 1e3,
            sph_p * 1e3
        );
        // A hinge's point along its axis is SPEC's convention (nearest the previous joint's
        // point), which the truth follows too; its error there is the axis error times the
        // lever to that point (see docs/points.md, "A hinge's joint position").
        let (plain, plain_pose) = (joint_rms(&sk, &g.truth), joint_rms(&pose, &g.truth));
        println!("  plain joints RMS {:.2} mm, pose path {:.2} mm", plain * 1e3, plain_pose * 1e3);
        for j in g.truth.joints.iter().filter(|j| matches!(j.kind, JointKind::Revolute { .. })) {
            let (along, lever) = along_axis(&sk, &g.truth, &j.name);
            let eps = axis_error(&sk, &g.truth, &j.name);
            println!(
                "  {}: along the axis {:.2} mm; axis {:.2}° x lever {:.0} mm = {:.2} mm",
                j.name,
                along * 1e3,
                eps.to_degrees(),
                lever * 1e3,
                eps * lever * 1e3
            );
            // Along the axis the point is off by what the axis error moves it, ε times the
            // lever, plus the previous joint's own error (about 1 mm, the spherical figure).
            assert!(along <= 1.5 * eps * lever + 0.0015, "seed {seed}: {} is {along} m off along its axis", j.name);
        }
        assert!(plain <= plain_pose, "seed {seed}: joints {plain} m from markers, {plain_pose} m from poses");
        assert!(rms <= 0.002, "seed {seed}: joints RMS {rms} m");
        assert!(axes <= 1.0, "seed {seed}: the revolute axes are {axes}° RMS off");
        assert!(sph_m <= sph_p, "seed {seed}: spherical joints {sph_m} m from markers, {sph_p} m from poses");
    }
}

#[test]
fn jumps_and_swapped_labels_are_left_out() {
    let opts = GenerateOptions { frames: 600, seed: 4, noise_mm: 10.0, ..Default::default() };
    let clean = generate_points(&Topology::human_pelvis(), &opts, PointKind::Keypoints, 0.05);
    let base = joint_rms(&solve_points(&clean), &clean.truth);
    // 2 % of the samples jump 3–10 cm; the knees swap labels for 20 frames, the wrists for 5.
    let mut g = generate_points(
        &Topology::human_pelvis(),
        &GenerateOptions { outliers: 0.02, ..opts },
        PointKind::Keypoints,
        0.05,
    );

    let index = |name: &str| g.points.labels.iter().position(|l| l == name).unwrap();
    for (a, b, frames) in [("left_knee", "right_knee", 200..220), ("left_wrist", "right_wrist", 400..405)] {
        let (a, b) = (index(a), index(b));
        for f in frames {
            let t = g.points.positions[a][f];
            g.points.positions[a][f] = g.points.positions[b][f];
            g.points.positions[b][f] = t;
        }
    }
    let sk = solve_points(&g);
    let rms = joint_rms(&sk, &g.truth);
    println!("clean {:.2} mm, with jumps and swaps {:.2} mm", base * 1e3, rms * 1e3);
    assert!(rms <= 1.25 * base, "{rms} m against {base} m without the corruption");
}

/// Points that pose no pelvis: the skeleton is cut as for any input (`Topology::restricted_to`),
/// to its largest joined part, here the upper body rooted at the chest, with the same note.
#[test]
fn without_the_hips_the_upper_body_is_solved_from_the_chest() {
    let opts = GenerateOptions { frames: 600, seed: 5, noise_mm: 10.0, ..Default::default() };
    let mut g = generate_points(&Topology::human_pelvis(), &opts, PointKind::Keypoints, 0.05);
    for label in ["left_hip", "right_hip"] {
        let k = g.points.labels.iter().position(|l| l == label).expect("generated");
        g.points.positions[k].iter_mut().for_each(|p| *p = None);
    }
    let (roles, _) = assign(&g.points.labels, None);
    let pc = points::to_capture(&g.points, &roles, &Topology::human_pelvis()).expect("the upper body is posed");
    assert_eq!(pc.topology.segments[0], "chest");
    assert_eq!(pc.topology.joints.len(), 7, "neck, shoulders, elbows, wrists");
    let note = pc.notes.iter().find(|n| n.contains("cut to")).expect("a cut note");
    assert!(note.contains("root chest") && note.contains("pelvis") && note.contains("left_thigh"), "{note}");
    let sk = solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable");
    let rms = joint_rms(&sk, &g.truth);
    println!("upper body from the chest: joints RMS {:.2} mm", rms * 1e3);
    // The full skeleton's keypoint figure (about 6.5 mm at 10 mm noise, above) with margin.
    assert!(rms < 0.009, "{rms} m");
}

/// Points that pose no two joined segments: one clear error naming what is posed.
#[test]
fn points_that_join_no_two_segments_are_an_error() {
    let opts = GenerateOptions { frames: 200, seed: 6, noise_mm: 2.0, ..Default::default() };
    let mut g = generate_points(&Topology::human_pelvis(), &opts, PointKind::Keypoints, 0.0);
    let keep = ["left_knee", "left_ankle"];
    for (k, label) in g.points.labels.iter().enumerate() {
        if !keep.contains(&label.as_str()) {
            g.points.positions[k].iter_mut().for_each(|p| *p = None);
        }
    }
    let (roles, _) = assign(&g.points.labels, None);
    let err = points::to_capture(&g.points, &roles, &Topology::human_pelvis()).expect_err("nothing to join");
    let msg = err.to_string();
    assert!(msg.contains("no joint joins two segments") && msg.contains("left_shank"), "{msg}");
    assert_eq!(msg.lines().count(), 1, "{msg}");
}

/// A topology with a free joint (a stick sliding on the base) for the points path.
fn free_topology() -> Topology {
    use kinsynth::topology::JointType;
    let joints = [
        ("j1", JointType::Spherical, "base", "a"),
        ("j2", JointType::Revolute, "a", "b"),
        ("prop", JointType::Free, "base", "stick"),
        ("tip", JointType::Spherical, "stick", "tip_part"),
    ];
    let joints = joints.iter().map(|&(n, k, p, c)| (n.into(), k, p.into(), c.into())).collect();
    Topology::from_parts("free", "base", joints, Vec::new(), std::path::Path::new("free")).unwrap()
}

/// A free joint's keypoint is its child's origin, which slides in the parent: the generated
/// keypoint follows the true joint point in every frame (it was written fixed in the parent,
/// decimetres off).
#[test]
fn a_free_joints_generated_keypoint_follows_the_sliding_joint() {
    let opts = GenerateOptions { frames: 120, seed: 3, ..Default::default() };
    let g = generate_points(&free_topology(), &opts, PointKind::Keypoints, 0.0);
    let j = g.truth.joints.iter().position(|j| j.name == "prop").unwrap();
    let k = g.points.labels.iter().position(|l| l == "prop").unwrap();
    let worst = (0..opts.frames)
        .map(|f| (g.points.positions[k][f].unwrap() - g.truth.joint_positions(f).unwrap()[j].coords).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the prop keypoint is {worst} m off the joint");
}

/// Two markers on the base, keypoints elsewhere: a free joint's keypoint poses its child only.
/// Taken as fixed in the parent too, it was a third point of the base that slides over it,
/// and the base's pose and everything on it went off.
#[test]
fn a_free_joints_keypoint_is_no_point_of_its_parent() {
    use kinsynth::input::point_sets::PointRole;
    let topo = free_topology();
    let opts = GenerateOptions { frames: 240, seed: 4, planar_hinges: true, ..Default::default() };
    let markers = generate_points(&topo, &opts, PointKind::Markers, 0.0);
    let keypoints = generate_points(&topo, &opts, PointKind::Keypoints, 0.0);
    let mut pts = keypoints.points.clone();
    let mut roles: Vec<Option<PointRole>> = pts
        .labels
        .iter()
        .map(|l| match l.strip_suffix("_end") {
            Some(s) => Some(PointRole::End(s.to_owned())),
            None => Some(PointRole::Joint(l.clone())),
        })
        .collect();
    for (k, l) in markers.points.labels.iter().enumerate() {
        if l == "base_M1" || l == "base_M2" {
            pts.labels.push(l.clone());
            pts.positions.push(markers.points.positions[k].clone());
            roles.push(Some(PointRole::Marker("base".into())));
        }
    }
    let pc = points::to_capture(&pts, &roles, &topo).expect("points pose the skeleton");
    let sk = solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable");
    assert!(sk.joints.iter().any(|j| j.name == "prop" && j.kind == JointKind::Free));
    let rms = joint_rms(&sk, &keypoints.truth);
    // Noise-free points: 0.01 mm; with the keypoint on the base too, 2.2 mm.
    assert!(rms < 2e-4, "joint positions {rms} m RMS off the truth");
}
