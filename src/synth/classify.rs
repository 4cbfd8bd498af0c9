//! The type of a joint synthesized from its motion (`--topology auto`): `fixed` when the
//! child does not turn relative to the parent beyond the noise, `revolute` when one axis
//! explains the turning to within the noise, `spherical` otherwise.
//!
//! Both tests hold an RMS rotation to the same tolerance: three standard deviations of the
//! relative rotation's noise (from both segments' estimated noise), at least 0.01° (the
//! rounding of a BVH written with two decimals), unless the user gives one.

use super::joint::{mean_rotation, twist_about};
use super::noise::Noise;
use super::screw::principal_direction;
use crate::skeleton::TypeChoice;
use crate::topology::JointType;
use nalgebra::{Unit, UnitQuaternion, Vector3};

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

/// The type the relative rotations of a joint (child in parent, one per measured frame) call
/// for, with the figures it was chosen by. `tolerance_deg` as from [`tolerance_deg`] or given.
pub fn classify(relative: &[UnitQuaternion<f64>], tolerance_deg: f64) -> (JointType, TypeChoice) {
    let mean = mean_rotation(relative.iter());
    let spread: Vec<UnitQuaternion<f64>> = relative.iter().map(|q| q * mean.inverse()).collect();
    let rotation_rms = rms(spread.iter().map(|d| d.angle()));
    // A hinge turns every frame about one axis (in the parent's frame) from the mean: the
    // rotation vectors from the mean all lie along it.
    let dirs: Vec<(Vector3<f64>, f64)> =
        spread.iter().filter_map(|d| d.axis().map(|a| (a.into_inner(), d.angle().powi(2)))).collect();
    let axis = principal_direction(&dirs).map(Unit::into_inner).unwrap_or_else(Vector3::x);
    let off_axis = rms(spread.iter().map(|d| {
        let th = twist_about(d, &axis);
        UnitQuaternion::from_axis_angle(&Unit::new_unchecked(axis), th).angle_to(d)
    }));
    let choice = TypeChoice {
        rotation_rms_deg: rotation_rms.to_degrees(),
        off_axis_rms_deg: off_axis.to_degrees(),
        tolerance_deg,
    };
    // A hinge needs a turning range that fixes its axis; below it a ball joint follows.
    let angles: Vec<f64> = spread.iter().map(|d| twist_about(d, &axis)).collect();
    let range =
        angles.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - angles.iter().cloned().fold(f64::INFINITY, f64::min);
    let kind = if choice.rotation_rms_deg <= tolerance_deg {
        JointType::Fixed
    } else if choice.off_axis_rms_deg <= tolerance_deg && range.to_degrees() >= MIN_HINGE_RANGE_DEG {
        JointType::Revolute
    } else {
        JointType::Spherical
    };
    (kind, choice)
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
}
