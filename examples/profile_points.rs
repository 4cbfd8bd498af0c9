//! The `points` bench's two solves (10 000 frames, human-pelvis: 25 keypoints against the pose
//! file's 15 segments) as a load-independent driver for instruction counts:
//!
//! ```sh
//! cargo build --release --example profile_points
//! valgrind --tool=callgrind target/release/examples/profile_points keypoints 1
//! valgrind --tool=callgrind target/release/examples/profile_points poses 1
//! ```
//!
//! With `RAYON_NUM_THREADS=1` the call tree holds each stage's whole cost. `to_capture` stops
//! at the keypoints' segment poses; `none` builds the inputs only (what every run has in
//! common).

#[path = "../benches/common/mod.rs"]
mod common;

use kinsynth::input::point_sets::assign;
use kinsynth::synth::points;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map_or("keypoints", String::as_str);
    let times: usize = args.get(2).and_then(|t| t.parse().ok()).unwrap_or(1);
    let inputs = common::points_inputs();
    // Run inside a pool of its own: with RAYON_NUM_THREADS=1 every stage then runs on the
    // calling thread, and a profiler's call tree shows each stage's whole cost.
    let pool = rayon::ThreadPoolBuilder::new().build().expect("a thread pool");
    pool.install(|| run(what, times, &inputs));
}

fn run(what: &str, times: usize, inputs: &common::PointsInputs) {
    for _ in 0..times {
        let t = std::time::Instant::now();
        match what {
            "keypoints" => {
                let (roles, _) = assign(&inputs.keypoints.labels, None);
                let pc = points::to_capture(&inputs.keypoints, &roles, &inputs.topology).expect("posed");
                let posed = t.elapsed();
                let sk = kinsynth::synth::solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable");
                std::hint::black_box(sk);
                println!("keypoints: {:.1} ms ({:.1} ms to poses)", ms(t.elapsed()), ms(posed));
            }
            "to_capture" => {
                let (roles, _) = assign(&inputs.keypoints.labels, None);
                std::hint::black_box(points::to_capture(&inputs.keypoints, &roles, &inputs.topology).expect("posed"));
                println!("to_capture: {:.1} ms", ms(t.elapsed()));
            }
            "poses" => {
                std::hint::black_box(common::solve_poses(inputs));
                println!("poses: {:.1} ms", ms(t.elapsed()));
            }
            _ => {}
        }
    }
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
