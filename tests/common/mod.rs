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
            // A fixed joint has no baseline to compare with.
            JointKind::Fixed { .. } => {}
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
