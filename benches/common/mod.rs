//! Inputs shared by the benches and the profiling examples, so that every figure is taken on
//! the same runs.

#![allow(dead_code)] // each bench uses the part it needs

use kinsynth::capture::Capture;
use kinsynth::generate::{GenerateOptions, PointKind, generate_points};
use kinsynth::input::point_sets::assign;
use kinsynth::input::points::Points;
use kinsynth::skeleton::Skeleton;
use kinsynth::synth::{SolveOptions, points, solve};
use kinsynth::topology::Topology;
use std::path::{Path, PathBuf};

/// Issue 12's two inputs, 10 000 frames of the same generated human-pelvis motion: 25 points
/// (every joint centre and chain end as keypoints, three head markers and three more, 10 mm
/// noise, 5 % dropouts) and the pose file's 15 segments (1 mm / 0.5°).
pub struct PointsInputs {
    pub topology: Topology,
    pub keypoints: Points,
    pub poses: Capture,
}

pub fn points_inputs() -> PointsInputs {
    let topology = Topology::human_pelvis();
    let opts = GenerateOptions { frames: 10_000, seed: 11, noise_mm: 10.0, noise_deg: 0.5, ..Default::default() };
    let mut keypoints = generate_points(&topology, &opts, PointKind::Keypoints, 0.05).points;
    let markers = generate_points(&topology, &opts, PointKind::Markers, 0.05).points;
    for label in ["head_M1", "head_M2", "head_M3", "left_foot_M1", "right_foot_M1", "pelvis_M1"] {
        let k = markers.labels.iter().position(|l| l == label).expect("generated");
        keypoints.labels.push(label.to_owned());
        keypoints.positions.push(markers.positions[k].clone());
    }
    assert_eq!(keypoints.labels.len(), 25);
    let poses = generate_points(
        &topology,
        &GenerateOptions { noise_mm: 1.0, noise_deg: 0.5, ..opts.clone() },
        PointKind::Markers,
        0.0,
    )
    .poses;
    PointsInputs { topology, keypoints, poses }
}

/// The keypoints' whole solve: the point set matched, the segments posed, the skeleton solved.
pub fn solve_keypoints(inputs: &PointsInputs) -> Skeleton {
    let (roles, _) = assign(&inputs.keypoints.labels, None);
    let pc = points::to_capture(&inputs.keypoints, &roles, &inputs.topology).expect("posed");
    solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable")
}

/// The pose file's solve.
pub fn solve_poses(inputs: &PointsInputs) -> Skeleton {
    solve(&inputs.poses, &inputs.topology, &SolveOptions::default()).expect("solvable")
}

/// One file of the BVH corpus (tests/data/bvh/corpus.json).
pub struct CorpusFile {
    pub name: String,
    pub path: PathBuf,
    pub humanoid: bool,
}

/// The corpus files the BVH reader reads, or none (with a line saying so) where the corpus is
/// not there.
pub fn bvh_corpus() -> Vec<CorpusFile> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh");
    let Ok(text) = std::fs::read(dir.join("corpus.json")) else {
        eprintln!("skipping the corpus: no tests/data/bvh/corpus.json");
        return Vec::new();
    };
    let corpus: serde_json::Value = serde_json::from_slice(&text).expect("corpus.json is JSON");
    let mut files = Vec::new();
    for f in corpus["files"].as_array().expect("a files list") {
        let name = f["file"].as_str().expect("a file name").to_owned();
        let path = dir.join(&name);
        if kinsynth::input::bvh::read(&path).is_err() {
            eprintln!("skipping {name}: the parser does not read it yet");
            continue;
        }
        files.push(CorpusFile { name, path, humanoid: f["humanoid"].as_bool().unwrap_or(false) });
    }
    files
}

/// What `kinsynth solve FILE --topology TOPOLOGY` does before writing: read, then solve.
pub fn solve_bvh(path: &Path, topology: &str) -> Skeleton {
    let opts = kinsynth::input::ReadOptions { topology: Some(topology.into()), ..Default::default() };
    let input = kinsynth::input::read_input(path, &opts).expect("readable");
    let so = SolveOptions { frames_at_joints: true, synthesize_types: topology == "auto", ..Default::default() };
    solve(&input.capture, &input.topology, &so).expect("solvable")
}

/// Issue 12's two inputs written as a user has them: the keypoints as TRC, the poses as a pose
/// file, in `dir`.
pub fn write_points_files(inputs: &PointsInputs, dir: &Path) -> (PathBuf, PathBuf) {
    let trc = dir.join("keypoints.trc");
    let json = dir.join("poses.json");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&trc).expect("a TRC file"));
    kinsynth::input::trc::write(&inputs.keypoints, &mut out).expect("written");
    drop(out);
    let mut out = std::io::BufWriter::new(std::fs::File::create(&json).expect("a pose file"));
    kinsynth::input::pose_json::write_json(&inputs.poses, &mut out).expect("written");
    drop(out);
    (trc, json)
}

/// What `kinsynth solve KEYPOINTS.trc` does before writing: read, match the set, pose, solve.
pub fn solve_keypoints_file(path: &Path, topology: &Topology) -> Skeleton {
    let (pts, roles) = kinsynth::input::read_points(path, None, None).expect("readable");
    let pc = points::to_capture(&pts, &roles, topology).expect("posed");
    solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable")
}

/// What `kinsynth solve POSES.json --topology human-pelvis` does before writing: read, solve.
pub fn solve_poses_file(path: &Path) -> Skeleton {
    let opts = kinsynth::input::ReadOptions { topology: Some("human-pelvis".into()), ..Default::default() };
    let input = kinsynth::input::read_input(path, &opts).expect("readable");
    solve(&input.capture, &input.topology, &SolveOptions::default()).expect("solvable")
}
