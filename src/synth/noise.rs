//! Per-segment measurement noise, estimated from the capture itself.
//!
//! Marker-cluster and tracker noise is white from frame to frame while body motion is smooth,
//! so the fourth difference `x[i-2] - 4x[i-1] + 6x[i] - 4x[i+1] + x[i+2]` removes the motion
//! (up to its fourth derivative times dt⁴) and keeps 70σ² of noise variance. The median of its
//! absolute value makes the estimate indifferent to the odd glitch.

use crate::capture::Track;
use nalgebra::{Isometry3, Vector3};

/// The noise of one segment's measured poses: standard deviation per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Translation noise of the segment origin, in metres.
    pub translation_m: f64,
    /// Rotation noise (per axis of the rotation vector), in radians.
    pub rotation_rad: f64,
}

/// Below these the estimate is treated as noise-free data; they keep weights finite.
pub const MIN_TRANSLATION_M: f64 = 1e-5;
pub const MIN_ROTATION_RAD: f64 = 1e-5;

impl Noise {
    /// The floor used where the capture is too short to estimate anything.
    pub const FLOOR: Noise = Noise { translation_m: MIN_TRANSLATION_M, rotation_rad: MIN_ROTATION_RAD };
}

/// Estimates the noise of one segment's poses; `Noise::FLOOR` when fewer than 8 windows of
/// five consecutive measured frames exist.
pub fn estimate(poses: Track) -> Noise {
    let (t, r) = estimate_parts(poses, true, true);
    Noise { translation_m: t, rotation_rad: r }
}

/// [`estimate`]'s rotation noise alone, in radians (for deciding a joint's type, which needs
/// no more).
pub fn estimate_rotation(poses: Track) -> f64 {
    estimate_parts(poses, false, true).1
}

/// [`estimate`]'s translation noise alone, in metres.
pub fn estimate_translation(poses: Track) -> f64 {
    estimate_parts(poses, true, false).0
}

/// The translation and rotation noise, each computed only when asked for (else the floor).
fn estimate_parts(poses: Track, translation: bool, rotation: bool) -> (f64, f64) {
    // A thousand or two windows pin a median to a few percent; more only cost time.
    let every = (poses.len() / 1500).max(1);
    let most = 3 * poses.len().saturating_sub(4).div_ceil(every);
    let mut dt = Vec::with_capacity(if translation { most } else { 0 });
    let mut dr = Vec::with_capacity(if rotation { most } else { 0 });
    let mut windows = 0usize;
    // The window's five poses, each looked up once: consecutive windows share frames.
    let mut window: [Option<&Isometry3<f64>>; 5] = [None; 5];
    let mut next = 0usize;
    for start in (0..poses.len().saturating_sub(4)).step_by(every) {
        let shared = (next.saturating_sub(start)).min(5);
        if shared == 4 {
            // Every window, one frame on: four poses move down (without a slice rotation's
            // copy through memory).
            window = [window[1], window[2], window[3], window[4], poses.get(start + 4)];
        } else {
            window.rotate_left(5 - shared);
            for k in shared..5 {
                window[k] = poses.get(start + k);
            }
        }
        next = start + 5;
        let [Some(a), Some(b), Some(c), Some(d), Some(e)] = window else {
            continue;
        };
        windows += 1;
        if translation {
            let t = a.translation.vector - 4.0 * b.translation.vector + 6.0 * c.translation.vector
                - 4.0 * d.translation.vector
                + e.translation.vector;
            dt.extend_from_slice(&[t.x.abs().to_bits(), t.y.abs().to_bits(), t.z.abs().to_bits()]);
        }
        if rotation {
            let to_c = c.rotation.inverse();
            let rel = |x: &Isometry3<f64>| -> Vector3<f64> { super::frames::log_rotation(&(x.rotation * to_c)) };
            let r = rel(a) - 4.0 * rel(b) - 4.0 * rel(d) + rel(e);
            dr.extend_from_slice(&[r.x.abs().to_bits(), r.y.abs().to_bits(), r.z.abs().to_bits()]);
        }
    }
    if windows < 8 {
        return (Noise::FLOOR.translation_m, Noise::FLOOR.rotation_rad);
    }
    // median(|N(0, 70σ²)|) = 0.6745 · √70 · σ
    let k = 0.674_489_75 * 70f64.sqrt();
    (
        if translation { (median_of_magnitudes(&mut dt) / k).max(MIN_TRANSLATION_M) } else { MIN_TRANSLATION_M },
        if rotation { (median_of_magnitudes(&mut dr) / k).max(MIN_ROTATION_RAD) } else { MIN_ROTATION_RAD },
    )
}

/// Frames where a segment's sample jumps away from both its neighbours in time: far from the
/// midpoint of the frames before and after (in units of the segment's usual distance from
/// it), and a clear peak, since a glitch also moves its neighbours' midpoints by half as much.
/// Only the frames marked in `wanted` are judged (the others come back `false`); the usual
/// distance is learned from about a thousand frames spread over the capture.
pub fn jumps(poses: Track, wanted: &[bool]) -> Vec<bool> {
    let n = poses.len();
    let dev = |f: usize| -> Option<(f64, f64)> {
        if f == 0 || f + 1 >= n {
            return None;
        }
        let (Some(a), Some(b), Some(c)) = (poses.get(f - 1), poses.get(f), poses.get(f + 1)) else { return None };
        let mid_t = 0.5 * (a.translation.vector + c.translation.vector);
        // The half-way rotation is the normalised mean of the neighbours' quaternions; left
        // unnormalised it is short by about θ²/32 for a step θ between frames, and twice the
        // distance to it is still the angle to well within what this test needs.
        let qb = *b.rotation.quaternion();
        let align = |q: nalgebra::Quaternion<f64>| if q.dot(&qb) < 0.0 { -q } else { q };
        let mid = (align(*a.rotation.quaternion()) + align(*c.rotation.quaternion())) * 0.5;
        Some(((b.translation.vector - mid_t).norm(), 2.0 * (qb - mid).norm()))
    };
    let mut out = vec![false; n];
    if !wanted.iter().any(|&w| w) {
        return out;
    }
    let every = (n / 1000).max(1);
    let sample: Vec<(f64, f64)> = (0..n).step_by(every).filter_map(dev).collect();
    if sample.len() < 8 {
        return out;
    }
    let mut ts: Vec<f64> = sample.iter().map(|d| d.0).collect();
    let mut rs: Vec<f64> = sample.iter().map(|d| d.1).collect();
    let scale_t = median(&mut ts).max(1e-4);
    let scale_r = median(&mut rs).max(1e-3);
    let e = |f: usize| dev(f).map(|(t, r)| (t / scale_t).max(r / scale_r));
    // The last three frames' figures: consecutive wanted frames share two of their three.
    let mut known = [(usize::MAX, None); 3];
    let mut at = |f: usize| match known.iter().find(|k| k.0 == f) {
        Some(k) => k.1,
        None => {
            let v = e(f);
            known = [known[1], known[2], (f, v)];
            v
        }
    };
    for f in (1..n.saturating_sub(1)).filter(|&f| wanted[f]) {
        let Some(here) = at(f) else { continue };
        let before = at(f - 1).unwrap_or(0.0);
        let after = at(f + 1).unwrap_or(0.0);
        out[f] = here > 10.0 && here > 1.5 * before.max(after);
    }
    out
}

/// [`median`] of magnitudes (floats ≥ 0, NaN included) given as their bits, reordered in
/// place: with the sign bit clear, the bits ordered as integers are in `total_cmp`'s order,
/// and integers are selected among faster.
fn median_of_magnitudes(bits: &mut [u64]) -> f64 {
    debug_assert!(bits.iter().all(|b| b >> 63 == 0), "a magnitude has its sign bit clear");
    if bits.is_empty() {
        return 0.0;
    }
    let mid = bits.len() / 2;
    let (_, m, _) = bits.select_nth_unstable(mid);
    f64::from_bits(*m)
}

/// The median of `v` (reordered in place); 0 for an empty slice.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn the_median_of_magnitudes_is_the_median() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let spread = Normal::new(0.0f64, 1e-3).unwrap();
        for n in [0, 1, 2, 7, 258, 1001] {
            let mut v: Vec<f64> = (0..n).map(|_| spread.sample(&mut rng).abs()).collect();
            if n > 3 {
                v[0] = 0.0;
                v[1] = f64::INFINITY;
                v[2] = f64::NAN.abs();
                v[3] = 0.0;
            }
            let mut bits: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
            assert_eq!(median_of_magnitudes(&mut bits).to_bits(), median(&mut v).to_bits(), "{n} values");
        }
    }

    #[test]
    fn recovers_white_noise_on_smooth_motion() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n_t = Normal::new(0.0, 0.001).unwrap();
        let n_r = Normal::new(0.0, 0.5f64.to_radians()).unwrap();
        let poses: crate::capture::Poses = (0..3000)
            .map(|i| {
                let t = i as f64 / 60.0;
                let truth = Isometry3::from_parts(
                    Translation3::new(t.sin(), 1.0 + 0.2 * (2.0 * t).cos(), t),
                    UnitQuaternion::from_scaled_axis(Vector3::new(t.sin(), 0.5 * t, 0.3 * t.cos())),
                );
                let noise = UnitQuaternion::from_scaled_axis(Vector3::from_fn(|_, _| n_r.sample(&mut rng)));
                let shift = Vector3::from_fn(|_, _| n_t.sample(&mut rng));
                Some(Isometry3::from_parts(
                    Translation3::from(truth.translation.vector + shift),
                    noise * truth.rotation,
                ))
            })
            .collect();
        let n = estimate(poses.track());
        assert!((n.translation_m / 0.001 - 1.0).abs() < 0.06, "{n:?}");
        assert!((n.rotation_rad / 0.5f64.to_radians() - 1.0).abs() < 0.06, "{n:?}");
    }
}
