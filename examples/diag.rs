use kinsynth::evaluate::evaluate;
use kinsynth::export::report;
use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;
use std::path::Path;

fn main() {
    let seed: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(2);
    let outl: f64 = std::env::args().nth(2).and_then(|a| a.parse().ok()).unwrap_or(0.02);
    let topo = Topology::human();
    let gaps: usize = std::env::args().nth(3).and_then(|a| a.parse().ok()).unwrap_or(0);
    let g = generate(
        &topo,
        &GenerateOptions { seed, noise_mm: 1.0, noise_deg: 0.5, outliers: outl, gaps, ..Default::default() },
    );
    let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
    let (t, r) = (report::build(&g.truth), report::build(&sk));
    let e = evaluate(&t, &r, Path::new("r")).unwrap();
    print!("{}", e.table());
    for w in &sk.warnings {
        println!("{w}");
    }
    // worst frames
    let mut worst = Vec::new();
    for (tj, rj) in t.joints.iter().zip(&r.joints) {
        for (f, (a, b)) in tj.positions.iter().zip(&rj.positions).enumerate() {
            if let (Some(a), Some(b)) = (a, b) {
                let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                worst.push((d, f, tj.name.clone()));
            }
        }
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    for w in worst.iter().take(15) {
        println!("{:.2} mm frame {} {}", w.0 * 1e3, w.1, w.2);
    }
    if let Some(fr) = std::env::var("KS_SHOW").ok().and_then(|v| v.parse::<usize>().ok()) {
        let truth_poses = g.truth.segment_poses(fr).unwrap();
        for (s, seg) in g.capture.segments.iter().enumerate() {
            let m = seg.poses[fr].unwrap();
            println!(
                "seg {} meas-truth {:.1} mm {:.1} deg",
                seg.name,
                (m.translation.vector - truth_poses[s].translation.vector).norm() * 1e3,
                m.rotation.angle_to(&truth_poses[s].rotation).to_degrees()
            );
        }
        for f in fr - 2..=fr + 2 {
            for j in [2usize, 6, 10] {
                let tj = &g.truth.joints[j];
                let sj = &sk.joints[j];
                let ang = tj.relative_rotations[f].angle_to(&sj.relative_rotations[f]).to_degrees();
                let tp = g.truth.joint_positions(f).unwrap()[j];
                let sp = sk.joint_positions(f).unwrap()[j];
                println!("f {f} {} rot err {:.2} deg pos err {:.1} mm", tj.name, ang, (tp - sp).norm() * 1e3);
            }
        }
    }
}
#[allow(dead_code)]
fn unused() {}
