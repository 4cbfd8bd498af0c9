//! The command line end to end: the real binary in a temporary folder. Every bad input gets one
//! line on stderr naming the file and the place, exit status 1, and leaves no output behind.

mod common;

use common::{files, kinsynth};
use serde_json::{Value, json};
use std::path::Path;

/// A small valid pose file as JSON (human topology, `frames` frames).
fn pose_json(frames: usize) -> Value {
    let topo = kinsynth::Topology::human();
    let g = kinsynth::generate::generate(
        &topo,
        &kinsynth::generate::GenerateOptions { frames, fps: 2.0, noise_mm: 0.5, noise_deg: 0.2, ..Default::default() },
    );
    let mut bytes = Vec::new();
    kinsynth::input::pose_json::write_json(&g.capture, &mut bytes).unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

fn write(dir: &Path, name: &str, v: &Value) {
    std::fs::write(dir.join(name), serde_json::to_vec(v).unwrap()).unwrap();
}

/// Runs `solve` on `input` (inside a fresh folder) and checks the failure contract: exit 1, a
/// single stderr line holding every one of `needles`, and nothing written to the output folder.
fn assert_rejected(dir: &Path, args: &[&str], needles: &[&str]) {
    let out = dir.join("out");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir(&out).unwrap();
    let mut full: Vec<&str> = args.to_vec();
    full.extend(["--out-dir", "out"]);
    let r = kinsynth(dir, &full);
    assert_eq!(r.code, 1, "args {args:?}: stderr {}", r.stderr);
    assert_eq!(r.stderr.trim_end().lines().count(), 1, "one line expected: {}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "{:?} not in: {}", n, r.stderr);
    }
    assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    assert!(files(&out).is_empty(), "left behind: {:?}", files(&out));
}

#[test]
fn generate_solve_evaluate_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let r = kinsynth(
        d,
        &["generate", "--out", "poses.json", "--truth", "truth.json", "--noise-mm", "1", "--noise-deg", "0.5"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(d, &["solve", "poses.json", "--report", "report.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(d, &["evaluate", "--truth", "truth.json", "--report", "report.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("left_elbow") && r.stdout.contains("position RMS over all frames"), "{}", r.stdout);
    let r = kinsynth(d, &["evaluate", "--truth", "truth.json", "--report", "report.json", "--json"]);
    let v: Value = serde_json::from_str(&r.stdout).unwrap();
    assert!(v["position_rms_m"].as_f64().unwrap() < 2.5e-3);
    // The report holds what SPEC lists.
    let rep: Value = serde_json::from_slice(&std::fs::read(d.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["format"], "kinsynth-skeleton");
    assert_eq!(rep["frame_count"], 300);
    let elbow = rep["joints"].as_array().unwrap().iter().find(|j| j["name"] == "left_elbow").unwrap();
    for key in
        ["center_in_parent", "center_in_child", "axis_in_parent", "axis_in_child", "center_reference", "axis_reference"]
    {
        assert_eq!(elbow[key].as_array().unwrap().len(), 3, "{key}");
    }
    assert_eq!(elbow["angles"].as_array().unwrap().len(), 300);
    let arm = rep["chains"].as_array().unwrap().iter().find(|c| c["name"] == "left_arm").unwrap();
    let links = arm["links"].as_array().unwrap();
    assert_eq!(links.len(), 3);
    assert!(links[1]["twist_deg"].is_number() && links[1]["common_normal"].is_number());
}

#[test]
fn solve_without_output_options_writes_into_kinsynth_out() {
    // And with only --out-dir, the same four files there.
    let other = tempfile::tempdir().unwrap();
    assert_eq!(kinsynth(other.path(), &["generate", "--out", "p.json", "--frames", "30"]).code, 0);
    assert_eq!(kinsynth(other.path(), &["solve", "p.json", "--out-dir", "new/dir", "--quiet"]).code, 0);
    let mut names = common::files(&other.path().join("new/dir"));
    names.sort();
    assert_eq!(names, ["animation.bvh", "animation.glb", "fit.svg", "skeleton.json"].map(std::path::PathBuf::from));
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    assert_eq!(kinsynth(d, &["generate", "--out", "p.json", "--frames", "60"]).code, 0);
    let r = kinsynth(d, &["solve", "p.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    for f in ["skeleton.json", "animation.glb", "animation.bvh", "fit.svg"] {
        assert!(d.join("kinsynth-out").join(f).is_file(), "{f}");
    }
    assert!(r.stderr.is_empty(), "{}", r.stderr);
}

#[test]
fn not_json_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("p.json"), "this is not json").unwrap();
    assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "not valid JSON", "line 1"]);
}

#[test]
fn wrong_format_and_version_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut v = pose_json(5);
    v["format"] = json!("something-else");
    write(dir.path(), "p.json", &v);
    assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "field format", "kinsynth-poses"]);
    let mut v = pose_json(5);
    v["version"] = json!(2);
    write(dir.path(), "p.json", &v);
    assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "field version", "version 1"]);
}

#[test]
fn a_missing_segment_cuts_the_topology_with_a_note() {
    // Issue 10: a topology meets what the input has (legs only, one arm) instead of failing.
    let dir = tempfile::tempdir().unwrap();
    let mut v = pose_json(5);
    v["segments"].as_object_mut().unwrap().remove("left_hand");
    write(dir.path(), "p.json", &v);
    let r = kinsynth(dir.path(), &["solve", "p.json", "--report", "r.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("note: topology human cut to the 13 segments the input has (root chest): without left_hand"),
        "{}",
        r.stderr
    );
    let rep: Value = serde_json::from_slice(&std::fs::read(dir.path().join("r.json")).unwrap()).unwrap();
    assert!(!rep["joints"].as_array().unwrap().iter().any(|j| j["name"] == "left_wrist"));
    // With nothing connected left, the segments the topology needs are named.
    let mut v = pose_json(5);
    let segs = v["segments"].as_object_mut().unwrap();
    segs.retain(|k, _| k == "head");
    write(dir.path(), "q.json", &v);
    assert_rejected(dir.path(), &["solve", "q.json"], &["q.json", "segment chest", "missing"]);
}

#[test]
fn unequal_frame_counts_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut v = pose_json(5);
    v["segments"]["head"].as_array_mut().unwrap().pop();
    write(dir.path(), "p.json", &v);
    assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "segment head", "has 4 frames"]);
}

fn with_matrix(frame: usize, m: Value) -> Value {
    let mut v = pose_json(5);
    v["segments"]["left_forearm"][frame] = m;
    v
}

#[test]
fn bad_matrices_name_segment_and_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let id = |s: f64| json!([[s, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]);
    let cases: Vec<(Value, &str)> = vec![
        (json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]), "3 rows"),
        (json!([[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "3 numbers"),
        (id(1.01), "not rigid"),
        (id(-1.0), "mirror"),
        (json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "last row"),
        (json!("a string"), "expected a 4x4 matrix"),
    ];
    for (m, what) in cases {
        write(d, "p.json", &with_matrix(3, m));
        assert_rejected(d, &["solve", "p.json"], &["p.json", "segment left_forearm", "frame 3", what]);
    }
}

#[test]
fn nan_and_infinity_name_segment_and_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let text =
        serde_json::to_string(&with_matrix(2, json!([[7777.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])))
            .unwrap();
    for token in ["NaN", "Infinity", "1e999"] {
        std::fs::write(d.join("p.json"), text.replace("7777.0", token)).unwrap();
        assert_rejected(d, &["solve", "p.json"], &["p.json", "segment left_forearm", "frame 2"]);
    }
}

#[test]
fn bad_frame_rates_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    for rate in [json!(0.0), json!(-30.0), json!("fast")] {
        let mut v = pose_json(5);
        v["frame_rate"] = rate;
        write(dir.path(), "p.json", &v);
        assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "field frame_rate"]);
    }
}

#[test]
fn too_few_frames_for_a_joint_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "p.json", &pose_json(2));
    assert_rejected(dir.path(), &["solve", "p.json"], &["p.json", "joint neck", "needs at least 3"]);
}

#[test]
fn bad_topology_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write(d, "p.json", &pose_json(5));
    let j = |name: &str, kind: &str, parent: &str, child: &str| json!({"name": name, "type": kind, "parent": parent, "child": child});
    let cases: Vec<(Value, Vec<&str>)> = vec![
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("a", "spherical", "x", "y"), j("b", "spherical", "y", "x")]}),
            vec!["joint a", "cycle"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("n2", "revolute", "chest", "head")]}),
            vec!["segment head", "two parents"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "prismatic", "chest", "head")]}),
            vec!["joint neck", "unknown joint type"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("neck", "spherical", "chest", "left_thigh")]}),
            vec!["joint neck", "appears twice"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck joint", "spherical", "chest", "head")]}),
            vec!["joint neck joint", "only letters"],
        ),
        (json!({"root": "chest"}), vec!["field joints"]),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("loop", "spherical", "head", "head")]}),
            vec!["joint loop", "joins segment head to itself"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("back", "spherical", "head", "chest")]}),
            vec!["joint back", "root segment chest as its child"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head")], "ends": {"hand": [0, 0.1, 0]}}),
            vec!["segment hand", "not in the tree"],
        ),
        (
            json!({"root": "chest", "joints": [j("neck", "spherical", "chest", "head"), j("top", "spherical", "head", "hat")], "ends": {"head": [0, 0.1, 0]}}),
            vec!["segment head", "not the last segment"],
        ),
    ];
    for (topo, needles) in cases {
        write(d, "t.json", &topo);
        let mut all = vec!["t.json"];
        all.extend(needles);
        assert_rejected(d, &["solve", "p.json", "--topology", "t.json"], &all);
    }
}

#[test]
fn an_unwritable_output_is_an_error_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write(d, "p.json", &pose_json(5));
    let r = kinsynth(d, &["solve", "p.json", "--report", "no/such/folder/r.json"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("no/such/folder/r.json") && r.stderr.contains("cannot write"), "{}", r.stderr);
    assert_eq!(files(d), vec![Path::new("p.json").to_path_buf()]);
}

#[test]
fn a_reference_frame_past_the_end_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "p.json", &pose_json(5));
    assert_rejected(
        dir.path(),
        &["solve", "p.json", "--reference-frame", "9"],
        &["p.json", "reference_frame", "5 frames"],
    );
}

#[test]
fn usage_errors_exit_with_status_2() {
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(kinsynth(dir.path(), &["solve"]).code, 2);
    assert_eq!(kinsynth(dir.path(), &["solve", "p.json", "--no-such-flag"]).code, 2);
    assert_eq!(kinsynth(dir.path(), &["generate", "--out", "x.json", "--outliers", "2"]).code, 2);
    assert_eq!(kinsynth(dir.path(), &["generate", "--out", "x.json", "--fps", "0"]).code, 2);
    assert!(files(dir.path()).is_empty());
}

#[test]
fn a_missing_input_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    assert_rejected(dir.path(), &["solve", "nothing-here.json"], &["nothing-here.json", "cannot read"]);
}

#[test]
fn units_and_z_up_are_converted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let v = pose_json(8);
    write(d, "m.json", &v);
    // The same capture in millimetres and Z-up: x_y = (x, z, -y) maps back.
    let mut z = v.clone();
    z["units"] = json!("mm");
    z["up"] = json!("z");
    for (_, frames) in z["segments"].as_object_mut().unwrap() {
        for m in frames.as_array_mut().unwrap() {
            let rows: Vec<Vec<f64>> = serde_json::from_value(m.clone()).unwrap();
            // Y-up row r -> Z-up: (x, y, z)_yup = (x, z, -y)_zup, so zup = (x, -z, y)_yup.
            let mut out = rows.clone();
            out[1] = rows[2].iter().map(|x| -x).collect();
            out[2] = rows[1].clone();
            for row in out.iter_mut().take(3) {
                row[3] *= 1000.0;
            }
            *m = json!(out);
        }
    }
    write(d, "z.json", &z);
    let a = kinsynth::input::read_capture(&d.join("m.json")).unwrap();
    let b = kinsynth::input::read_capture(&d.join("z.json")).unwrap();
    for (sa, sb) in a.segments.iter().zip(&b.segments) {
        for (pa, pb) in sa.poses.iter().zip(&sb.poses) {
            let (pa, pb) = (pa.unwrap(), pb.unwrap());
            assert!((pa.translation.vector - pb.translation.vector).norm() < 1e-9);
            assert!(pa.rotation.angle_to(&pb.rotation) < 1e-9);
        }
    }
}
