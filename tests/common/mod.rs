//! Helpers shared by the integration tests: running the real binary in a temporary folder,
//! solving generated captures through the library, and the published baselines.
#![allow(dead_code)]

pub mod baseline;

use kinsynth::evaluate::{Evaluation, evaluate};
use kinsynth::export::report;
use kinsynth::generate::{GenerateOptions, Generated, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;
use kinsynth::{JointKind, Skeleton};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What a run of the binary did.
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `kinsynth ARGS` in `dir`.
pub fn kinsynth(dir: &Path, args: &[&str]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_kinsynth")).args(args).current_dir(dir).output().expect("binary runs");
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Every file below `dir`, relative to it, sorted.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("readable folder").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).expect("below dir").to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// Generates a capture of `topo`.
pub fn capture(topo: &Topology, opts: GenerateOptions) -> Generated {
    generate(topo, &opts)
}

/// Solves a generated capture and compares it with its truth.
pub fn solve_and_evaluate(g: &Generated, topo: &Topology) -> (Skeleton, Evaluation) {
    let sk = solve(&g.capture, topo, &SolveOptions::default()).expect("solvable");
    let e = evaluate(&report::build(&g.truth), &report::build(&sk), Path::new("report")).expect("comparable");
    (sk, e)
}

/// The baselines on the same capture: SCoRE centre RMS over the spherical joints, and SARA
/// axis RMS (radians) and true-point-to-axis-line RMS over the revolute joints.
pub fn baselines(g: &Generated, topo: &Topology) -> (f64, f64, f64) {
    let (mut c, mut a, mut l) = (Vec::new(), Vec::new(), Vec::new());
    for (j, tj) in topo.joints.iter().enumerate() {
        let (p, ch) = (&topo.segments[tj.parent], &topo.segments[tj.child]);
        let truth = &g.truth.joints[j];
        match &truth.kind {
            JointKind::Spherical => c.push((baseline::score(&g.capture, p, ch).0 - truth.center_in_parent).norm()),
            JointKind::Revolute { axis_in_parent, .. } => {
                let (on, dir) = baseline::sara(&g.capture, p, ch);
                a.push(baseline::axis_angle(&dir, axis_in_parent));
                l.push(baseline::line_distance(&truth.center_in_parent, &on, &dir));
            }
            // A fixed or free joint has no baseline to compare with.
            JointKind::Fixed { .. } | JointKind::Free => {}
        }
    }
    (rms(&c), rms(&a), rms(&l))
}

pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The options of the standard noisy capture: 300 frames, 1 mm / 0.5°.
pub fn noisy(seed: u64) -> GenerateOptions {
    GenerateOptions { seed, noise_mm: 1.0, noise_deg: 0.5, ..Default::default() }
}

/// Per joint of the input BVH whose name the output BVH also has (names made safe as
/// kinsynth makes them), the RMS over the frames of the distance between the two files' world
/// positions of that joint, in metres: `input_unit_m` and `output_unit_m` are each file's
/// metres per unit. Sorted by name.
pub fn bvh_motion_errors(input: &Path, input_unit_m: f64, output: &Path, output_unit_m: f64) -> Vec<(String, f64)> {
    use kinsynth::input::bvh::{read, sanitized_names};
    let (a, b) = (read(input).unwrap(), read(output).unwrap());
    assert_eq!(a.frames, b.frames, "frame counts");
    let safe = sanitized_names(&a.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>());
    let pairs: Vec<(usize, usize)> = safe
        .iter()
        .enumerate()
        .filter_map(|(i, n)| b.joints.iter().position(|j| j.name == *n).map(|k| (i, k)))
        .collect();
    let mut sums = vec![0.0; pairs.len()];
    for f in 0..a.frames {
        let (wa, wb) = (a.world(f), b.world(f));
        for (s, &(i, k)) in sums.iter_mut().zip(&pairs) {
            let d = wa[i].translation.vector * input_unit_m - wb[k].translation.vector * output_unit_m;
            *s += d.norm_squared();
        }
    }
    let mut out: Vec<(String, f64)> =
        pairs.iter().zip(sums).map(|(&(i, _), s)| (safe[i].clone(), (s / a.frames as f64).sqrt())).collect();
    out.sort_by(|x, y| x.0.cmp(&y.0));
    out
}

/// The median of `errors`' figures.
pub fn median_error(errors: &[(String, f64)]) -> f64 {
    let mut v: Vec<f64> = errors.iter().map(|e| e.1).collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
