//! Prints kinsynth's accuracy figures on generated captures next to the SCoRE and SARA
//! baselines: `cargo run --release --example figures [SEEDS]`. The tests assert the same
//! figures; this prints them for several seeds at once.

#[path = "../tests/common/baseline.rs"]
mod baseline;

use kinsynth::evaluate::{Evaluation, evaluate};
use kinsynth::export::report;
use kinsynth::generate::{GenerateOptions, Generated, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::{JointType, Topology};
use std::path::Path;

fn run(g: &Generated, topo: &Topology) -> Evaluation {
    let sk = solve(&g.capture, topo, &SolveOptions::default()).expect("solvable");
    evaluate(&report::build(&g.truth), &report::build(&sk), Path::new("report")).expect("comparable")
}

/// SCoRE centre RMS over spherical joints, SARA axis RMS and line RMS over revolute joints.
fn baselines(g: &Generated, topo: &Topology) -> (f64, f64, f64) {
    let (mut c, mut a, mut l) = (Vec::new(), Vec::new(), Vec::new());
    for (j, tj) in topo.joints.iter().enumerate() {
        let (p, ch) = (&topo.segments[tj.parent], &topo.segments[tj.child]);
        let truth = &g.truth.joints[j];
        match tj.kind {
            JointType::Spherical => c.push((baseline::score(&g.capture, p, ch).0 - truth.center_in_parent).norm()),
            JointType::Revolute => {
                let (on, dir) = baseline::sara(&g.capture, p, ch);
                let true_axis = match &truth.kind {
                    kinsynth::JointKind::Revolute { axis_in_parent, .. } => *axis_in_parent,
                    _ => unreachable!(),
                };
                a.push(baseline::axis_angle(&dir, &true_axis));
                l.push(baseline::line_distance(&truth.center_in_parent, &on, &dir));
            }
            // A fixed or free joint has no baseline to compare with.
            JointType::Fixed | JointType::Free => {}
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    (rms(&c), rms(&a), rms(&l))
}

fn main() {
    let seeds: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(3);
    let topo = Topology::human();
    let cases: [(&str, GenerateOptions); 4] = [
        ("1mm/0.5deg", GenerateOptions { noise_mm: 1.0, noise_deg: 0.5, ..Default::default() }),
        (
            "1mm/0.5deg 2% outliers",
            GenerateOptions { noise_mm: 1.0, noise_deg: 0.5, outliers: 0.02, ..Default::default() },
        ),
        (
            "small ROM 15deg 600f 1mm/1deg",
            GenerateOptions { frames: 600, noise_mm: 1.0, noise_deg: 1.0, range_deg: Some(15.0), ..Default::default() },
        ),
        ("1mm/0.5deg 4 gaps", GenerateOptions { noise_mm: 1.0, noise_deg: 0.5, gaps: 4, ..Default::default() }),
    ];
    println!(
        "{:<32} {:>4} | {:>9} {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9}",
        "case", "seed", "centre_mm", "axis_deg", "line_mm", "pos_mm", "SCoRE_mm", "SARA_deg", "SARAl_mm"
    );
    for (name, opts) in cases {
        for seed in 1..=seeds {
            let g = generate(&topo, &GenerateOptions { seed, ..opts.clone() });
            let e = run(&g, &topo);
            let (sc, sa, sl) = baselines(&g, &topo);
            println!(
                "{:<32} {:>4} | {:>9.3} {:>9.3} {:>9.3} {:>9.3} | {:>9.3} {:>9.3} {:>9.3}",
                name,
                seed,
                e.spherical_centre_rms() * 1e3,
                e.axis_rms().to_degrees(),
                e.line_rms() * 1e3,
                e.position_rms_m * 1e3,
                sc * 1e3,
                sa.to_degrees(),
                sl * 1e3
            );
        }
    }
}
