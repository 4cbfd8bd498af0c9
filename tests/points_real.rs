//! Real point files (tests/data/points, see corpus.json): each solves with no flags, comes out
//! human-sized and upright, and says which point set it matched. For the Plug-in Gait file,
//! which also carries the model's own knee and ankle centres (LFEO/RFEO, LTIO/RTIO), the
//! distance between those and the solved centres is printed and bounded.

use kinsynth::input::read_points;
use kinsynth::skeleton::Skeleton;
use kinsynth::synth::{points, solve};
use kinsynth::topology::Topology;
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    let dir = if name.starts_with("ART") { "tests/data/c3d" } else { "tests/data/points" };
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(dir).join(name)
}

/// Reads and solves a point file as `kinsynth solve FILE` does; returns the skeleton, the
/// notes and the points.
fn solve_file(name: &str) -> (Skeleton, Vec<String>, kinsynth::input::points::Points) {
    solve_with(name, None)
}

fn solve_with(name: &str, set: Option<&str>) -> (Skeleton, Vec<String>, kinsynth::input::points::Points) {
    let path = data(name);
    let (pts, roles) = read_points(&path, set, None).unwrap_or_else(|e| panic!("{e}"));
    let pc = points::to_capture(&pts, &roles, &Topology::human_pelvis()).unwrap_or_else(|e| panic!("{e}"));
    let sk = solve(&pc.capture, &pc.topology, &pc.solve_options()).unwrap_or_else(|e| panic!("{e}"));
    let notes = pts.notes.iter().chain(&pc.notes).cloned().collect();
    (sk, notes, pts)
}

/// Median over frames of a joint's world position.
fn median_position(sk: &Skeleton, joint: &str) -> Option<nalgebra::Vector3<f64>> {
    let j = sk.joints.iter().position(|x| x.name == joint)?;
    let mut v: Vec<nalgebra::Vector3<f64>> =
        (0..sk.frame_count).filter_map(|f| sk.joint_positions(f).map(|p| p[j].coords)).collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let mut axis = |k: usize| {
        v.sort_by(|a, b| a[k].total_cmp(&b[k]));
        v[mid][k]
    };
    Some(nalgebra::Vector3::new(axis(0), axis(1), axis(2)))
}

/// Upright and human-sized: the hips 0.6–1.2 m above the ankles, the neck (where solved)
/// 0.3–0.8 m above the hips.
fn assert_human(name: &str, sk: &Skeleton) {
    let hip = median_position(sk, "left_hip").expect("a hip");
    let ankle = median_position(sk, "left_ankle").expect("an ankle");
    let legs = hip.y - ankle.y;
    println!("{name}: hips {legs:.3} m above the ankles");
    assert!((0.6..1.2).contains(&legs), "{name}: hips {legs} m above the ankles");
    if let (Some(neck), true) = (median_position(sk, "neck"), sk.joints.iter().any(|j| j.name == "neck")) {
        let trunk = neck.y - hip.y;
        println!("{name}: neck {trunk:.3} m above the hips");
        assert!((0.3..0.8).contains(&trunk), "{name}: neck {trunk} m above the hips");
    }
}

fn assert_set(name: &str, notes: &[String], set: &str) {
    let note = notes.iter().find(|n| n.starts_with("point set")).expect("a point-set note");
    println!("{name}: {note}");
    assert!(note.contains(set), "{name}: {note}");
}

#[test]
fn pose2sim_body25b_trc() {
    let (sk, notes, _) = solve_file("pose2sim_body25b_balancing.trc");
    assert_set("pose2sim", &notes, "body25");
    assert_human("pose2sim", &sk);
}

#[test]
fn opencap_trc() {
    // The file carries OpenCap's augmented markers beside the video keypoints it made them
    // from; the markers win. This recording jumps by up to 30 cm between frames (the video
    // keypoints' glitches); through the markers the fit's position RMS is 14 mm, against
    // 66-164 mm through the BODY_25 keypoints alone (that figure swings with rounding in the
    // smoothing, since the jumps dominate it; it is printed, not asserted).
    let (sk, notes, _) = solve_file("opencap_augmented_walk.trc");
    assert_set("opencap", &notes, "opencap");
    assert_human("opencap", &sk);
    let (position, orientation) = sk.overall_fit();
    println!("opencap: fit position RMS {:.1} mm, orientation RMS {orientation:.1}°", position * 1e3);
    let (keypoints, _, _) = solve_with("opencap_augmented_walk.trc", Some("body25"));
    let through_keypoints = keypoints.overall_fit().0;
    println!("opencap through BODY_25: fit position RMS {:.1} mm", through_keypoints * 1e3);
    assert!(position < 0.5 * through_keypoints, "{position} m against {through_keypoints} m through the keypoints");
}

#[test]
fn opensim_gait2354_trc() {
    let (sk, notes, _) = solve_file("opensim_gait2354_subject01_walk1.trc");
    assert_set("opensim", &notes, "opensim-gait2354");
    assert_human("opensim", &sk);
}

/// FreeMoCap's body CSV layout (`mediapipe_body_3d_xyz.csv`: 33 BlazePose landmarks as
/// `NAME_x, NAME_y, NAME_z`, millimetres, no time column); this recording carries 19 of them
/// and leaves the other columns empty (no hand points: the wrists cannot be solved).
#[test]
fn freemocap_body_csv() {
    let (sk, notes, pts) = solve_file("freemocap_daoyin_body_3d_xyz.csv");
    assert_eq!(pts.labels.len(), 33, "{:?}", pts.labels);
    assert_set("freemocap", &notes, "blazepose33");
    for joint in ["left_hip", "right_knee", "left_ankle", "neck", "left_shoulder", "right_elbow"] {
        assert!(sk.joints.iter().any(|j| j.name == joint), "freemocap: {joint} not solved");
    }
    assert_human("freemocap", &sk);
}

/// ART's "1 point per joint" export: the trunk's joints and the limbs' origins as single points,
/// hands, feet and head as three.
#[test]
fn art_human_single_points_c3d() {
    let (sk, notes, _) = solve_file("ART-Human_tools_integer_6dofLimbs.c3d");
    assert_set("art", &notes, "art-human");
    assert_eq!(sk.joints.len(), 14, "the whole human-pelvis skeleton");
    assert_human("art", &sk);
}

#[test]
fn helen_hayes_c3d() {
    let (sk, notes, _) = solve_file("c3dorg_helenhayes_mac_walk1.c3d");
    assert_set("helen-hayes", &notes, "helen-hayes");
    assert_human("helen-hayes", &sk);
}

/// Mean over frames of the distance between a solved joint and a point of the file, and of
/// the point's distance from the joint's axis line (a hinge's point along its axis is SPEC's
/// convention, the point nearest the joint before it).
fn mean_distance(sk: &Skeleton, pts: &kinsynth::input::points::Points, joint: &str, output: &str) -> (f64, f64, f64) {
    let k = kinsynth::input::points::find_label(&pts.labels, output).expect("the model output");
    let j = sk.joints.iter().position(|x| x.name == joint).expect("solved");
    let (mut sum, mut line, mut n) = (0.0, 0.0, 0.0);
    for f in 0..sk.frame_count {
        if let (Some(p), Some(poses), Some(m)) = (sk.joint_positions(f), sk.segment_poses(f), pts.positions[k][f]) {
            let d = m - p[j].coords;
            sum += d.norm();
            line += match &sk.joints[j].kind {
                kinsynth::skeleton::JointKind::Revolute { axis_in_parent, .. } => {
                    let a = (poses[sk.joints[j].parent].rotation * axis_in_parent).normalize();
                    (d - a * a.dot(&d)).norm()
                }
                kinsynth::skeleton::JointKind::Spherical
                | kinsynth::skeleton::JointKind::Fixed { .. }
                | kinsynth::skeleton::JointKind::Free => d.norm(),
            };
            n += 1.0;
        }
    }
    (sum / n, line / n, n)
}

const MODEL_CENTRES: [(&str, &str); 4] =
    [("left_knee", "LFEO"), ("right_knee", "RFEO"), ("left_ankle", "LTIO"), ("right_ankle", "RTIO")];

#[test]
fn plug_in_gait_c3d_against_the_models_centres() {
    let (sk, notes, pts) = solve_file("c3dorg_plugingait_gait-pig.c3d");
    assert_set("plug-in-gait", &notes, "plug-in-gait");
    assert_human("plug-in-gait", &sk);
    for (joint, output) in MODEL_CENTRES {
        let (mean, line, n) = mean_distance(&sk, &pts, joint, output);
        println!(
            "plug-in-gait: solved {joint} is {:.1} mm from the model's {output}, which is {:.1} mm from its axis (mean of {n} frames)",
            mean * 1e3,
            line * 1e3
        );
        // A functional centre on the axis (the point nearest the joint before it) and the model's
        // centre (half the measured knee or ankle width in from the lateral marker) differ by
        // centimetres; the ankle's axis rests on the toe marker alone in this file.
        let bound = if joint.ends_with("knee") { 0.06 } else { 0.1 };
        assert!(mean < bound, "{joint}: {mean} m from {output}");
    }
}

/// The model's own segment frames (PELO PELA PELL PELP, LFEO ...) as the point set: the solved
/// knees and ankles against the model's centres, which are those frames' origins.
#[test]
fn plug_in_gait_segment_outputs_give_the_models_centres() {
    let (sk, notes, pts) = solve_with("c3dorg_plugingait_gait-pig.c3d", Some("vicon-segments"));
    assert_set("vicon-segments", &notes, "vicon-segments");
    assert_human("vicon-segments", &sk);
    for (joint, output) in MODEL_CENTRES {
        let (mean, line, n) = mean_distance(&sk, &pts, joint, output);
        println!(
            "vicon-segments: solved {joint} is {:.1} mm from the model's {output}, which is {:.1} mm from its axis (mean of {n} frames)",
            mean * 1e3,
            line * 1e3
        );
        // The model's knee and ankle also turn about other axes (3–4° off the hinge), and the
        // hinge fitted to that motion passes centimetres from the model's centre.
        assert!(line < 0.03 && mean < 0.06, "{joint}: {output} is {mean} m off, {line} m from the axis");
    }
}
