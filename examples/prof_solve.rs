use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;
fn main() {
    let topo = Topology::human();
    let g = generate(
        &topo,
        &GenerateOptions {
            frames: 100_000,
            noise_mm: 1.0,
            noise_deg: 0.5,
            outliers: 0.01,
            gaps: 20,
            seed: 7,
            ..Default::default()
        },
    );
    for threads in [1usize, 2, 1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let t = std::time::Instant::now();
        for _ in 0..3 {
            pool.install(|| solve(&g.capture, &topo, &SolveOptions::default()).unwrap());
        }
        eprintln!("{threads} threads: {:?}", t.elapsed() / 3);
    }
}
