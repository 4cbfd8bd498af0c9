//! The type of a joint synthesized from its motion (`--topology auto`): `fixed` when the
//! child does not turn relative to the parent beyond the noise, `revolute` when one axis
//! explains the turning to within the noise, `spherical` otherwise. A joint the topology
//! makes `free` (a BVH joint that translates against its parent) stays free.
//!
//! Both tests hold an RMS rotation to the same tolerance: three standard deviations of the
//! relative rotation's noise (from both segments' estimated noise), at least 0.01° (the
//! rounding of a BVH written with two decimals), unless the user gives one.

use super::joint::mean_rotation;
use super::noise::Noise;
use super::screw::principal_axis;
use crate::capture::Track;
use crate::skeleton::{TypeChoice, wrap_angle};
use crate::topology::{JointType, Topology};
use nalgebra::{Matrix3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;

/// A hinge's smallest range of motion, in degrees: below it (twice the range under which a
/// fitted hinge counts as never moved) its axis is too poorly fixed to be worth a hinge.
pub const MIN_HINGE_RANGE_DEG: f64 = 1.0;
/// The smallest tolerance derived from the noise, in degrees.
pub const MIN_TOLERANCE_DEG: f64 = 0.01;

/// The tolerance for a joint between segments of noise `parent` and `child`, in degrees:
/// three standard deviations of the RMS angle of the relative rotation's noise.
pub fn tolerance_deg(parent: Noise, child: Noise) -> f64 {
    let per_axis = parent.rotation_rad.hypot(child.rotation_rad);
    (3.0 * 3f64.sqrt() * per_axis).to_degrees().max(MIN_TOLERANCE_DEG)
}

/// A joint whose child turns by less than this from its first measured frame's rotation in
/// every frame (radians, 0.2″: a BVH's six decimals of a degree round to less) is carried
/// rigidly by its parent, up to rounding. Its child's rotation noise is taken as its
/// parent's, without an estimate of its own: the fourth differences of the two rotations
/// differ by at most 20 times this, so the two estimates (their median over 5.6) by at most
/// 4·10⁻⁶ rad, less than the estimate's floor ([`super::noise::MIN_ROTATION_RAD`]).
const RIGID_RAD: f64 = 1e-6;

/// The topology with each joint's type synthesized from the measured poses (`meas`, in
/// topology order), each joint's figures, and each segment's rotation noise where it was
/// estimated.
pub struct Synthesized {
    pub topology: Topology,
    pub choices: Vec<Option<TypeChoice>>,
    /// Per segment, the rotation noise in radians (given, or estimated: a joint's type needs
    /// no more). A segment carried rigidly by its parent turns with it: its rotation noise
    /// is its parent's.
    pub rotation_noise: Vec<f64>,
}

/// Synthesizes the type of every joint of `topo`. `noise` is the segments' noise when known;
/// `tolerance_deg_given` the user's tolerance, else each joint's from [`tolerance_deg`].
pub fn synthesize(
    topo: &Topology,
    meas: &[Track],
    noise: Option<&[Noise]>,
    tolerance_deg_given: Option<f64>,
) -> Synthesized {
    let relative = |j: usize| {
        let tj = &topo.joints[j];
        meas[tj.parent].iter().zip(meas[tj.child].iter()).filter_map(|pc| match pc {
            (Some(p), Some(c)) => Some(p.rotation.inverse() * c.rotation),
            _ => None,
        })
    };
    // Per joint, the figures of a rigid one (its child carried by its parent): its rigidity
    // and mean are found in one pass over its turns, its spread in a second.
    let still: Vec<Option<RigidFigures>> =
        (0..topo.joints.len()).into_par_iter().map(|j| rigid_figures(relative(j))).collect();
    // Per segment, whether its parent joint carries it rigidly (the root: no).
    let rigid: Vec<bool> =
        (0..topo.segments.len()).map(|s| topo.parent_joint[s].is_some_and(|j| still[j].is_some())).collect();
    let estimated: Vec<Option<f64>> = match noise {
        Some(n) => n.iter().map(|n| Some(n.rotation_rad)).collect(),
        None => (0..topo.segments.len())
            .into_par_iter()
            .map(|s| (!rigid[s]).then(|| super::noise::estimate_rotation(meas[s])))
            .collect(),
    };
    let mut rotation_noise = vec![0.0; topo.segments.len()];
    for s in 0..topo.segments.len() {
        rotation_noise[s] = match (estimated[s], topo.parent_joint[s]) {
            (Some(r), _) => r,
            (None, Some(j)) => rotation_noise[topo.joints[j].parent],
            (None, None) => Noise::FLOOR.rotation_rad,
        };
    }
    // A free joint stays free: its child's pose in the parent is its motion, not a turn. (The
    // topology's copy, which takes the types, is made beside it.)
    let typing = || -> Vec<Option<(JointType, TypeChoice)>> {
        (0..topo.joints.len())
            .into_par_iter()
            .map(|j| {
                let tj = &topo.joints[j];
                if tj.kind == JointType::Free {
                    return None;
                }
                let at = |s: usize| Noise { translation_m: 0.0, rotation_rad: rotation_noise[s] };
                let tolerance = tolerance_deg_given.unwrap_or_else(|| tolerance_deg(at(tj.parent), at(tj.child)));
                if let Some(figures) = still[j]
                    && let Some(typed) = figures.classify(tolerance)
                {
                    return Some(typed);
                }
                Some(classify(&relative(j).collect::<Vec<_>>(), tolerance))
            })
            .collect()
    };
    let (mut topology, typed) = rayon::join(|| topo.clone(), typing);
    let mut choices = Vec::with_capacity(typed.len());
    for (tj, typed) in topology.joints.iter_mut().zip(typed) {
        if let Some((kind, _)) = typed {
            tj.kind = kind;
        }
        choices.push(typed.map(|(_, choice)| choice));
    }
    Synthesized { topology, choices, rotation_noise }
}

/// The type the relative rotations of a joint (child in parent, one per measured frame) call
/// for, with the figures it was chosen by. `tolerance_deg` as from [`tolerance_deg`] or given.
pub fn classify(relative: &[UnitQuaternion<f64>], tolerance_deg: f64) -> (JointType, TypeChoice) {
    let mean = mean_rotation(relative.iter()).inverse();
    // Each frame's turn from the mean as (w, v) with w ≥ 0, and its angle 2·atan2(|v|, w)
    // (by the series where it is small).
    let spread: Vec<(f64, Vector3<f64>, f64)> = relative
        .iter()
        .map(|q| {
            let d = (q * mean).into_inner();
            let (w, v) = if d.w < 0.0 { (-d.w, -d.imag()) } else { (d.w, d.imag()) };
            (w, v, super::frames::double_half_angle(v.norm_squared(), w))
        })
        .collect();
    let rotation_rms = rms(spread.iter().map(|s| s.2));
    // A hinge turns every frame about one axis (in the parent's frame) from the mean: the
    // rotation vectors from the mean all lie along it (each weighted by its angle squared).
    let mut scatter = Matrix3::zeros();
    for (_, v, angle) in &spread {
        let n2 = v.norm_squared();
        if n2 > 0.0 {
            scatter += (angle * angle / n2) * v * v.transpose();
        }
    }
    let axis = principal_axis(&scatter).map(Unit::into_inner).unwrap_or_else(Vector3::x);
    // Split each turn into a twist about the axis and a swing off it: the twist keeps w and
    // the axial part p of v, so the swing's angle is 2·atan2(√(|v|² − p²), √(w² + p²)).
    let off_axis = rms(spread.iter().map(|(w, v, _)| {
        let p = v.dot(&axis);
        super::frames::double_half_angle((v.norm_squared() - p * p).max(0.0), (w * w + p * p).sqrt())
    }));
    let choice = TypeChoice {
        rotation_rms_deg: rotation_rms.to_degrees(),
        off_axis_rms_deg: off_axis.to_degrees(),
        tolerance_deg,
    };
    // A hinge needs a turning range that fixes its axis; below it a ball joint follows.
    let hinge_range = || {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (w, v, _) in &spread {
            let twist = wrap_angle(2.0 * v.dot(&axis).atan2(*w));
            lo = lo.min(twist);
            hi = hi.max(twist);
        }
        hi - lo
    };
    let kind = if choice.rotation_rms_deg <= tolerance_deg {
        JointType::Fixed
    } else if choice.off_axis_rms_deg <= tolerance_deg && hinge_range().to_degrees() >= MIN_HINGE_RANGE_DEG {
        JointType::Revolute
    } else {
        JointType::Spherical
    };
    (kind, choice)
}

/// The figures [`classify`] gives a joint that turns by less than [`RIGID_RAD`] from its
/// first frame, from the same definitions taken to the small angles there (to a relative 10⁻⁹
/// and better). Each turn from the mean is taken as in `classify`, and the off-axis RMS, the
/// turn left by the best hinge, is 2·√((tr S − λ_max(S))/n) of the turns' scatter S = Σ v·vᵀ.
/// `None` for a joint that is not rigid, or has no frames.
fn rigid_figures(relative: impl Iterator<Item = UnitQuaternion<f64>>) -> Option<RigidFigures> {
    // One pass: every turn near the first, summed as `mean_rotation` sums them, and kept for
    // the second.
    let mut turns = relative;
    let first = turns.next()?;
    let (to_first, f) = (first.inverse(), *first.quaternion());
    let mut sum = f;
    // Room for a short capture's frames at once (a long one's grows, and one that turns
    // early takes no more than this).
    let mut kept = Vec::with_capacity(turns.size_hint().1.unwrap_or(0).min(1023) + 1);
    kept.push(first);
    for q in turns {
        if (to_first * q).imag().norm() >= 0.5 * RIGID_RAD {
            return None;
        }
        kept.push(q);
        let q = *q.quaternion();
        sum += if q.dot(&f) < 0.0 { -q } else { q };
    }
    let mean = nalgebra::Unit::try_new(sum, 1e-12).unwrap_or_else(UnitQuaternion::identity).inverse();
    let (mut angle2, mut scatter, mut n) = (0.0, Matrix3::zeros(), 0usize);
    for q in kept {
        let d = (q * mean).into_inner();
        let (w, v) = if d.w < 0.0 { (-d.w, -d.imag()) } else { (d.w, d.imag()) };
        let angle = super::frames::double_half_angle(v.norm_squared(), w);
        angle2 += angle * angle;
        scatter += v * v.transpose();
        n += 1;
    }
    let left = (scatter.trace() - scatter.symmetric_eigenvalues().max()).max(0.0);
    Some(RigidFigures {
        rotation_rms_deg: (angle2 / n as f64).sqrt().to_degrees(),
        off_axis_rms_deg: (2.0 * (left / n as f64).sqrt()).to_degrees(),
    })
}

/// [`rigid_figures`]' result.
#[derive(Debug, Clone, Copy)]
struct RigidFigures {
    rotation_rms_deg: f64,
    off_axis_rms_deg: f64,
}

impl RigidFigures {
    /// The joint's type, `fixed`, with its figures; `None` where the tolerance is below the
    /// turning (a given one of under 10⁻⁴°): then [`classify`] decides.
    fn classify(self, tolerance_deg: f64) -> Option<(JointType, TypeChoice)> {
        let choice = TypeChoice {
            rotation_rms_deg: self.rotation_rms_deg,
            off_axis_rms_deg: self.off_axis_rms_deg,
            tolerance_deg,
        };
        (choice.rotation_rms_deg <= tolerance_deg).then_some((JointType::Fixed, choice))
    }
}

fn rms(x: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in x {
        s += v * v;
        n += 1;
    }
    if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noisy(rng: &mut ChaCha8Rng, q: UnitQuaternion<f64>, sigma: f64) -> UnitQuaternion<f64> {
        let w = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * sigma * 3f64.sqrt());
        UnitQuaternion::from_scaled_axis(w) * q
    }

    #[test]
    fn still_hinged_and_ball_motions_get_their_types() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sigma = 0.05f64.to_radians();
        let noise = Noise { translation_m: 1e-4, rotation_rad: sigma / 2f64.sqrt() };
        let tol = tolerance_deg(noise, noise);
        let zero = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let axis = Unit::new_normalize(Vector3::new(0.2, 1.0, -0.4));
        let n = 400;
        let still: Vec<_> = (0..n).map(|_| noisy(&mut rng, zero, sigma)).collect();
        let hinge: Vec<_> = (0..n)
            .map(|f| {
                let th = 1.2 * (f as f64 * 0.05).sin();
                noisy(&mut rng, UnitQuaternion::from_axis_angle(&axis, th) * zero, sigma)
            })
            .collect();
        // A hinge that also turns 1° about another axis is no hinge.
        let wobble: Vec<_> = (0..n)
            .map(|f| {
                let t = f as f64 * 0.05;
                let off = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians() * (3.0 * t).cos());
                noisy(&mut rng, off * UnitQuaternion::from_axis_angle(&axis, 1.2 * t.sin()) * zero, sigma)
            })
            .collect();
        let (k, c) = classify(&still, tol);
        assert_eq!(k, JointType::Fixed, "{c:?}");
        let (k, c) = classify(&hinge, tol);
        assert_eq!(k, JointType::Revolute, "{c:?}");
        // The off-axis RMS is the noise's: about √2 σ of the three-axis σ.
        assert!((c.off_axis_rms_deg / (2f64.sqrt() * sigma.to_degrees()) - 1.0).abs() < 0.15, "{c:?}");
        let (k, c) = classify(&wobble, tol);
        assert_eq!(k, JointType::Spherical, "{c:?}");
        // Given a looser tolerance, the wobbling joint is a hinge.
        assert_eq!(classify(&wobble, 2.0).0, JointType::Revolute);
    }

    #[test]
    fn a_rigid_joint_gets_the_figures_of_the_full_test() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let zero = UnitQuaternion::from_euler_angles(-0.7, 0.4, 2.0);
        // Rounding-sized turns: within RIGID_RAD of the first frame, one axis dominant.
        let axis = Vector3::new(0.3, -0.8, 0.5).normalize();
        let turns: Vec<_> = (0..40)
            .map(|f| {
                let w = axis * (2e-7 * (f as f64 * 0.3).sin())
                    + Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * 3e-8);
                UnitQuaternion::from_scaled_axis(w) * zero
            })
            .collect();
        let (kind, full) = classify(&turns, MIN_TOLERANCE_DEG);
        let figures = rigid_figures(turns.iter().copied()).expect("rigid");
        let (k, fast) = figures.classify(MIN_TOLERANCE_DEG).expect("fixed");
        assert_eq!((kind, k), (JointType::Fixed, JointType::Fixed));
        assert!(full.off_axis_rms_deg > 0.05 * full.rotation_rms_deg, "{full:?}");
        for (a, b) in [(fast.rotation_rms_deg, full.rotation_rms_deg), (fast.off_axis_rms_deg, full.off_axis_rms_deg)] {
            assert!((a / b - 1.0).abs() < 1e-9, "{fast:?} against {full:?}");
        }
        // A tolerance below the turning leaves the choice to the full test, and a joint that
        // turns by more than rounding has no such figures.
        assert!(figures.classify(1e-9).is_none());
        let mut moved = turns.clone();
        moved[20] = UnitQuaternion::from_scaled_axis(Vector3::x() * 1e-5) * moved[20];
        assert!(rigid_figures(moved.into_iter()).is_none());
    }
}
