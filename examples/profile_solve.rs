//! Solves one generated capture repeatedly, for profilers: `cargo run --release --example
//! profile_solve -- FRAMES REPEATS`.
use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let frames = args.first().copied().unwrap_or(10_000);
    let repeats = args.get(1).copied().unwrap_or(5);
    let topo = Topology::human();
    let g = generate(&topo, &GenerateOptions { frames, noise_mm: 1.0, noise_deg: 0.5, seed: 11, ..Default::default() });
    let t = std::time::Instant::now();
    for _ in 0..repeats {
        std::hint::black_box(solve(&g.capture, &topo, &SolveOptions::default()).expect("solvable"));
    }
    println!("{frames} frames: {:.1} ms per solve", t.elapsed().as_secs_f64() * 1e3 / repeats as f64);
}
