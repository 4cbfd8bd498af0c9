//! The speed figures that are ratios between two solves, measured interleaved: issue 10's
//! `--topology auto` against `--topology human-pelvis` on every corpus humanoid (bound 1.5×),
//! and issue 12's 25 keypoints against the pose file (10 000 frames each, bound 2×; once
//! solved from memory, once read from a TRC and a pose file as well).
//!
//! Wall time on a shared or virtual machine drifts by tens of percent within a minute, which
//! moves two benchmarks timed one after the other apart. Here the two solves of a pair run in
//! alternation (A B B A ...), so a drift meets both alike, and each side's median is taken.
//!
//! ```sh
//! cargo bench --bench ratios             # both tables
//! cargo bench --bench ratios -- points   # only rows whose name contains "points"
//! ```
//!
//! Run by `cargo test --all-targets` (without `--bench`), each pair is solved once, as a check
//! that every input still solves, and no figures are printed.

#[path = "common/mod.rs"]
mod common;

use std::time::{Duration, Instant};

/// The least time each pair is run for, and the least and most rounds.
const PAIR_TIME: Duration = Duration::from_secs(2);
const MIN_ROUNDS: usize = 11;
const MAX_ROUNDS: usize = 301;

fn main() {
    // `cargo bench` passes `--bench`; any other argument filters the rows by name.
    let args: Vec<String> = std::env::args().skip(1).collect();
    if !args.iter().any(|a| a == "--bench") {
        check_once();
        return;
    }
    let filter: Option<&String> = args.iter().find(|a| !a.starts_with('-'));
    let wanted = |name: &str| filter.is_none_or(|f| name.contains(f.as_str()));

    if wanted("points_vs_poses_10k") {
        let inputs = common::points_inputs();
        let (k, p) = pair(|| common::solve_keypoints(&inputs), || common::solve_poses(&inputs));
        println!("issue 12: 10 000 frames, median ms (bound 2×)");
        println!("{:<40} {:>10} {:>10} {:>7}", "", "keypoints", "poses", "ratio");
        println!("{:<40} {:>10.2} {:>10.2} {:>6.2}×", "points_vs_poses_10k", k, p, k / p);
        // The same from files, as `kinsynth solve` reads them (TRC against a pose file).
        let dir = tempfile::tempdir().expect("a temporary folder");
        let (trc, json) = common::write_points_files(&inputs, dir.path());
        let (k, p) = pair(|| common::solve_keypoints_file(&trc, &inputs.topology), || common::solve_poses_file(&json));
        println!("{:<40} {:>10.2} {:>10.2} {:>6.2}×", "  read from files as well", k, p, k / p);
        println!();
    }

    let files: Vec<_> = common::bvh_corpus().into_iter().filter(|f| f.humanoid && wanted(&f.name)).collect();
    if files.is_empty() {
        return;
    }
    println!("issue 10: read and solve, median ms (bound 1.5×)");
    println!("{:<40} {:>10} {:>10} {:>7}", "humanoid", "auto", "h-pelvis", "ratio");
    let mut ratios = Vec::new();
    for f in &files {
        let (a, h) = pair(|| common::solve_bvh(&f.path, "auto"), || common::solve_bvh(&f.path, "human-pelvis"));
        println!("{:<40} {:>10.2} {:>10.2} {:>6.2}×", f.name, a, h, a / h);
        ratios.push(a / h);
    }
    ratios.sort_by(f64::total_cmp);
    println!(
        "{} of {} over 1.5×; highest {:.2}×, median {:.2}×",
        ratios.iter().filter(|&&r| r > 1.5).count(),
        ratios.len(),
        ratios[ratios.len() - 1],
        ratios[ratios.len() / 2]
    );
}

/// Without `--bench` (under `cargo test`): every pair solved once, no timing.
fn check_once() {
    let inputs = common::points_inputs();
    common::solve_keypoints(&inputs);
    common::solve_poses(&inputs);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let (trc, json) = common::write_points_files(&inputs, dir.path());
    common::solve_keypoints_file(&trc, &inputs.topology);
    common::solve_poses_file(&json);
    let files: Vec<_> = common::bvh_corpus().into_iter().filter(|f| f.humanoid).collect();
    for f in &files {
        common::solve_bvh(&f.path, "auto");
        common::solve_bvh(&f.path, "human-pelvis");
    }
    println!("ratios: every pair solved once ({} humanoids); `cargo bench --bench ratios` times them", files.len());
}

/// Runs `a` and `b` in alternation (a b b a ...) after one warm-up each, for at least
/// `PAIR_TIME`, and gives each one's median in milliseconds.
fn pair<A, B>(a: impl Fn() -> A, b: impl Fn() -> B) -> (f64, f64) {
    let time_a = || timed(&a);
    let time_b = || timed(&b);
    let once = time_a() + time_b();
    let rounds = ((PAIR_TIME.as_secs_f64() / once.max(1e-6)) as usize).clamp(MIN_ROUNDS, MAX_ROUNDS);
    let (mut ta, mut tb) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
    for r in 0..rounds {
        if r % 2 == 0 {
            ta.push(time_a());
            tb.push(time_b());
        } else {
            tb.push(time_b());
            ta.push(time_a());
        }
    }
    (median(ta) * 1e3, median(tb) * 1e3)
}

fn timed<T>(f: impl Fn() -> T) -> f64 {
    let t = Instant::now();
    std::hint::black_box(f());
    t.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
