//! Real C3D captures in (the third-party files in tests/data/c3d, listed in tests/data/SOURCES.md): the
//! Eb015pi gait file's marker clusters solve both legs; the ART file's three-point bodies
//! become orthonormal poses; both run end to end through `solve`.

mod common;

use common::kinsynth;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/c3d").join(name)
}

const LEGS_MARKERS: &str = r#"{"segments": {
  "pelvis": {"cluster": ["PV1", "PV2", "PV3", "pv4"]},
  "left_thigh": {"cluster": ["LTH1", "LTH2", "LTH3", "LTH4"]},
  "left_shank": {"cluster": ["LSK1", "LSK2", "LSK3", "LSK4"]},
  "left_foot": {"cluster": ["LFT1", "LFT2", "LFT3"]},
  "right_thigh": {"cluster": ["RTH1", "RTH2", "RTH3", "RTH4"]},
  "right_shank": {"cluster": ["RSK1", "RSK2", "RSK3", "RSK4"]},
  "right_foot": {"cluster": ["RFT1", "RFT2", "RFT3"]}}}"#;

const LEGS: &str = r#"{"root": "pelvis", "joints": [
  {"name": "left_hip", "type": "spherical", "parent": "pelvis", "child": "left_thigh"},
  {"name": "left_knee", "type": "revolute", "parent": "left_thigh", "child": "left_shank"},
  {"name": "left_ankle", "type": "revolute", "parent": "left_shank", "child": "left_foot"},
  {"name": "right_hip", "type": "spherical", "parent": "pelvis", "child": "right_thigh"},
  {"name": "right_knee", "type": "revolute", "parent": "right_thigh", "child": "right_shank"},
  {"name": "right_ankle", "type": "revolute", "parent": "right_shank", "child": "right_foot"}]}"#;

#[test]
fn gait_clusters_solve_both_legs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("markers.json"), LEGS_MARKERS).unwrap();
    std::fs::write(d.join("legs.json"), LEGS).unwrap();
    let input = data("Eb015pi.c3d");
    let r = kinsynth(
        d,
        &[
            "solve",
            input.to_str().unwrap(),
            "--markers",
            "markers.json",
            "--topology",
            "legs.json",
            "--out-dir",
            "out",
            "--quiet",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("out/skeleton.json")).unwrap()).unwrap();
    assert_eq!(rep["frame_count"], 450);
    assert_eq!(rep["frame_rate"], 50.0);
    for j in rep["joints"].as_array().unwrap() {
        // Skin markers on a walking subject: the two segments agree on each joint to a centimetre or so.
        assert!(j["residual_rms_m"].as_f64().unwrap() < 0.02, "{}", j);
    }
    // The thighs are 35-45 cm from hip to knee.
    for chain in rep["chains"].as_array().unwrap() {
        let thigh = chain["links"][0]["length"].as_f64().unwrap();
        assert!((0.3..0.5).contains(&thigh), "{}: {thigh}", chain["name"]);
    }
    assert!(rep["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("units mm")));
    for o in ["animation.glb", "animation.bvh"] {
        assert!(d.join("out").join(o).is_file());
    }
}

const ART_BODIES: &str = r#"{"segments": {
  "head": {"frame": ["HEAD", "HEADY", "HEADZ"]},
  "left_hand": {"frame": ["LHAN", "LHANY", "LHANZ"]},
  "right_hand": {"frame": ["RHAN", "RHANY", "RHANZ"]},
  "left_foot": {"frame": ["LFOO", "LFOOY", "LFOOZ"]},
  "right_foot": {"frame": ["RFOO", "RFOOY", "RFOOZ"]}}}"#;

#[test]
fn art_three_point_bodies_become_orthonormal_poses_and_solve() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("bodies.json"), ART_BODIES).unwrap();
    let input = data("ART-Human_tools_integer_6dofLimbs.c3d");
    let r = kinsynth(
        d,
        &["convert", input.to_str().unwrap(), "--markers", "bodies.json", "--out", "poses.json", "--quiet"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    // The pose-file reader checks every rotation for orthonormality (1e-4) and det +1.
    let cap = kinsynth::input::read_capture(&d.join("poses.json")).unwrap();
    assert_eq!(cap.frame_count, 1162);
    for s in &cap.segments {
        let seen = s.poses.iter().flatten().count();
        assert!(seen > 1000, "{}: {seen} poses", s.name);
        for p in s.poses.iter().flatten() {
            let m = p.rotation.to_rotation_matrix().into_inner();
            assert!((m.transpose() * m - nalgebra::Matrix3::identity()).abs().max() < 1e-9);
        }
    }
    // Subject prefixes (`Human3:HEAD`) match plain labels; a star of joints from the head runs.
    let star = r#"{"root": "head", "joints": [
      {"name": "a", "type": "spherical", "parent": "head", "child": "left_hand"},
      {"name": "b", "type": "spherical", "parent": "head", "child": "right_hand"},
      {"name": "c", "type": "spherical", "parent": "head", "child": "left_foot"},
      {"name": "e", "type": "spherical", "parent": "head", "child": "right_foot"}]}"#;
    std::fs::write(d.join("star.json"), star).unwrap();
    let r = kinsynth(
        d,
        &[
            "solve",
            input.to_str().unwrap(),
            "--markers",
            "bodies.json",
            "--topology",
            "star.json",
            "--out-dir",
            "out",
            "--quiet",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn a_marker_the_file_lacks_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let input = data("ART-Human_tools_integer_6dofLimbs.c3d");
    // This export has single points for the trunk: art-human's UTSPY (chest) is not there.
    let r = kinsynth(dir.path(), &["solve", input.to_str().unwrap(), "--markers", "art-human", "--out-dir", "out"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("ART-Human_tools_integer_6dofLimbs.c3d"), "{}", r.stderr);
    assert!(r.stderr.contains("segment chest") && r.stderr.contains("\"UTSPY\" is not in the file"), "{}", r.stderr);
    assert!(!dir.path().join("out").exists() || common::files(&dir.path().join("out")).is_empty());
}

/// Without --markers a C3D's points are point trajectories (issue 12); labels that no point
/// set names ask for one.
#[test]
fn a_c3d_whose_labels_no_point_set_names_asks_for_a_set() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["solve", data("Eb015pi.c3d").to_str().unwrap(), "--out-dir", "out"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr.contains("Eb015pi.c3d") && r.stderr.contains("--points") && r.stderr.contains("--markers"),
        "{}",
        r.stderr
    );
    assert!(!dir.path().join("out").exists() || common::files(&dir.path().join("out")).is_empty());
}
