//! Poses as seven numbers, the form every file of automoma writes them in: `[x, y, z, qw, qx,
//! qy, qz]`, metres and a unit quaternion, scalar first.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// `[x, y, z, qw, qx, qy, qz]` of a pose.
pub fn pose7(p: &Isometry3<f64>) -> [f64; 7] {
    let (t, r) = (p.translation.vector, p.rotation);
    [t.x, t.y, t.z, r.w, r.i, r.j, r.k]
}

/// The pose of `[x, y, z, qw, qx, qy, qz]` (the quaternion normalised).
pub fn iso_of(p: &[f64; 7]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6])),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seven_numbers_round_trip() {
        let p =
            Isometry3::from_parts(Translation3::new(1.0, -2.0, 0.5), UnitQuaternion::from_euler_angles(0.3, -0.2, 2.0));
        let back = iso_of(&pose7(&p));
        assert!((back.translation.vector - p.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&p.rotation) < 1e-12);
    }
}
