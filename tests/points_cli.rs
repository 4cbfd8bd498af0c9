//! Point trajectories through the binary: `generate --points` writes TRC and CSV that `solve`
//! reads with no flags; bad point files get one line naming the file and place.

mod common;

use common::kinsynth;

#[test]
fn generated_keypoints_solve_from_trc_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    for out in ["kp.trc", "kp.csv"] {
        let r = kinsynth(
            dir.path(),
            &[
                "generate",
                "--points",
                "keypoints",
                "--out",
                out,
                "--truth",
                "truth.json",
                "--frames",
                "240",
                "--noise-mm",
                "5",
                "--dropouts",
                "0.05",
            ],
        );
        assert_eq!(r.code, 0, "{}", r.stderr);
        let r = kinsynth(dir.path(), &["solve", out, "--report", "rep.json", "--bvh", "out.bvh"]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert!(r.stderr.contains("note: point set kinsynth recognised (19 of 19 labels)"), "{}", r.stderr);
        let r = kinsynth(dir.path(), &["evaluate", "--truth", "truth.json", "--report", "rep.json", "--json"]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let e: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        let rms = e["position_rms_m"].as_f64().unwrap();
        // 5 mm noise per axis is 8.7 mm per keypoint; the solved joints are closer.
        assert!(rms < 0.006, "{out}: joints {rms} m RMS");
    }
}

#[test]
fn generated_markers_solve() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(
        dir.path(),
        &[
            "generate",
            "--points",
            "markers",
            "--out",
            "mk.trc",
            "--truth",
            "truth.json",
            "--frames",
            "240",
            "--noise-mm",
            "2",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(dir.path(), &["solve", "mk.trc", "--report", "rep.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("rep.json")).unwrap()).unwrap();
    assert_eq!(rep["joints"].as_array().unwrap().len(), 14);
}

#[test]
fn a_bad_cell_is_named_by_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["generate", "--points", "keypoints", "--out", "kp.trc", "--frames", "30"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let path = dir.path().join("kp.trc");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[9].split('\t').map(str::to_owned).collect();
    cells[4] = "12.5.3".into();
    lines[9] = cells.join("\t");
    std::fs::write(&path, lines.join("\n")).unwrap();
    let r = kinsynth(dir.path(), &["solve", "kp.trc", "--report", "rep.json"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert_eq!(r.stderr.trim(), "kinsynth: kp.trc: line 10, field spine Z: \"12.5.3\" is not a number");
    assert!(!dir.path().join("rep.json").exists());
}

#[test]
fn generate_points_needs_a_point_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["generate", "--points", "keypoints", "--out", "kp.json"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains(".trc or .csv"), "{}", r.stderr);
}
