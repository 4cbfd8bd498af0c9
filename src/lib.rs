//! kinsynth: kinematic synthesis of animated skeletons from captured rigid-body motion.
//!
//! The data flows one way:
//!
//! ```text
//! input (pose file)  ->  Capture (segments x frames of Isometry3)
//!       ->  synthesis (topology + fit)  ->  Skeleton (joints, axes, links) + Motion (per frame)
//!       ->  export (skeleton report JSON)
//! ```
//!
//! The method follows Villa-Uriol et al., "Kinematic synthesis of avatar skeletons from visual
//! data": every joint is identified from the relative displacements of its two segments written
//! as dual quaternions, joint by joint outward from the root, then refined over all frames with
//! a robust, noise-weighted least-squares fit. Lengths are in metres and angles in radians
//! everywhere in the library; only `export` converts.

// Index loops over parallel per-segment and per-frame arrays read clearer than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod batch;
pub mod capture;
pub mod cli;
pub mod error;
pub mod evaluate;
pub mod export;
pub mod frame_set;
pub mod generate;
pub mod input;
pub mod progress;
pub mod run;
pub mod skeleton;
pub mod summary;
pub mod synth;
pub mod topology;

pub use capture::Capture;
pub use error::{Error, Location, Result};
pub use skeleton::{JointKind, Skeleton, SolvedJoint, Warning, WarningKind};
pub use topology::{JointType, Topology};

/// Runs `work` on a thread of rayon's pool: directly when called from one (a pool of the
/// caller's, `--jobs`), else handed to the global pool once, the caller waiting. Each parallel
/// loop started outside a pool is handed over and waited for on its own, a sleep and a wake of
/// two threads (tens of microseconds on a virtual machine): a BVH rig of 160 joints starts
/// dozens of them per solve (a 25-frame face rig took 4.7 ms to read and solve, 2.8–3.1 ms now).
pub fn on_pool<T: Send>(work: impl FnOnce() -> T + Send) -> T {
    if rayon::current_thread_index().is_some() { work() } else { rayon::scope(|_| work()) }
}

#[cfg(test)]
mod tests {
    /// Work handed over from a thread of no pool runs on a thread of the global pool; work
    /// from a thread of a pool of the caller's stays on that thread.
    #[test]
    fn work_runs_on_a_pool_thread() {
        assert_eq!(rayon::current_thread_index(), None, "a test thread is of no pool");
        assert!(super::on_pool(rayon::current_thread_index).is_some());
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a pool");
        let (caller, worker) =
            pool.install(|| (std::thread::current().id(), super::on_pool(|| std::thread::current().id())));
        assert_eq!(caller, worker);
    }
}
