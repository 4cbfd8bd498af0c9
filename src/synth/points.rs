//! From point trajectories (markers and keypoints) to segment poses that the rest of the
//! synthesis works on.
//!
//! 1. Each point's noise is estimated from its own trajectory, and the trajectory is smoothed
//!    by a local quadratic fit over about 0.15 s; samples far from the fit of their neighbours
//!    (jumps, swapped labels) are left out and short gaps are filled.
//! 2. Each segment gathers the points fixed on it: its markers, the keypoints of the joints
//!    on either side (a joint centre is fixed in both segments) and its chain's end.
//! 3. A segment with three or more points off one line has a pose: the rigid fit of the seen
//!    points to their layout, learned from the capture.
//! 4. A segment with two points (a bone between two joint centres, two markers) has its long
//!    axis from them; the roll about it comes from the plane of a hinge it shares with another
//!    such segment (the knee's plane of hip, knee and ankle), weighted by how well the plane
//!    is defined and smoothed over as many frames as that needs, or else is held to the
//!    parent (no twist).
//! 5. Segments with fewer points are cut from the topology, as for any input.
//!
//! The joint centres, hinge axes, constant lengths and per-frame angles then come from the
//! same synthesis as for measured poses, whose whole-skeleton fit weights each segment by
//! the noise its points give it.

use super::noise::Noise;
use crate::capture::{Capture, Poses, SegmentTrack};
use crate::error::{Error, Location, Result};
use crate::input::c3d::rigid_fit;
use crate::input::point_sets::PointRole;
use crate::input::points::Points;
use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::borrow::Cow;
use std::cell::RefCell;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Half-width of the smoothing window, in seconds.
const SMOOTH_HALF_S: f64 = 0.075;
/// Largest half-width, in seconds, over which a poorly defined roll is smoothed.
const ROLL_MAX_HALF_S: f64 = 1.0;
/// The roll is smoothed over a window until its estimated σ is below this (radians).
const ROLL_SIGMA_RAD: f64 = 0.015;

/// Segment poses made from points, on the part of the topology that the points cover.
#[derive(Debug, Clone)]
pub struct PointCapture {
    pub capture: Capture,
    /// The topology cut to the posed segments, chain ends at their end points.
    pub topology: Topology,
    /// Per segment of `topology`, the noise of its poses.
    pub noise: Vec<Noise>,
    /// Per joint of `topology`, its point in the parent's and the child's frame where a
    /// keypoint measures it (see [`SolveOptions::known_points`](super::SolveOptions)).
    pub known_points: Vec<Option<super::KnownPoint>>,
    /// What was decided: the roll of each two-point segment, cut segments, left-out samples.
    pub notes: Vec<String>,
}

impl PointCapture {
    /// The solve options that go with these poses.
    pub fn solve_options(&self) -> super::SolveOptions {
        super::SolveOptions {
            noise: Some(self.noise.clone()),
            known_points: Some(self.known_points.clone()),
            ..Default::default()
        }
    }
}

/// A label's mirror image (`left_knee` and `right_knee`, `LKNE` and `RKNE`, `L.ASIS` and
/// `R.ASIS`), compared without subject prefix and case.
fn mirror(label: &str) -> Option<String> {
    let l = crate::input::points::plain_label(label).to_ascii_lowercase();
    for (a, b) in [("left", "right"), ("right", "left")] {
        if let Some(rest) = l.strip_prefix(a) {
            return Some(format!("{b}{rest}"));
        }
        if let Some(rest) = l.strip_suffix(a) {
            return Some(format!("{rest}{b}"));
        }
        let (a, b) = (&a[..1], &b[..1]);
        if let Some(rest) = l.strip_prefix(a) {
            return Some(format!("{b}{rest}"));
        }
    }
    None
}

/// Pairs of points that are each other's mirror image, both with a role.
fn mirror_pairs(labels: &[String], roles: &[Option<PointRole>]) -> Vec<(usize, usize)> {
    let plain: Vec<String> = labels.iter().map(|l| crate::input::points::plain_label(l).to_ascii_lowercase()).collect();
    let mut pairs = Vec::new();
    for (a, l) in labels.iter().enumerate() {
        let Some(m) = mirror(l) else { continue };
        if let Some(b) = plain.iter().position(|p| *p == m)
            && a < b
            && roles[a].is_some()
            && roles[b].is_some()
        {
            pairs.push((a, b));
        }
    }
    pairs
}

/// A point's trajectory: its position per frame, `None` where unseen.
type Track3 = Vec<Option<Vector3<f64>>>;

/// A point's trajectory as read, or a copy where [`unswap`] changed it.
type RawTrack<'a> = Cow<'a, [Option<Vector3<f64>>]>;

/// A tracked point: its filtered position, the frame of it, and its velocity per frame.
type Track = (Vector3<f64>, usize, Vector3<f64>);

/// Swaps mirrored points back where the other's label follows each one's track better:
/// each track is predicted at constant velocity from its last frames, and a frame whose
/// crossed assignment is less than half as far off (and the straight one 3 cm off or more)
/// is crossed back. Returns the frames swapped. A track is copied only where a swap changes it.
fn unswap(tracks: &mut [RawTrack], pairs: &[(usize, usize)]) -> usize {
    let mut points: Vec<usize> = pairs.iter().flat_map(|&(a, b)| [a, b]).collect();
    points.sort_unstable();
    let disjoint = points.windows(2).all(|w| w[0] != w[1]);
    if !disjoint {
        return pairs
            .iter()
            .map(|&(a, b)| {
                let (mut ta, mut tb) = (std::mem::take(&mut tracks[a]), std::mem::take(&mut tracks[b]));
                let count = unswap_pair(&mut ta, &mut tb);
                (tracks[a], tracks[b]) = (ta, tb);
                count
            })
            .sum();
    }
    // Pairs that share no point: on all cores.
    let mut taken: Vec<(RawTrack, RawTrack)> =
        pairs.iter().map(|&(a, b)| (std::mem::take(&mut tracks[a]), std::mem::take(&mut tracks[b]))).collect();
    let count = taken.par_iter_mut().map(|(ta, tb)| unswap_pair(ta, tb)).sum();
    for (&(a, b), (ta, tb)) in pairs.iter().zip(taken) {
        (tracks[a], tracks[b]) = (ta, tb);
    }
    count
}

/// [`unswap`] of one mirrored pair of tracks; returns the frames swapped.
fn unswap_pair(ta: &mut RawTrack, tb: &mut RawTrack) -> usize {
    let mut count = 0;
    let n = ta.len().min(tb.len());
    // Last position, its frame, and the velocity per frame.
    let mut last: [Option<Track>; 2] = [None, None];
    let predict = |l: &Option<Track>, f: usize| -> Option<Vector3<f64>> {
        let (x, g, v) = (*l)?;
        let gap = f - g;
        (gap <= 10).then(|| x + v * gap as f64)
    };
    for f in 0..n {
        let (xa, xb) = (ta[f], tb[f]);
        if let (Some(xa), Some(xb), Some(pa), Some(pb)) = (xa, xb, predict(&last[0], f), predict(&last[1], f)) {
            let straight = (xa - pa).norm() + (xb - pb).norm();
            let crossed = (xb - pa).norm() + (xa - pb).norm();
            if straight > 0.03 && crossed < 0.5 * straight {
                ta.to_mut()[f] = Some(xb);
                tb.to_mut()[f] = Some(xa);
                count += 1;
            }
        } else if let (Some(pa), Some(pb)) = (predict(&last[0], f), predict(&last[1], f)) {
            // One of the two seen: it may carry the other's label.
            let (seen, own, other) = match (xa, xb) {
                (Some(x), None) => (x, pa, pb),
                (None, Some(x)) => (x, pb, pa),
                _ => (Vector3::zeros(), Vector3::zeros(), Vector3::zeros()),
            };
            if (xa.is_some() != xb.is_some())
                && (seen - own).norm() > 0.03
                && (seen - other).norm() < 0.5 * (seen - own).norm()
            {
                ta.to_mut()[f] = xb;
                tb.to_mut()[f] = xa;
                count += 1;
            }
        }
        // An alpha-beta filter: the prediction follows the track, not its noise.
        for (k, x) in [ta[f], tb[f]].into_iter().enumerate() {
            if let Some(x) = x {
                last[k] = Some(match (last[k], predict(&last[k], f)) {
                    // A jump (beyond 5 cm) leaves the filter as it was.
                    (Some((y, g, v)), Some(pred)) if (x - pred).norm() > 0.05 => (y, g, v),
                    (Some((_, g, v)), Some(pred)) => {
                        let r = x - pred;
                        (pred + r * 0.5, f, v + r * (0.2 / (f - g) as f64))
                    }
                    _ => (x, f, Vector3::zeros()),
                });
            }
        }
    }
    count
}

/// The noise σ per axis of a point trajectory from its fourth differences (see `noise`).
fn point_sigma(track: &[Option<Vector3<f64>>]) -> f64 {
    let mut d = Vec::new();
    let every = (track.len() / 3000).max(1);
    for w in track.windows(5).step_by(every) {
        if let [Some(a), Some(b), Some(c), Some(e), Some(g)] = [w[0], w[1], w[2], w[3], w[4]] {
            let v = a - 4.0 * b + 6.0 * c - 4.0 * e + g;
            d.extend(v.iter().map(|x| x.abs()));
        }
    }
    if d.len() < 12 {
        return 1e-4;
    }
    let mid = d.len() / 2;
    let (_, median, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    (*median / (0.674_489_75 * 70f64.sqrt())).max(1e-5)
}

/// Noise factor of the centre value of a quadratic fit over `2h + 1` evenly spaced samples.
fn smoothing_factor(h: usize) -> f64 {
    let m = h as f64;
    (3.0 * (3.0 * m * m + 3.0 * m - 1.0) / ((2.0 * m - 1.0) * (2.0 * m + 1.0) * (2.0 * m + 3.0))).sqrt()
}

/// Weights of the value at the centre of a least-squares quadratic through the samples of a
/// window of `2h + 1` that `mask` marks (bit k: the sample k − h frames from the centre; with
/// every bit set, Savitzky–Golay's), and the weight the centre's sample would have by the same
/// formula, marked or not (the (0, 0) entry of the inverse normal matrix); `None` when they fix
/// no quadratic.
fn quadratic_weights(mask: u64, h: usize) -> Option<(Vec<f64>, f64)> {
    let marked = |k: usize| mask & (1 << k) != 0;
    // Sums of tᵏ (k = 0..4) over the marked samples: the normal equations.
    let mut t = [0.0; 5];
    for k in (0..=2 * h).filter(|&k| marked(k)) {
        let mut p = 1.0;
        for s in &mut t {
            *s += p;
            p *= k as f64 - h as f64;
        }
    }
    if t[0] < 3.0 - 1e-9 {
        return None;
    }
    let inv = Matrix3::new(t[0], t[1], t[2], t[1], t[2], t[3], t[2], t[3], t[4]).try_inverse()?;
    let weights = (0..=2 * h)
        .map(|k| {
            let x = k as f64 - h as f64;
            if marked(k) { inv[(0, 0)] + inv[(0, 1)] * x + inv[(0, 2)] * x * x } else { 0.0 }
        })
        .collect();
    Some((weights, inv[(0, 0)]))
}

/// A hasher for window patterns (`u64` bit masks): one multiply, as the keys are few and not
/// chosen by anyone.
#[derive(Default)]
struct MaskHasher(u64);

impl Hasher for MaskHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 = (self.0 ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (x ^ (x >> 29)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// A window's quadratic fit at its centre and the weight the centre's sample has or would have
/// in it (see [`quadratic_weights`]).
type WindowFit = (Vector3<f64>, f64);

/// Per window pattern, the weights of its fit (see [`quadratic_weights`]).
type Patterns = HashMap<u64, Option<(Vec<f64>, f64)>, BuildHasherDefault<MaskHasher>>;

/// Bits `start..start + len` of a bit set (`len` below 64), as bits 0..len of a word; bits
/// past the set's end are zero.
fn bit_range(bits: &[u64], start: usize, len: usize) -> u64 {
    let (word, at) = (start / 64, start % 64);
    let mut out = bits.get(word).map_or(0, |w| w >> at);
    if at > 0 && at + len > 64 {
        out |= bits.get(word + 1).map_or(0, |w| w << (64 - at));
    }
    out & ((1u64 << len) - 1)
}

/// Buffers of [`smooth`] kept from one trajectory to the next (on one thread): each frame's
/// distance from its neighbours' fit, that fit where it is not the full window's, and the
/// frames to look at again.
#[derive(Default)]
struct SmoothScratch {
    resid: Vec<f64>,
    without: Vec<Option<WindowFit>>,
    look: Vec<usize>,
}

/// Smooths a trajectory; returns the smoothed samples and how many were left out as jumps.
fn smooth(
    track: &[Option<Vector3<f64>>],
    h: usize,
    sigma: f64,
    scratch: &mut SmoothScratch,
) -> (Vec<Option<Vector3<f64>>>, usize) {
    let n = track.len();
    let cut = 6.0 * sigma + 0.005;
    let mut used: Vec<bool> = track.iter().map(Option::is_some).collect();
    // The same as a bit set (bit f: sample f), whose windows are a shift and a mask.
    let mut used_bits = vec![0u64; n.div_ceil(64)];
    for (f, _) in used.iter().enumerate().filter(|(_, u)| **u) {
        used_bits[f / 64] |= 1 << (f % 64);
    }
    // Which frames have every sample of their window in use.
    let full_windows = |used: &[bool]| -> Vec<bool> {
        let mut seen = vec![0usize; n + 1];
        for f in 0..n {
            seen[f + 1] = seen[f] + usize::from(used[f]);
        }
        (0..n).map(|f| f >= h && f + h < n && seen[f + h + 1] - seen[f - h] == 2 * h + 1).collect()
    };
    let mut full = full_windows(&used);
    // Most windows are full: there the fit's value at the centre is a fixed weighted sum of the
    // samples, computed once. Leaving out a window's samples only ever empties it further.
    let weights = quadratic_weights((2u64 << (2 * h)) - 1, h).map(|(w, _)| w);
    let mut full_fit: Vec<Option<Vector3<f64>>> = match &weights {
        Some(w) => (0..n)
            .map(|f| {
                full[f].then(|| {
                    let mut sum = Vector3::zeros();
                    for (k, x) in track[f - h..=f + h].iter().enumerate() {
                        sum += w[k] * x.unwrap_or_else(Vector3::zeros);
                    }
                    sum
                })
            })
            .collect(),
        None => vec![None; n],
    };
    // The fit without the centre's own sample misses it by the full fit's residual over
    // 1 − w₀, w₀ the centre's weight (a least-squares fit's leave-one-out residual); with
    // w₀ = 1 (three samples) the other two fix no quadratic.
    let w0 = weights.as_ref().map_or(1.0, |w| w[h]);
    // The quadratic fit over the window's used samples (the centre's own left out when
    // `leave_out`), where they fix one and lie on both sides of the centre, with the weight
    // the centre's sample would have. Its weights depend only on which samples are used (bit
    // k: the sample k − h frames from the centre), and windows with gaps repeat a few such
    // patterns: each pattern's weights are found once.
    let patterns: RefCell<Patterns> = RefCell::default();
    let fit_window = |f: usize, used_bits: &[u64], leave_out: bool| -> Option<WindowFit> {
        // Bit k of the mask is sample f + k − h; samples before the first are not there.
        let mut mask =
            if f >= h { bit_range(used_bits, f - h, 2 * h + 1) } else { bit_range(used_bits, 0, f + h + 1) << (h - f) };
        if leave_out {
            mask &= !(1u64 << h);
        }
        let (before, after) = (mask & ((2u64 << h) - 1) != 0, mask >> h != 0);
        if !(before && after) {
            return None;
        }
        let mut patterns = patterns.borrow_mut();
        let (w, centre) = patterns.entry(mask).or_insert_with(|| quadratic_weights(mask, h)).as_ref()?;
        let mut sum = Vector3::zeros();
        let mut bits = mask;
        while bits != 0 {
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            sum += w[k] * track[f + k - h].expect("used samples exist");
        }
        Some((sum, *centre))
    };
    // A sample's distance from the fit of its neighbours, and that fit where it was not the
    // full window's (with the centre weight that goes with it).
    let residual = |f: usize, used: &[bool], used_bits: &[u64], full: &[bool]| -> (f64, Option<WindowFit>) {
        let Some(x) = track[f].filter(|_| used[f]) else { return (0.0, None) };
        match full_fit[f] {
            Some(p) if full[f] && w0 < 1.0 - 1e-9 => ((x - p).norm() / (1.0 - w0), None),
            _ => match fit_window(f, used_bits, true) {
                Some((p, a)) => ((x - p).norm(), Some((p, a))),
                None => (0.0, None),
            },
        }
    };
    // Each round leaves out the samples farthest from their neighbours' fit, beyond the cut
    // and worst in their window (a jump pulls its neighbours' fits less than its own); only
    // the windows around what a round left out are looked at again.
    let SmoothScratch { resid, without, look } = scratch;
    resid.clear();
    without.clear();
    for f in 0..n {
        let (r, w) = residual(f, &used, &used_bits, &full);
        resid.push(r);
        without.push(w);
    }
    look.clear();
    look.extend(0..n);
    for _ in 0..4 {
        let mut out = Vec::new();
        for &f in look.iter() {
            if resid[f] > cut {
                let (lo, hi) = (f.saturating_sub(h), (f + h).min(n - 1));
                if (lo..=hi).all(|g| resid[g] <= resid[f]) {
                    out.push(f);
                }
            }
        }
        if out.is_empty() {
            break;
        }
        let mut dirty = vec![false; n];
        for &f in &out {
            used[f] = false;
            used_bits[f / 64] &= !(1 << (f % 64));
            for g in f.saturating_sub(h)..=(f + h).min(n - 1) {
                dirty[g] = true;
            }
        }
        full = full_windows(&used);
        look.clear();
        look.extend((0..n).filter(|&g| dirty[g]));
        for &g in look.iter() {
            (resid[g], without[g]) = residual(g, &used, &used_bits, &full);
        }
        // A frame next to a changed window may now be the worst of its own.
        let mut wider = vec![false; n];
        for &g in look.iter() {
            for k in g.saturating_sub(h)..=(g + h).min(n - 1) {
                wider[k] = true;
            }
        }
        look.clear();
        look.extend((0..n).filter(|&g| wider[g]));
    }
    let rejected = (0..n).filter(|&f| track[f].is_some() && !used[f]).count();
    // Every frame's residual is of the samples as finally used. A used sample's fit with
    // itself follows from the one without (p) as p + a/(1 + a)·(x − p), a the centre weight
    // of the fit without it (Sherman–Morrison on the normal matrix). Written over the full
    // windows' fits, each frame's read before it is replaced.
    for f in 0..n {
        if full_fit[f].is_some() && full[f] {
            continue;
        }
        full_fit[f] = if let (Some(x), Some((p, a))) = (track[f].filter(|_| used[f]), without[f]) {
            Some(p + (x - p) * (a / (1.0 + a)))
        } else {
            match fit_window(f, &used_bits, false) {
                Some((p, _)) => Some(p),
                None if used[f] => track[f],
                None => None,
            }
        };
    }
    (full_fit, rejected)
}

/// A line segment posed by [`to_capture`]: its index, poses, note and noise.
type PosedLine = (usize, Poses, String, Noise);

/// How a segment is posed.
enum Shape {
    /// Rigid fit of these points to `layout` (centred at its centroid).
    Cluster { ids: Vec<usize>, layout: Vec<Vector3<f64>> },
    /// Axis from point `a` (the origin) to point `b`.
    Line { a: usize, b: usize },
}

/// Builds segment poses from `points` (metres, Y up) with per-label `roles`, on `topo`.
pub fn to_capture(points: &Points, roles: &[Option<PointRole>], topo: &Topology) -> Result<PointCapture> {
    crate::on_pool(|| to_capture_here(points, roles, topo))
}

/// [`to_capture`] on the thread it is called on.
fn to_capture_here(points: &Points, roles: &[Option<PointRole>], topo: &Topology) -> Result<PointCapture> {
    let path = points.source.as_path();
    let nf = points.frames;
    let np = points.labels.len();
    let mut notes = Vec::new();
    // Which segments each point is fixed on.
    let mut on: Vec<Vec<usize>> = vec![Vec::new(); topo.segments.len()];
    let mut anchor: Vec<Option<usize>> = vec![None; topo.segments.len()];
    let mut end_of: Vec<Option<usize>> = vec![None; topo.segments.len()];
    let seg_index = |name: &str, label: &str| -> Result<usize> {
        topo.segments.iter().position(|s| s == name).ok_or_else(|| {
            Error::input(
                path,
                Location::field(label),
                format!("the point set puts it on segment {name}, which topology {} lacks", topo.source),
            )
        })
    };
    for (p, role) in roles.iter().enumerate() {
        let label = &points.labels[p];
        match role {
            None => {}
            Some(PointRole::Marker(s)) => on[seg_index(s, label)?].push(p),
            Some(PointRole::End(s)) => {
                let s = seg_index(s, label)?;
                on[s].push(p);
                end_of[s] = Some(p);
            }
            Some(PointRole::Joint(j)) => {
                let Some(j) = topo.joints.iter().position(|tj| tj.name == *j) else {
                    return Err(Error::input(
                        path,
                        Location::field(label),
                        format!("the point set puts it at joint {j}, which topology {} lacks", topo.source),
                    ));
                };
                let tj = &topo.joints[j];
                // A free joint's point is fixed in its child only: it moves in the parent.
                if tj.kind != JointType::Free {
                    on[tj.parent].push(p);
                }
                on[tj.child].push(p);
                anchor[tj.child] = Some(p);
            }
        }
    }
    let unnamed: Vec<&str> =
        roles.iter().zip(&points.labels).filter(|(r, _)| r.is_none()).map(|(_, l)| l.as_str()).collect();
    if !unnamed.is_empty() {
        let mut shown: Vec<&str> = unnamed.iter().take(8).copied().collect();
        if unnamed.len() > 8 {
            shown.push("…");
        }
        notes.push(format!("{} points not in the set, left out: {}", unnamed.len(), shown.join(", ")));
    }

    // 1. Left and right swapped back, noise and smoothing.
    let mut raw: Vec<RawTrack> = points.positions.iter().map(|t| Cow::Borrowed(t.as_slice())).collect();
    let swapped = unswap(&mut raw, &mirror_pairs(&points.labels, roles));
    if swapped > 0 {
        notes.push(format!("{swapped} frames of left and right points swapped back (labels crossed over)"));
    }
    let h = ((SMOOTH_HALF_S * points.frame_rate).round() as usize).clamp(1, 30);
    let k_smooth = smoothing_factor(h);
    // Each point on its own: on all cores.
    let smoothed: Vec<(f64, Track3, usize)> = (0..np)
        .into_par_iter()
        .map_init(SmoothScratch::default, |scratch, p| {
            if roles[p].is_none() {
                return (1e-4, vec![None; nf], 0);
            }
            let sigma = point_sigma(&raw[p]);
            let (s, r) = smooth(&raw[p], h, sigma, scratch);
            (sigma, s, r)
        })
        .collect();
    let mut sigma: Vec<f64> = smoothed.iter().map(|x| x.0).collect();
    let rejected: usize = smoothed.iter().map(|x| x.2).sum();
    let mut sm: Vec<Vec<Option<Vector3<f64>>>> = smoothed.into_iter().map(|x| x.1).collect();
    let used: Vec<usize> = (0..np).filter(|&p| roles[p].is_some()).collect();
    if !used.is_empty() {
        let mut s: Vec<f64> = used.iter().map(|&p| sigma[p]).collect();
        s.sort_by(f64::total_cmp);
        notes.push(format!(
            "points smoothed over {:.3} s; noise per axis {:.2} mm (median of {} points)",
            (2 * h + 1) as f64 / points.frame_rate,
            s[s.len() / 2] * 1e3,
            s.len()
        ));
    }
    if rejected > 0 {
        notes.push(format!("{rejected} point samples jump away from their neighbours and were left out"));
    }

    // 2–3. The shape of each segment, parents first. A segment with too few points for a pose
    // under a posed parent gains its joint's point, found from its points' motion in the
    // parent (two markers plus a joint).
    let mut joint_point: Vec<Option<usize>> =
        topo.joints.iter().map(|tj| roles.iter().position(|r| *r == Some(PointRole::Joint(tj.name.clone())))).collect();
    let mut shapes: Vec<Option<Shape>> = Vec::with_capacity(topo.segments.len());
    let mut posed: Vec<Option<Poses>> = vec![None; topo.segments.len()];
    for s in 0..topo.segments.len() {
        let mut ids = on[s].clone();
        ids.sort_unstable();
        ids.dedup();
        ids.retain(|&p| sm[p].iter().any(Option::is_some));
        let parent = topo.parent_joint[s].map(|j| (j, topo.joints[j].parent));
        if let Some((j, ps)) = parent {
            let lone = ids.len() < 3 || !matches!(shape_of(&sm, ids.clone(), anchor[s]), Some(Shape::Cluster { .. }));
            if lone
                && joint_point[j].is_none()
                && !ids.is_empty()
                && let Some(pp) = &posed[ps]
            {
                let prev = topo.parent_joint[ps].and_then(|q| joint_point[q]).and_then(|q| mean_in_frame(pp, &sm[q]));
                if let Some(c) = functional_point(pp, &sm, &ids, topo.joints[j].kind, prev) {
                    let track: Vec<Option<Vector3<f64>>> =
                        pp.iter().map(|pose| pose.map(|pose| (pose * Point3::from(c)).coords)).collect();
                    let v = sm.len();
                    sm.push(track);
                    sigma.push(ids.iter().map(|&p| sigma[p]).sum::<f64>() / ids.len() as f64);
                    on[s].push(v);
                    on[ps].push(v);
                    ids.push(v);
                    anchor[s] = Some(v);
                    joint_point[j] = Some(v);
                    notes.push(format!(
                        "{}: {} and the {} point found from their motion in {}",
                        topo.segments[s],
                        plural_points(ids.len() - 1),
                        topo.joints[j].name,
                        topo.segments[ps]
                    ));
                }
            }
        }
        let shape = shape_of(&sm, ids, anchor[s]);
        if let Some(Shape::Cluster { ids, layout }) = &shape {
            let w: Vec<f64> = ids.iter().map(|&p| 1.0 / (sigma[p] * sigma[p])).collect();
            posed[s] = Some(cluster_poses(&sm, ids, layout, &w, &sigma));
        }
        shapes.push(shape);
    }

    // 5. The topology cut to the posed segments, as for every input (`Topology::restricted_to`).
    let posed_names: Vec<String> =
        (0..topo.segments.len()).filter(|&s| shapes[s].is_some()).map(|s| topo.segments[s].clone()).collect();
    let Ok((mut sub, cut_note)) = topo.restricted_to(&posed_names) else {
        let what = if posed_names.is_empty() {
            "no segment has the two or more points a pose needs".to_owned()
        } else {
            format!("no joint joins two segments with two or more points each (only {})", posed_names.join(", "))
        };
        return Err(Error::unsolvable(
            path,
            Location::segment(&topo.segments[0]),
            format!("{what}; the file's points: {}", crate::input::points::clip(&points.labels.join(", "))),
        ));
    };
    notes.extend(cut_note);
    sub.source = topo.source.clone();
    let old = |s: usize| topo.segments.iter().position(|x| *x == sub.segments[s]).expect("a kept segment");

    // Directions of the two-point segments, per frame.
    let ns = sub.segments.len();
    // Each on its own: on all cores.
    let directions: Vec<Option<(f64, LineDir, usize)>> = (0..ns)
        .into_par_iter()
        .map(|s| {
            let Some(Shape::Line { a, b }) = &shapes[old(s)] else { return None };
            // The direction of frame `f`, found twice rather than kept.
            let raw = |f: usize| Some(sm[*b][f]? - sm[*a][f]?);
            let mut ls: Vec<f64> = (0..nf).filter_map(raw).map(|d| d.norm()).collect();
            let mid = ls.len() / 2;
            let len = if ls.is_empty() { 0.0 } else { *ls.select_nth_unstable_by(mid, f64::total_cmp).1 };
            // Markerless bones stretch by a few centimetres; swaps and jumps change them more.
            let tol = 6.0 * (sigma[*a] + sigma[*b]) + 0.02 + 0.1 * len;
            let line = LineDir { a: &sm[*a], b: &sm[*b], len, tol };
            let dropped = (0..nf).filter(|&f| raw(f).is_some() && line.at(f).is_none()).count();
            Some((len, line, dropped))
        })
        .collect();
    let mut lines: Vec<Option<LineDir>> = vec![None; ns];
    let mut lengths = vec![0.0; ns];
    for (s, found) in directions.into_iter().enumerate() {
        if let Some((len, d, dropped)) = found {
            if dropped > 0 {
                notes.push(format!(
                    "{}: {dropped} frames where its two points are not {:.0} mm apart (swapped or jumping) left out",
                    sub.segments[s],
                    len * 1e3
                ));
            }
            lengths[s] = len;
            lines[s] = Some(d);
        }
    }

    // 3–4. Poses: the clusters' as fitted, then the line segments in waves of those whose
    // parent is posed (a line's roll is held to its parent), each wave's segments side by side.
    let mut poses: Vec<Option<Poses>> = vec![None; ns];
    let mut noise = vec![Noise::FLOOR; ns];
    for s in 0..ns {
        let o = old(s);
        if let Some(Shape::Cluster { ids, layout }) = &shapes[o] {
            poses[s] = Some(posed[o].take().expect("clusters are posed"));
            let n = ids.len() as f64;
            let sig = ids.iter().map(|&p| sigma[p]).sum::<f64>() / n * k_smooth;
            let r = (layout.iter().map(|l| l.norm_squared()).sum::<f64>() / n).sqrt().max(0.01);
            noise[s] = Noise {
                translation_m: (sig / n.sqrt()).max(super::noise::MIN_TRANSLATION_M),
                rotation_rad: (sig / (r * n.sqrt())).max(super::noise::MIN_ROTATION_RAD),
            };
        }
    }
    let parent_of = |s: usize| sub.parent_joint[s].map(|j| sub.joints[j].parent);
    let mut line_notes: Vec<Option<String>> = vec![None; ns];
    loop {
        let wave: Vec<usize> =
            (0..ns).filter(|&s| poses[s].is_none() && parent_of(s).is_none_or(|p| poses[p].is_some())).collect();
        let done: Vec<PosedLine> = wave
            .par_iter()
            .filter_map(|&s| {
                let Some(Shape::Line { a, b }) = &shapes[old(s)] else { return None };
                let parent = parent_of(s);
                let parent_poses = parent.and_then(|p| poses[p].as_ref());
                let d = lines[s].as_ref().expect("a line segment");
                let refs = roll_references(&sub, s, &lines, &sigma, &shapes, &old, k_smooth);
                let (rot, how) = line_rotations(nf, |f| d.at(f), parent_poses, &refs, points.frame_rate);
                let what = match (&how, parent) {
                    (Some(from), _) => format!("roll from the plane of {from}"),
                    (None, Some(p)) => format!("roll held to {} (no hinge plane fixes it)", sub.segments[p]),
                    (None, None) => "roll held to the world (no hinge plane fixes it)".to_owned(),
                };
                let pose =
                    (0..nf).map(|f| Some(Isometry3::from_parts(Translation3::from(sm[*a][f]?), rot[f]?))).collect();
                let sig = sigma[*a].max(sigma[*b]) * k_smooth;
                let nz = Noise {
                    translation_m: sig.max(super::noise::MIN_TRANSLATION_M),
                    rotation_rad: (sig * 2f64.sqrt() / lengths[s].max(0.01)).max(super::noise::MIN_ROTATION_RAD),
                };
                Some((s, pose, format!("{}: two points; {what}", sub.segments[s]), nz))
            })
            .collect();
        if done.is_empty() {
            break;
        }
        for (s, pose, note, nz) in done {
            poses[s] = Some(pose);
            line_notes[s] = Some(note);
            noise[s] = nz;
        }
    }
    notes.extend(line_notes.into_iter().flatten());
    let poses: Vec<Poses> = poses.into_iter().map(|p| p.expect("every kept segment has a shape, so a pose")).collect();

    // Chain ends: the end keypoint, or the keypoint of a joint cut away below the segment.
    let ends: Vec<(usize, usize)> = sub
        .chains
        .iter()
        .filter_map(|c| {
            let s = c.end_segment;
            let o = old(s);
            let below = topo.child_joints[o]
                .iter()
                .filter(|&&j| topo.joints[j].kind != JointType::Free)
                .find_map(|&j| joint_point[j]);
            Some((s, end_of[o].or(below)?))
        })
        .collect();
    // Those ends and the joint centres that keypoints measure, in both segments' frames: each
    // mean on its own, on all cores.
    let mean_in = |s: usize, p: usize| mean_in_frame(&poses[s], &sm[p]);
    let (end_means, known_points): (Vec<Option<Vector3<f64>>>, Vec<Option<super::KnownPoint>>) = rayon::join(
        || ends.par_iter().map(|&(s, p)| mean_in(s, p)).collect(),
        || {
            sub.joints
                .par_iter()
                .map(|tj| {
                    let j = topo.joints.iter().position(|x| x.name == tj.name)?;
                    let p = joint_point[j]?;
                    let (a, b) = rayon::join(|| mean_in(tj.parent, p), || mean_in(tj.child, p));
                    Some((a?, b?))
                })
                .collect()
        },
    );
    for (&(s, _), e) in ends.iter().zip(end_means) {
        if let Some(e) = e {
            sub.end_points[s] = e;
        }
    }

    let capture = Capture {
        source: points.source.clone(),
        frame_rate: points.frame_rate,
        frame_count: nf,
        segments: sub
            .segments
            .iter()
            .zip(poses)
            .map(|(name, poses)| SegmentTrack { name: name.clone(), poses })
            .collect(),
    };
    Ok(PointCapture { capture, topology: sub, noise, known_points, notes })
}

/// The shape of a segment from its points: a cluster when three or more lie off one line
/// (by more than 5 mm), else a line between the anchor (or the first) and the farthest point.
fn shape_of(sm: &[Vec<Option<Vector3<f64>>>], mut ids: Vec<usize>, anchor: Option<usize>) -> Option<Shape> {
    let mean_of = |p: usize| -> Option<Vector3<f64>> {
        let (sum, n) = sm[p].iter().flatten().fold((Vector3::zeros(), 0usize), |(s, n), x| (s + x, n + 1));
        (n > 0).then(|| sum / n as f64)
    };
    if ids.len() < 2 {
        return None;
    }
    let nf = sm[ids[0]].len();
    if ids.len() >= 3 {
        // A layout from a frame that sees them all, dropping the least seen until one does.
        let mut cluster = ids.clone();
        while cluster.len() >= 3 {
            if let Some(f) = (0..nf).find(|&f| cluster.iter().all(|&p| sm[p][f].is_some())) {
                let pts: Vec<Vector3<f64>> = cluster.iter().map(|&p| sm[p][f].expect("seen")).collect();
                let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
                let layout: Vec<Vector3<f64>> = pts.iter().map(|p| p - c).collect();
                let mut m = Matrix3::zeros();
                for l in &layout {
                    m += l * l.transpose();
                }
                let mut ev: Vec<f64> = m.symmetric_eigen().eigenvalues.iter().copied().collect();
                ev.sort_by(f64::total_cmp);
                if (ev[1].max(0.0) / layout.len() as f64).sqrt() > 0.005 {
                    return Some(Shape::Cluster { ids: cluster, layout });
                }
                break;
            }
            let seen = |p: usize| sm[p].iter().filter(|x| x.is_some()).count();
            let worst = (0..cluster.len()).min_by_key(|&i| seen(cluster[i])).expect("non-empty");
            cluster.remove(worst);
        }
    }
    let a = anchor.filter(|a| ids.contains(a)).unwrap_or(ids[0]);
    ids.retain(|&p| p != a);
    let ma = mean_of(a)?;
    let b = ids.iter().copied().max_by(|&x, &y| {
        let dx = mean_of(x).map_or(0.0, |m| (m - ma).norm());
        let dy = mean_of(y).map_or(0.0, |m| (m - ma).norm());
        dx.total_cmp(&dy)
    })?;
    Some(Shape::Line { a, b })
}

/// `1 marker`, `2 markers`.
fn plural_points(n: usize) -> String {
    if n == 1 { "1 point".to_owned() } else { format!("{n} points") }
}

/// The mean of a trajectory in a segment's frame.
fn mean_in_frame(poses: &Poses, track: &[Option<Vector3<f64>>]) -> Option<Vector3<f64>> {
    let (mut sum, mut n) = (Vector3::zeros(), 0.0);
    for (pose, x) in poses.iter().zip(track) {
        if let (Some(pose), Some(x)) = (pose, x) {
            sum += pose.inverse_transform_point(&Point3::from(*x)).coords;
            n += 1.0;
        }
    }
    (n > 0.0).then(|| sum / n)
}

/// A joint's point in its parent's frame from the motion of the child's points seen from the
/// parent: the common centre of their spheres (spherical), or the point of the axis of their
/// circles nearest `prev` (the previous joint's point; the parent's origin without one). `None`
/// when the motion is too small to fix it.
fn functional_point(
    parent: &Poses,
    sm: &[Vec<Option<Vector3<f64>>>],
    ids: &[usize],
    kind: JointType,
    prev: Option<Vector3<f64>>,
) -> Option<Vector3<f64>> {
    let local: Vec<Vec<Vector3<f64>>> = ids
        .iter()
        .map(|&p| {
            parent
                .iter()
                .zip(&sm[p])
                .filter_map(|(pose, x)| Some((pose?.inverse() * Point3::from((*x)?)).coords))
                .collect()
        })
        .collect();
    if local.iter().any(|l| l.len() < 10) {
        return None;
    }
    let means: Vec<Vector3<f64>> = local.iter().map(|l| l.iter().sum::<Vector3<f64>>() / l.len() as f64).collect();
    let mut scatter = Matrix3::zeros();
    for (l, m) in local.iter().zip(&means) {
        for x in l {
            scatter += (x - m) * (x - m).transpose() / l.len() as f64;
        }
    }
    let eig = scatter.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    // The points must sweep arcs of centimetres, bent by millimetres at the least.
    let spread = |k: usize| eig.eigenvalues[order[k]].max(0.0).sqrt();
    if spread(2) < 0.01 || spread(1) < 0.004 {
        return None;
    }
    match kind {
        JointType::Spherical => {
            // 2 m·c + ρ_k = |m|² over every sample, ρ_k = r_k² − |c|².
            let k = ids.len();
            let n = 3 + k;
            let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
            let mut b = nalgebra::DVector::<f64>::zeros(n);
            for (i, l) in local.iter().enumerate() {
                for x in l {
                    let row: Vec<(usize, f64)> = vec![(0, 2.0 * x.x), (1, 2.0 * x.y), (2, 2.0 * x.z), (3 + i, 1.0)];
                    let rhs = x.norm_squared();
                    for &(r, vr) in &row {
                        b[r] += vr * rhs;
                        for &(c, vc) in &row {
                            a[(r, c)] += vr * vc;
                        }
                    }
                }
            }
            if eig.eigenvalues[order[0]].max(0.0).sqrt() < 0.005 {
                return None;
            }
            let x = a.lu().solve(&b)?;
            let c = Vector3::new(x[0], x[1], x[2]);
            c.iter().all(|v| v.is_finite()).then_some(c)
        }
        JointType::Revolute => {
            let axis: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
            let (e1, e2): (Vector3<f64>, Vector3<f64>) =
                (eig.eigenvectors.column(order[2]).into_owned(), eig.eigenvectors.column(order[1]).into_owned());
            // Circle centres in the plane across the axis: 2 q·c + ρ = |q|² per point.
            let mut centre = nalgebra::Vector2::zeros();
            let mut count = 0.0;
            for l in &local {
                let mut a = Matrix3::zeros();
                let mut b = Vector3::zeros();
                for x in l {
                    let q = nalgebra::Vector2::new(x.dot(&e1), x.dot(&e2));
                    let row = Vector3::new(2.0 * q.x, 2.0 * q.y, 1.0);
                    a += row * row.transpose();
                    b += row * q.norm_squared();
                }
                let s = a.lu().solve(&b)?;
                centre += nalgebra::Vector2::new(s.x, s.y);
                count += 1.0;
            }
            centre /= count;
            let on_axis = e1 * centre.x + e2 * centre.y;
            let prev = prev.unwrap_or_else(Vector3::zeros);
            let c = on_axis + axis * axis.dot(&(prev - on_axis));
            c.iter().all(|v| v.is_finite()).then_some(c)
        }
        // A fixed joint does not move: its points fix no centre. A free joint has none.
        JointType::Fixed | JointType::Free => None,
    }
}

/// The weighted least-squares rigid transform taking `local` points onto `world` points, as
/// [`rigid_fit`] (Kabsch) gives it, at a fraction of the cost: Horn's unit quaternion, the
/// eigenvector of the largest eigenvalue of his 4×4 matrix, that eigenvalue by Newton's method
/// on the characteristic polynomial (Theobald's QCP) and the eigenvector from the adjugate.
/// Falls back to [`rigid_fit`] where the largest eigenvalue is not well separated.
fn quick_rigid_fit(local: &[Vector3<f64>], world: &[Vector3<f64>], w: &[f64]) -> Option<Isometry3<f64>> {
    let sw: f64 = w.iter().sum();
    let cl = local.iter().zip(w).map(|(p, w)| p * *w).sum::<Vector3<f64>>() / sw;
    let cw = world.iter().zip(w).map(|(p, w)| p * *w).sum::<Vector3<f64>>() / sw;
    // s[(i, j)] = Σ w lᵢ xⱼ over the centred points; `spread` = Σ w (|l|² + |x|²) / 2 bounds
    // Horn's largest eigenvalue from above (|Σ w (R l)·x| ≤ Σ w |l| |x|).
    let mut s = Matrix3::zeros();
    let mut spread = 0.0;
    for ((l, x), w) in local.iter().zip(world).zip(w) {
        let (l, x) = (l - cl, x - cw);
        s += *w * l * x.transpose();
        spread += 0.5 * *w * (l.norm_squared() + x.norm_squared());
    }
    let scale = s.norm();
    if !(scale > 0.0 && scale.is_finite()) {
        return rigid_fit(local, world, Some(w));
    }
    let rot = match horn_rotation(&(s / scale), spread / scale) {
        Some(q) => q,
        None => return rigid_fit(local, world, Some(w)),
    };
    Some(Isometry3::from_parts(Translation3::from(cw - rot * cl), rot))
}

/// Horn's symmetric 4×4 matrix of s = Σ lᵢ xᵢᵀ: its largest eigenvalue's eigenvector is the
/// quaternion of the best rotation.
#[rustfmt::skip]
fn horn_matrix(s: &Matrix3<f64>) -> Matrix4<f64> {
    let (sxx, sxy, sxz) = (s[(0, 0)], s[(0, 1)], s[(0, 2)]);
    let (syx, syy, syz) = (s[(1, 0)], s[(1, 1)], s[(1, 2)]);
    let (szx, szy, szz) = (s[(2, 0)], s[(2, 1)], s[(2, 2)]);
    Matrix4::new(
        sxx + syy + szz, syz - szy,        szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz,  sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,        -sxx + syy - szz, syz + szy,
        sxy - syx,       szx + sxz,        syz + szy,        -sxx - syy + szz,
    )
}

/// The rotation maximising Σ (R lᵢ)·xᵢ given s = Σ lᵢ xᵢᵀ (scaled to unit norm) and an upper
/// bound of the largest eigenvalue of Horn's matrix; `None` when that eigenvalue is not
/// isolated enough for its eigenvector.
fn horn_rotation(s: &Matrix3<f64>, upper: f64) -> Option<UnitQuaternion<f64>> {
    let n = horn_matrix(s);
    // det(λI − N) = λ⁴ − (p₂/2) λ² − (p₃/3) λ + det N for the traceless N, pₖ = tr Nᵏ; for
    // Horn's matrix p₂ = 4 |s|² and p₃ = 24 det s.
    let p2 = 4.0 * s.norm_squared();
    let p3 = 24.0 * s.determinant();
    let det = det4(&n);
    let poly = |l: f64| ((l * l - 0.5 * p2) * l - p3 / 3.0) * l + det;
    let slope = |l: f64| (4.0 * l * l - p2) * l - p3 / 3.0;
    // From above the largest root (‖N‖_F and `upper` bound it) Newton's steps fall
    // monotonically onto it.
    let mut l = p2.sqrt().min(upper);
    for _ in 0..100 {
        let d = slope(l);
        if d <= 0.0 {
            break;
        }
        let step = poly(l) / d;
        l -= step;
        if step.abs() <= 1e-15 * (1.0 + l.abs()) {
            break;
        }
    }
    // N − λI has rank 3: each column of its adjugate is the eigenvector (up to sign), the
    // generalised cross product of the three rows other than that column's; the longest is
    // the best conditioned.
    let a = n - Matrix4::identity() * l;
    let row = |i: usize| [a[(i, 0)], a[(i, 1)], a[(i, 2)], a[(i, 3)]];
    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
    // The 2×2 minors of two rows: (01, 02, 03, 12, 13, 23).
    let minors = |p: &[f64; 4], q: &[f64; 4]| {
        let m = |i: usize, j: usize| p[i] * q[j] - p[j] * q[i];
        [m(0, 1), m(0, 2), m(0, 3), m(1, 2), m(1, 3), m(2, 3)]
    };
    let cross = |m: &[f64; 6], r: &[f64; 4]| {
        let [m01, m02, m03, m12, m13, m23] = *m;
        nalgebra::Vector4::new(
            r[1] * m23 - r[2] * m13 + r[3] * m12,
            -(r[0] * m23 - r[2] * m03 + r[3] * m02),
            r[0] * m13 - r[1] * m03 + r[3] * m01,
            -(r[0] * m12 - r[1] * m02 + r[2] * m01),
        )
    };
    let (upper_rows, lower_rows) = (minors(&r0, &r1), minors(&r2, &r3));
    let mut best = nalgebra::Vector4::zeros();
    for col in [cross(&upper_rows, &r2), cross(&upper_rows, &r3), cross(&lower_rows, &r0), cross(&lower_rows, &r1)] {
        if col.norm_squared() > best.norm_squared() {
            best = col;
        }
    }
    let v = best.try_normalize(1e-300)?;
    // The eigenvector must hold: a repeated largest eigenvalue (points on a line) fixes none.
    if (n * v - v * l).norm() > 1e-9 || best.norm() < 1e-12 {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3])))
}

/// The determinant of a 4×4 matrix by the 2×2 minors of its upper and its lower two rows.
fn det4(n: &Matrix4<f64>) -> f64 {
    let m = |r: usize, i: usize, j: usize| n[(r, i)] * n[(r + 1, j)] - n[(r, j)] * n[(r + 1, i)];
    m(0, 0, 1) * m(2, 2, 3) - m(0, 0, 2) * m(2, 1, 3) + m(0, 0, 3) * m(2, 1, 2) + m(0, 1, 2) * m(2, 0, 3)
        - m(0, 1, 3) * m(2, 0, 2)
        + m(0, 2, 3) * m(2, 0, 1)
}

/// Per frame, the rigid fit of a cluster's seen points to its layout; a point far off the
/// fit is left out and the rest refitted. The layout is averaged once over the fitted frames.
fn cluster_poses(
    sm: &[Vec<Option<Vector3<f64>>>],
    ids: &[usize],
    layout: &[Vector3<f64>],
    w: &[f64],
    sigma: &[f64],
) -> Poses {
    let nf = sm[ids[0]].len();
    // Frames on their own, on all cores; each thread reuses its buffers from frame to frame.
    // Frames 0, every, 2·every, …
    let fit_all = |layout: &[Vector3<f64>], every: usize| -> Vec<Option<Isometry3<f64>>> {
        (0..nf.div_ceil(every))
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new(), Vec::new(), Vec::new()),
                |(use_k, l, x, wk), i| {
                    let f = i * every;
                    use_k.clear();
                    use_k.extend((0..ids.len()).filter(|&k| sm[ids[k]][f].is_some()));
                    loop {
                        if use_k.len() < 3 {
                            return None;
                        }
                        l.clear();
                        x.clear();
                        wk.clear();
                        for &k in use_k.iter() {
                            l.push(layout[k]);
                            x.push(sm[ids[k]][f].expect("seen"));
                            wk.push(w[k]);
                        }
                        let pose = quick_rigid_fit(l, x, wk)?;
                        let worst = use_k
                            .iter()
                            .enumerate()
                            .map(|(i, &k)| (i, (pose * Point3::from(layout[k])).coords - x[i], k))
                            .max_by(|a, b| a.1.norm().total_cmp(&b.1.norm()))
                            .expect("non-empty");
                        if worst.1.norm() > 8.0 * sigma[ids[worst.2]] + 0.01 && use_k.len() > 3 {
                            use_k.remove(worst.0);
                            continue;
                        }
                        return Some(pose);
                    }
                },
            )
            .collect()
    };
    // The layout is averaged over at most a thousand frames spread over the capture.
    let every = (nf / 1000).max(1);
    let poses = fit_all(layout, every);
    let mut sums = vec![(Vector3::zeros(), 0.0); ids.len()];
    for (i, pose) in poses.iter().enumerate() {
        let Some(pose) = pose else { continue };
        let f = i * every;
        for (k, &p) in ids.iter().enumerate() {
            if let Some(x) = sm[p][f] {
                sums[k].0 += (pose.inverse() * Point3::from(x)).coords;
                sums[k].1 += 1.0;
            }
        }
    }
    let mut refined = layout.to_vec();
    for (l, (s, n)) in refined.iter_mut().zip(&sums) {
        if *n > 0.0 {
            *l = s / *n;
        }
    }
    fit_all(&refined, 1).into()
}

/// A hinge plane that fixes a line segment's roll: per frame, the plane's normal and its
/// weight (inverse variance of the roll it gives, radians⁻²), from the segment's direction
/// and the other line's, found frame by frame where wanted (no buffer per reference).
struct RollReference<'a> {
    joint: String,
    me: &'a LineDir<'a>,
    them: &'a LineDir<'a>,
    other_is_parent: bool,
    /// The sum of both lines' squared noise.
    s2: f64,
}

impl RollReference<'_> {
    /// Frame `f`'s unit normal and weight, where both lines are seen and not parallel.
    fn normal(&self, f: usize) -> Option<(Vector3<f64>, f64)> {
        let (a, b) = (self.me.at(f)?, self.them.at(f)?);
        let n = if self.other_is_parent { b.cross(&a) } else { a.cross(&b) };
        let w = n.norm_squared() / (2.0 * self.s2 * (a.norm_squared() + b.norm_squared()));
        Some((n.try_normalize(1e-12)?, w))
    }
}

/// A line segment's direction per frame, from its first point to its second, where both are
/// seen and as far apart as the segment's median length (to `tol`); found where wanted.
#[derive(Clone)]
struct LineDir<'a> {
    a: &'a [Option<Vector3<f64>>],
    b: &'a [Option<Vector3<f64>>],
    len: f64,
    tol: f64,
}

impl LineDir<'_> {
    /// Frame `f`'s direction, `None` where a point is unseen or the two are not `len` apart
    /// (swapped or jumping).
    fn at(&self, f: usize) -> Option<Vector3<f64>> {
        let d = self.b[f]? - self.a[f]?;
        ((d.norm() - self.len).abs() <= self.tol && d.norm() >= 1e-6).then_some(d)
    }
}

/// The hinges between segment `s` and other line segments.
fn roll_references<'a>(
    topo: &Topology,
    s: usize,
    lines: &'a [Option<LineDir<'a>>],
    sigma: &[f64],
    shapes: &[Option<Shape>],
    old: &dyn Fn(usize) -> usize,
    k_smooth: f64,
) -> Vec<RollReference<'a>> {
    let Some(me) = &lines[s] else { return Vec::new() };
    let sig = |s: usize| -> f64 {
        match &shapes[old(s)] {
            Some(Shape::Line { a, b }) => (sigma[*a] + sigma[*b]) * 0.5 * k_smooth,
            _ => 1e-3,
        }
    };
    let mut hinges: Vec<(usize, usize, bool)> = Vec::new();
    if let Some(j) = topo.parent_joint[s] {
        hinges.push((j, topo.joints[j].parent, true));
    }
    for &j in &topo.child_joints[s] {
        hinges.push((j, topo.joints[j].child, false));
    }
    let mut out = Vec::new();
    for (j, other, other_is_parent) in hinges {
        if topo.joints[j].kind != JointType::Revolute {
            continue;
        }
        let Some(them) = &lines[other] else { continue };
        let s2 = sig(s).powi(2) + sig(other).powi(2);
        out.push(RollReference { joint: topo.joints[j].name.clone(), me, them, other_is_parent, s2 });
    }
    out
}

/// A hinge plane's doubled roll angle in a frame, (cos 2θ, sin 2θ, weight), where it is seen.
type RollAngle = Option<(f64, f64, f64)>;

/// The smallest rotation taking unit vector `a` onto unit vector `b`; `None` when they are
/// opposite.
fn swing(a: &Vector3<f64>, b: &Vector3<f64>) -> Option<UnitQuaternion<f64>> {
    let w = 1.0 + a.dot(b);
    if w < 1e-9 {
        return None;
    }
    let v = a.cross(b);
    Some(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, v.x, v.y, v.z)))
}

/// The rotation of a line segment in every frame: its Y axis along `d`, held to the parent by
/// the smallest turn from the segment's mean direction in the parent, then turned about Y by
/// the roll the hinge planes give. `parent` is the parent's poses (the world without one).
/// Returns the rotations and the joints whose planes fixed it.
fn line_rotations(
    nf: usize,
    d: impl Fn(usize) -> Option<Vector3<f64>> + Sync,
    parent: Option<&Poses>,
    refs: &[RollReference],
    rate: f64,
) -> (Vec<Option<UnitQuaternion<f64>>>, Option<String>) {
    let parent_rot = |f: usize| -> Option<UnitQuaternion<f64>> {
        match parent {
            Some(p) => p.get(f).map(|x| x.rotation),
            None => Some(UnitQuaternion::identity()),
        }
    };
    // The direction in the parent, found where wanted rather than kept per frame.
    let local = |f: usize| Some(parent_rot(f)?.inverse() * d(f)?.try_normalize(1e-12)?);
    let mean = (0..nf).filter_map(local).sum::<Vector3<f64>>();
    let d_ref = mean.try_normalize(1e-9).unwrap_or_else(Vector3::y);
    let q0 = UnitQuaternion::rotation_between(&Vector3::y(), &d_ref)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    // Frames on their own are on all cores.
    let mut base: Vec<Option<UnitQuaternion<f64>>> =
        (0..nf).into_par_iter().map(|f| Some(parent_rot(f)? * swing(&d_ref, &local(f)?)? * q0)).collect();
    if refs.is_empty() {
        return (base, None);
    }
    // Each reference as a doubled angle about Y in the base frame (lines: sign-free), weighted,
    // kept as its cosine and sine: (cos 2θ, sin 2θ, w) for θ = atan2(−z, x).
    let angle = |r: &RollReference, f: usize| -> RollAngle {
        let (n, w) = r.normal(f)?;
        let b = base[f]?.inverse() * n;
        let r2 = b.x * b.x + b.z * b.z;
        Some(if r2 > 0.0 { ((b.x * b.x - b.z * b.z) / r2, -2.0 * b.x * b.z / r2, w) } else { (1.0, 0.0, w) })
    };
    // Constant offsets between references, as doubled angles (cosine, sine), to the one of
    // most weight; a lone reference's is none. Several are kept per frame for that.
    let (angles, offset): (Vec<Vec<RollAngle>>, Vec<(f64, f64)>) = if refs.len() == 1 {
        (Vec::new(), vec![(1.0, 0.0)])
    } else {
        let angles: Vec<Vec<RollAngle>> =
            refs.iter().map(|r| (0..nf).into_par_iter().map(|f| angle(r, f)).collect()).collect();
        let total = |k: usize| angles[k].iter().flatten().map(|(_, _, w)| w).sum::<f64>();
        let k0 = (0..refs.len()).max_by(|&a, &b| total(a).total_cmp(&total(b))).expect("non-empty");
        let offset = (0..refs.len())
            .map(|k| {
                let (mut c, mut s) = (0.0, 0.0);
                for f in 0..nf {
                    if let (Some((ca, sa, wa)), Some((cb, sb, wb))) = (angles[k][f], angles[k0][f]) {
                        let w = (wa * wb).sqrt();
                        c += w * (ca * cb + sa * sb);
                        s += w * (sa * cb - ca * sb);
                    }
                }
                let r = c.hypot(s);
                if r > 0.0 { (c / r, s / r) } else { (1.0, 0.0) }
            })
            .collect();
        (angles, offset)
    };
    // Per frame the references' weighted doubled angles summed (cosine, sine, weight), each
    // frame on its own on all cores, then prefix sums of them over the frames, so that each
    // frame widens its window until the roll is pinned.
    let mut prefix = vec![(0.0, 0.0, 0.0); nf + 1];
    prefix[1..].par_iter_mut().enumerate().for_each(|(f, z)| {
        let (mut zc, mut zs, mut zw) = (0.0, 0.0, 0.0);
        for (k, &(co, so)) in offset.iter().enumerate() {
            let a = if angles.is_empty() { angle(&refs[k], f) } else { angles[k][f] };
            if let Some((c, s, w)) = a {
                zc += w * (c * co + s * so);
                zs += w * (s * co - c * so);
                zw += w;
            }
        }
        *z = (zc, zs, zw);
    });
    drop(angles);
    for f in 0..nf {
        let (pc, ps, pw) = prefix[f];
        let (zc, zs, zw) = prefix[f + 1];
        prefix[f + 1] = (pc + zc, ps + zs, pw + zw);
    }
    // A weighted mean of the references' doubled angles gives the roll with variance 1/Σw.
    let need = 1.0 / (ROLL_SIGMA_RAD * ROLL_SIGMA_RAD);
    let max_h = ((ROLL_MAX_HALF_S * rate) as usize).max(1);
    // Frames on their own: on all cores.
    let mut rolls: Vec<Option<f64>> = (0..nf)
        .into_par_iter()
        .map(|f| {
            let mut h = 0usize;
            loop {
                let (lo, hi) = (f.saturating_sub(h), (f + h + 1).min(nf));
                let w = prefix[hi].2 - prefix[lo].2;
                if w >= need || h >= max_h {
                    return (w > 0.0).then(|| 0.5 * (prefix[hi].1 - prefix[lo].1).atan2(prefix[hi].0 - prefix[lo].0));
                }
                h = if h == 0 { 1 } else { h * 2 };
            }
        })
        .collect();
    // Continuity: the line angle is known up to half turns.
    let mut last: Option<f64> = None;
    for roll in &mut rolls {
        let r = match (*roll, last) {
            (Some(r), Some(l)) => Some(r + std::f64::consts::PI * ((l - r) / std::f64::consts::PI).round()),
            (Some(r), None) => Some(r),
            (None, l) => l,
        };
        if r.is_some() {
            last = r;
        }
        *roll = r;
    }
    // The base turned by its roll, in place.
    base.par_iter_mut().zip(&rolls).for_each(|(b, r)| {
        *b = b.zip(*r).map(|(b, r)| b * UnitQuaternion::from_axis_angle(&Unit::new_unchecked(Vector3::y()), r));
    });
    let names: Vec<&str> = refs.iter().map(|r| r.joint.as_str()).collect();
    (base, Some(names.join(" and ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quaternion_fit_agrees_with_kabsch() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut worst: (f64, f64) = (0.0, 0.0);
        for trial in 0..2000 {
            let n = 3 + trial % 3;
            let local: Vec<Vector3<f64>> =
                (0..n).map(|_| Vector3::from_fn(|_, _| rng.random_range(-0.08..0.08))).collect();
            let axis = Unit::new_normalize(Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)));
            let truth = Isometry3::from_parts(
                Translation3::new(rng.random_range(-1.0..1.0), 1.0, 0.3),
                UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0..std::f64::consts::PI)),
            );
            let noise = if trial % 2 == 0 { 0.0 } else { 0.01 };
            let world: Vec<Vector3<f64>> = local
                .iter()
                .map(|l| (truth * Point3::from(*l)).coords + Vector3::from_fn(|_, _| rng.random_range(-noise..=noise)))
                .collect();
            let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.5..2.0)).collect();
            let (Some(a), Some(b)) = (quick_rigid_fit(&local, &world, &w), rigid_fit(&local, &world, Some(&w))) else {
                panic!("trial {trial}: no fit");
            };
            worst.0 = worst.0.max(a.rotation.angle_to(&b.rotation));
            worst.1 = worst.1.max((a.translation.vector - b.translation.vector).norm());
        }
        assert!(worst.0 < 1e-9 && worst.1 < 1e-10, "{worst:?}");
    }

    #[test]
    fn horns_characteristic_polynomial_in_closed_form() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let s: Matrix3<f64> = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let n = horn_matrix(&s);
            let n2 = n * n;
            assert!((n2.trace() - 4.0 * s.norm_squared()).abs() < 1e-12);
            assert!((n2.component_mul(&n).sum() - 24.0 * s.determinant()).abs() < 1e-12);
            assert!((det4(&n) - n.determinant()).abs() < 1e-12);
        }
    }

    #[test]
    fn smoothing_removes_a_jump_and_fills_a_gap() {
        let truth = |f: usize| Vector3::new((f as f64 * 0.05).sin(), 1.0 + 0.1 * (f as f64 * 0.03).cos(), 0.0);
        let mut track: Vec<Option<Vector3<f64>>> = (0..200).map(|f| Some(truth(f))).collect();
        track[50] = Some(truth(50) + Vector3::new(0.08, 0.0, 0.0));
        track[100] = None;
        track[101] = None;
        let (s, rejected) = smooth(&track, 4, 1e-4, &mut SmoothScratch::default());
        assert_eq!(rejected, 1);
        assert!((s[50].unwrap() - truth(50)).norm() < 1e-4);
        assert!((s[100].unwrap() - truth(100)).norm() < 1e-4);
    }

    /// The fit with the centre's sample follows from the fit without it, and a window's bits
    /// from the bit set.
    #[test]
    fn a_window_fit_with_its_centre_follows_from_the_one_without() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let h = 5;
        let mut checked = 0;
        for _ in 0..500 {
            let mask: u64 = rng.random_range(0..(1u64 << (2 * h + 1))) | (1 << h);
            let y: Vec<f64> = (0..=2 * h).map(|_| rng.random_range(-1.0..1.0)).collect();
            let fit = |w: &[f64]| w.iter().zip(&y).map(|(w, y)| w * y).sum::<f64>();
            let (Some((with, _)), Some((without, a))) =
                (quadratic_weights(mask, h), quadratic_weights(mask & !(1 << h), h))
            else {
                continue;
            };
            let (p, x) = (fit(&without), y[h]);
            assert!((fit(&with) - (p + (x - p) * (a / (1.0 + a)))).abs() < 1e-12, "mask {mask:b}");
            checked += 1;
        }
        assert!(checked > 300);
        let bits = [0x8000_0000_0000_0001u64, 0b1011];
        assert_eq!(bit_range(&bits, 0, 3), 0b001);
        assert_eq!(bit_range(&bits, 62, 5), 0b11_10);
        assert_eq!(bit_range(&bits, 126, 5), 0);
    }

    #[test]
    fn the_smoothing_factor_matches_the_savitzky_golay_weights() {
        // Quadratic fit over 9 samples: weights (-21, 14, 39, 54, 59, 54, 39, 14, -21)/231.
        let w = [-21.0, 14.0, 39.0, 54.0, 59.0, 54.0, 39.0, 14.0, -21.0f64];
        let expected = (w.iter().map(|x| x * x).sum::<f64>()).sqrt() / 231.0;
        assert!((smoothing_factor(4) - expected).abs() < 1e-12);
    }
}
