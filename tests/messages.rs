//! What the command line tells the user: notes on what reading decided, the summary that ends
//! a solve, true help texts, a clear line for a file of unknown type, and the fit plot.

mod common;

use common::kinsynth;
use std::path::{Path, PathBuf};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn sample() -> String {
    repo("samples/walk.json").display().to_string()
}

#[test]
fn a_solve_ends_with_a_summary_of_files_fit_and_grouped_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["solve", &sample(), "--out-dir", "out"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines[0], "wrote out/skeleton.json, out/animation.glb, out/animation.bvh, out/fit.svg", "{}", r.stderr);
    assert_eq!(lines[1], "solved 300 frames of 14 segments: 13 joints (8 revolute, 5 spherical)", "{}", r.stderr);
    assert!(lines[2].starts_with("fit: position RMS ") && lines[2].contains("; worst joint "), "{}", r.stderr);
    // The sample's 16 warnings come out as a few grouped lines.
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out/skeleton.json")).unwrap()).unwrap();
    let n = rep["warnings"].as_array().unwrap().len();
    assert!(n >= 10, "{n}");
    assert_eq!(lines[3], format!("{n} warnings:"));
    let grouped = &lines[4..];
    assert!(grouped.len() <= 4, "{}", r.stderr);
    assert!(grouped.iter().any(|l| l.contains("segments have samples left out as outliers: ")), "{}", r.stderr);
    assert!(grouped.iter().any(|l| l.contains("were not measured in some frames (filled): ")), "{}", r.stderr);
    // No note when the user named the folder.
    assert!(!r.stderr.contains("note:"), "{}", r.stderr);
}

#[test]
fn the_default_folder_is_announced_and_quiet_silences_everything() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["solve", &sample()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.starts_with("note: no output option given: writing into kinsynth-out/\n"), "{}", r.stderr);
    assert!(r.stderr.contains("wrote kinsynth-out/skeleton.json"), "{}", r.stderr);
    let r = kinsynth(dir.path(), &["solve", &sample(), "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.stderr, "");
}

#[test]
fn a_bvh_solve_notes_units_and_joint_mapping_even_off_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = repo("tests/data/bvh/mocapbank_test_mocapbank.bvh").display().to_string();
    let r = kinsynth(dir.path(), &["solve", &bvh, "--report", "r.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let notes: Vec<&str> = r.stderr.lines().filter(|l| l.starts_with("note: ")).collect();
    assert!(notes.iter().any(|n| n.contains("units")), "{}", r.stderr);
    assert!(notes.iter().any(|n| n.contains("left_thigh=")), "{}", r.stderr);
    assert!(r.stderr.contains("wrote r.json\n"), "{}", r.stderr);
    // The same notes in the report.
    let rep: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("r.json")).unwrap()).unwrap();
    assert_eq!(rep["notes"].as_array().unwrap().len(), notes.len());
}

#[test]
fn a_file_of_unknown_type_gets_one_line_naming_the_accepted_ones() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("capture.txt"), "1 2 3").unwrap();
    for args in [&["solve", "capture.txt"][..], &["convert", "capture.txt", "--out", "p.json"][..]] {
        let r = kinsynth(dir.path(), args);
        assert_eq!(r.code, 1, "{}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
        assert!(r.stderr.contains("capture.txt: unknown capture type \".txt\""), "{}", r.stderr);
        for ext in [".json", ".bvh", ".c3d"] {
            assert!(r.stderr.contains(ext), "{}", r.stderr);
        }
        assert!(!r.stderr.contains("JSON"), "no JSON parse error: {}", r.stderr);
    }
    assert!(common::files(dir.path()).iter().all(|f| f == Path::new("capture.txt")));
}

#[test]
fn help_texts_name_every_input_kind() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["solve", "--help"]);
    assert!(
        r.stdout.contains("(.json), a BVH (.bvh), a C3D capture (.c3d) or point trajectories (.trc, .csv)"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("--plot"), "{}", r.stdout);
    let r = kinsynth(dir.path(), &["convert", "--help"]);
    assert!(r.stdout.contains("Turn a BVH or C3D capture into a pose file"), "{}", r.stdout);
    assert!(r.stdout.contains("a BVH (.bvh) or a C3D capture (.c3d)"), "{}", r.stdout);
}

/// The SVG parses as XML, is an `svg` document, and names every joint of the report.
fn assert_fit_plot(svg: &Path, report: &Path) {
    let text = std::fs::read_to_string(svg).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: not XML: {e}", svg.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let texts: Vec<&str> =
        doc.descendants().filter(|n| n.has_tag_name("text")).filter_map(|n| n.text()).map(str::trim).collect();
    let rep: serde_json::Value = serde_json::from_slice(&std::fs::read(report).unwrap()).unwrap();
    for j in rep["joints"].as_array().unwrap() {
        let name = j["name"].as_str().unwrap();
        let kind = j["type"].as_str().unwrap();
        assert!(
            texts.iter().any(|t| t.starts_with(&format!("{name} ({kind}, residual RMS "))),
            "{}: no panel for {name}",
            svg.display()
        );
    }
    for s in rep["fit"]["segments"].as_object().unwrap().keys() {
        let labelled = texts.iter().any(|t| *t == s.as_str() || t.starts_with(&format!("{s} (")));
        assert!(labelled, "{}: no bar for segment {s}", svg.display());
    }
    assert!(!text.contains("NaN") && !text.contains("inf"), "{}: non-finite numbers", svg.display());
}

#[test]
fn the_fit_plot_is_svg_naming_every_joint_and_segment() {
    let dir = tempfile::tempdir().unwrap();
    let r = kinsynth(dir.path(), &["solve", &sample(), "--out-dir", "out"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_fit_plot(&dir.path().join("out/fit.svg"), &dir.path().join("out/skeleton.json"));
    // On its own, with a BVH too.
    let bvh = repo("tests/data/bvh/cmu_deepmotion_example.bvh").display().to_string();
    let r = kinsynth(dir.path(), &["solve", &bvh, "--report", "r.json", "--plot", "cmu.svg"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(common::files(dir.path()).len(), 6, "{:?}", common::files(dir.path()));
    assert_fit_plot(&dir.path().join("cmu.svg"), &dir.path().join("r.json"));
}

#[test]
fn the_readme_shows_a_fit_plot() {
    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    let image = readme
        .lines()
        .find_map(|l| {
            l.trim().strip_prefix("![").and_then(|r| r.split_once("](")).map(|(_, p)| p.trim_end_matches(')'))
        })
        .expect("an image in the README");
    assert!(image.ends_with(".svg"), "{image}");
    let text = std::fs::read_to_string(repo(image)).unwrap();
    roxmltree::Document::parse(&text).unwrap();
    assert!(text.contains("left_knee (revolute, residual RMS"), "{image} is not a fit plot");
}
