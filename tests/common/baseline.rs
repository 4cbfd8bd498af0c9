//! The published baselines kinsynth is measured against, written from the papers:
//! SCoRE (Ehrig et al. 2006), the least-squares centre of `R_P·u + t_P = R_C·v + t_C` stacked
//! over all frames, and SARA (Ehrig et al. 2007), the axis from the null space of the same
//! system. Both use every frame where the two segments are measured, unweighted.

use kinsynth::Capture;
use nalgebra::{Matrix6, SymmetricEigen, Vector3, Vector6};

/// The normal equations of the SCoRE system for segments `parent` and `child`.
fn normal_system(capture: &Capture, parent: &str, child: &str) -> (Matrix6<f64>, Vector6<f64>) {
    let p = &capture.segment(parent).expect("parent segment").poses;
    let c = &capture.segment(child).expect("child segment").poses;
    let mut n = Matrix6::zeros();
    let mut rhs = Vector6::zeros();
    for (mp, mc) in p.iter().zip(c) {
        let (Some(mp), Some(mc)) = (mp, mc) else { continue };
        let rp = mp.rotation.to_rotation_matrix().into_inner();
        let rc = mc.rotation.to_rotation_matrix().into_inner();
        let b = mc.translation.vector - mp.translation.vector;
        let mut a = nalgebra::SMatrix::<f64, 3, 6>::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&rp);
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rc));
        n += a.transpose() * a;
        rhs += a.transpose() * b;
    }
    (n, rhs)
}

/// SCoRE: the joint centre in the parent's and in the child's frame.
pub fn score(capture: &Capture, parent: &str, child: &str) -> (Vector3<f64>, Vector3<f64>) {
    let (n, rhs) = normal_system(capture, parent, child);
    let x = n.lu().solve(&rhs).expect("SCoRE system is regular");
    (x.fixed_rows::<3>(0).into_owned(), x.fixed_rows::<3>(3).into_owned())
}

/// SARA: a point on the axis (the least-squares point with the null direction removed) and
/// the unit axis, both in the parent's frame.
pub fn sara(capture: &Capture, parent: &str, child: &str) -> (Vector3<f64>, Vector3<f64>) {
    let (n, rhs) = normal_system(capture, parent, child);
    let eig = SymmetricEigen::new(n);
    let k = eig.eigenvalues.imin();
    let mut x = Vector6::zeros();
    for i in 0..6 {
        if i != k {
            let e = eig.eigenvectors.column(i);
            x += e * (e.dot(&rhs) / eig.eigenvalues[i]);
        }
    }
    let axis = eig.eigenvectors.column(k).fixed_rows::<3>(0).into_owned().normalize();
    (x.fixed_rows::<3>(0).into_owned(), axis)
}

/// Distance of `point` from the line through `on` with unit direction `dir`.
pub fn line_distance(point: &Vector3<f64>, on: &Vector3<f64>, dir: &Vector3<f64>) -> f64 {
    let d = point - on;
    (d - dir * d.dot(dir)).norm()
}

/// Angle between two lines' directions, sign-free, in radians.
pub fn axis_angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.normalize().dot(&b.normalize())).abs().min(1.0).acos()
}
