//! Reads and solves one BVH file as the `bvh_corpus` bench does (`auto` synthesizes the joint
//! types; any other topology, e.g. `human-pelvis`, maps through the roles), a given number of
//! times: a load-independent driver for instruction counts,
//!
//! With `RAYON_NUM_THREADS=1` the call tree holds each stage's whole cost (the solve runs in a
//! pool of its own, so no stage's work is left on another thread's stack).
//!
//! ```sh
//! cargo build --profile test --example solve_one
//! valgrind --tool=callgrind target/debug/examples/solve_one tests/data/bvh/FILE.bvh auto
//! valgrind --tool=callgrind target/debug/examples/solve_one tests/data/bvh/FILE.bvh human-pelvis
//! ```

use kinsynth::synth::{SolveOptions, solve};
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(path), Some(topology)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: solve_one FILE.bvh auto|human-pelvis [TIMES]");
        return ExitCode::FAILURE;
    };
    let times: usize = args.get(3).and_then(|t| t.parse().ok()).unwrap_or(1);
    let read = kinsynth::input::ReadOptions { topology: Some(topology.clone()), ..Default::default() };
    let solve_opts =
        SolveOptions { frames_at_joints: true, synthesize_types: topology == "auto", ..Default::default() };
    let pool = rayon::ThreadPoolBuilder::new().build().expect("a thread pool");
    pool.install(|| run(path, &read, &solve_opts, times))
}

fn run(path: &str, read: &kinsynth::input::ReadOptions, solve_opts: &SolveOptions, times: usize) -> ExitCode {
    for _ in 0..times {
        let solved = kinsynth::input::read_input(std::path::Path::new(path), read)
            .and_then(|input| solve(&input.capture, &input.topology, solve_opts));
        match solved {
            Ok(sk) => drop(std::hint::black_box(sk)),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
