//! Rotation conversions: BVH Euler angles ↔ quaternions for all six axis orders, quaternion ↔
//! ortho6D (Zhou et al. 2019, "On the Continuity of Rotation Representations in Neural
//! Networks"), and removal of quaternion sign discontinuities over time.
//!
//! BVH semantics: a joint whose channels read `Zrotation Xrotation Yrotation` has the local
//! rotation `R = Rz(z) · Rx(x) · Ry(y)` (intrinsic, applied to column vectors), which is glam's
//! [`EulerRot::ZXY`]. Angles in files are degrees; every function here takes radians unless its
//! name says `deg`.

use glam::{DMat3, DQuat, DVec3, EulerRot};
use serde::{Deserialize, Serialize};

/// One of the three coordinate axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Axis {
    /// The X axis.
    X,
    /// The Y axis.
    Y,
    /// The Z axis.
    Z,
}

impl Axis {
    /// The unit vector of this axis.
    pub fn unit(self) -> DVec3 {
        match self {
            Axis::X => DVec3::X,
            Axis::Y => DVec3::Y,
            Axis::Z => DVec3::Z,
        }
    }

    /// The component index (0, 1, 2).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The order of a joint's three rotation channels, as written on its CHANNELS line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EulerOrder {
    /// `Xrotation Yrotation Zrotation`.
    XYZ,
    /// `Xrotation Zrotation Yrotation`.
    XZY,
    /// `Yrotation Xrotation Zrotation`.
    YXZ,
    /// `Yrotation Zrotation Xrotation`.
    YZX,
    /// `Zrotation Xrotation Yrotation`.
    ZXY,
    /// `Zrotation Yrotation Xrotation`.
    ZYX,
}

impl EulerOrder {
    /// All six orders.
    pub const ALL: [EulerOrder; 6] = [
        EulerOrder::XYZ,
        EulerOrder::XZY,
        EulerOrder::YXZ,
        EulerOrder::YZX,
        EulerOrder::ZXY,
        EulerOrder::ZYX,
    ];

    /// The order of three distinct axes, or `None` if an axis repeats.
    pub fn from_axes(axes: [Axis; 3]) -> Option<Self> {
        use Axis::*;
        Some(match axes {
            [X, Y, Z] => EulerOrder::XYZ,
            [X, Z, Y] => EulerOrder::XZY,
            [Y, X, Z] => EulerOrder::YXZ,
            [Y, Z, X] => EulerOrder::YZX,
            [Z, X, Y] => EulerOrder::ZXY,
            [Z, Y, X] => EulerOrder::ZYX,
            _ => return None,
        })
    }

    /// The axes in channel order.
    pub fn axes(self) -> [Axis; 3] {
        use Axis::*;
        match self {
            EulerOrder::XYZ => [X, Y, Z],
            EulerOrder::XZY => [X, Z, Y],
            EulerOrder::YXZ => [Y, X, Z],
            EulerOrder::YZX => [Y, Z, X],
            EulerOrder::ZXY => [Z, X, Y],
            EulerOrder::ZYX => [Z, Y, X],
        }
    }

    /// The equivalent glam intrinsic order.
    pub fn to_glam(self) -> EulerRot {
        match self {
            EulerOrder::XYZ => EulerRot::XYZ,
            EulerOrder::XZY => EulerRot::XZY,
            EulerOrder::YXZ => EulerRot::YXZ,
            EulerOrder::YZX => EulerRot::YZX,
            EulerOrder::ZXY => EulerRot::ZXY,
            EulerOrder::ZYX => EulerRot::ZYX,
        }
    }
}

/// Quaternion of BVH Euler angles in degrees, given in channel order.
pub fn quat_from_euler_deg(order: EulerOrder, angles_deg: [f64; 3]) -> DQuat {
    let [a, b, c] = angles_deg.map(f64::to_radians);
    DQuat::from_euler(order.to_glam(), a, b, c)
}

/// BVH Euler angles in degrees (channel order) of a quaternion, choosing among the equivalent
/// solutions (the two Tait–Bryan branches and 360° wraps) the one nearest to `hint`.
///
/// With `hint` equal to the angles a rotation was built from, the original angles come back (up to
/// rounding), so loading and saving a file reproduces its values.
pub fn quat_to_euler_deg(order: EulerOrder, q: DQuat, hint: Option<[f64; 3]>) -> [f64; 3] {
    let (a, b, c) = q.normalize().to_euler(order.to_glam());
    let principal = [a, b, c].map(f64::to_degrees);
    let Some(hint) = hint else { return principal };
    // The other branch of an intrinsic Tait–Bryan decomposition: (a + 180, 180 - b, c + 180).
    let other = [
        principal[0] + 180.0,
        180.0 - principal[1],
        principal[2] + 180.0,
    ];
    let wrap = |angles: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|i| {
            let d = angles[i] - hint[i];
            angles[i] - 360.0 * (d / 360.0).round()
        })
    };
    let dist = |angles: &[f64; 3]| -> f64 { (0..3).map(|i| (angles[i] - hint[i]).powi(2)).sum() };
    let (p, o) = (wrap(principal), wrap(other));
    if dist(&o) < dist(&p) { o } else { p }
}

/// The ortho6D representation of a rotation: the first two columns of its matrix,
/// `[R00, R10, R20, R01, R11, R21]`.
pub fn quat_to_ortho6d(q: DQuat) -> [f64; 6] {
    let m = DMat3::from_quat(q);
    [
        m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z,
    ]
}

/// The rotation of an ortho6D vector, by Gram–Schmidt on its two columns. Any input that is not
/// degenerate (two non-parallel, non-zero columns) gives a valid rotation; a degenerate one gives
/// the identity.
pub fn ortho6d_to_quat(v: [f64; 6]) -> DQuat {
    let a0 = DVec3::new(v[0], v[1], v[2]);
    let a1 = DVec3::new(v[3], v[4], v[5]);
    let Some(b0) = a0.try_normalize() else {
        return DQuat::IDENTITY;
    };
    let Some(b1) = (a1 - b0 * b0.dot(a1)).try_normalize() else {
        return DQuat::IDENTITY;
    };
    let b2 = b0.cross(b1);
    DQuat::from_mat3(&DMat3::from_cols(b0, b1, b2)).normalize()
}

/// Flips quaternions along time so that consecutive ones have a non-negative dot product
/// (`remove_quat_discontinuities` of the LaFAN1 code). `quats` is frame-major: frame `f`, joint `j`
/// at `f * joints + j`.
pub fn remove_quat_discontinuities(quats: &mut [DQuat], joints: usize) {
    if joints == 0 {
        return;
    }
    for f in 1..quats.len() / joints {
        align_to_previous_frame(quats, joints, f);
    }
}

/// One step of [`remove_quat_discontinuities`]: flips each quaternion of frame `frame` whose dot
/// product with the same joint's quaternion at `frame − 1` is negative. Frame 0, and frames
/// outside `quats`, are left alone.
pub fn align_to_previous_frame(quats: &mut [DQuat], joints: usize, frame: usize) {
    if frame == 0 || joints == 0 || (frame + 1) * joints > quats.len() {
        return;
    }
    for j in 0..joints {
        let prev = quats[(frame - 1) * joints + j];
        let q = &mut quats[frame * joints + j];
        if prev.dot(*q) < 0.0 {
            *q = -*q;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis_matrix(axis: Axis, deg: f64) -> DMat3 {
        let (s, c) = deg.to_radians().sin_cos();
        // Right-handed rotation matrices written out by hand (columns listed).
        match axis {
            Axis::X => DMat3::from_cols(
                DVec3::new(1.0, 0.0, 0.0),
                DVec3::new(0.0, c, s),
                DVec3::new(0.0, -s, c),
            ),
            Axis::Y => DMat3::from_cols(
                DVec3::new(c, 0.0, -s),
                DVec3::new(0.0, 1.0, 0.0),
                DVec3::new(s, 0.0, c),
            ),
            Axis::Z => DMat3::from_cols(
                DVec3::new(c, s, 0.0),
                DVec3::new(-s, c, 0.0),
                DVec3::new(0.0, 0.0, 1.0),
            ),
        }
    }

    const ANGLES: [[f64; 3]; 5] = [
        [10.0, 20.0, 30.0],
        [-75.5, 44.0, 170.0],
        [120.0, -89.0, -35.0],
        [0.0, 0.0, 0.0],
        [179.0, 60.0, -179.5],
    ];

    #[test]
    fn euler_matches_hand_built_matrices_for_all_orders() {
        for order in EulerOrder::ALL {
            for angles in ANGLES {
                let axes = order.axes();
                let want = axis_matrix(axes[0], angles[0])
                    * axis_matrix(axes[1], angles[1])
                    * axis_matrix(axes[2], angles[2]);
                let got = DMat3::from_quat(quat_from_euler_deg(order, angles));
                assert!(
                    got.abs_diff_eq(want, 1e-12),
                    "{order:?} {angles:?}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn euler_round_trip_all_orders_with_and_without_hint() {
        for order in EulerOrder::ALL {
            for angles in ANGLES {
                let q = quat_from_euler_deg(order, angles);
                // With the original as hint, the original angles come back.
                let back = quat_to_euler_deg(order, q, Some(angles));
                for i in 0..3 {
                    assert!(
                        (back[i] - angles[i]).abs() < 1e-9,
                        "{order:?} {angles:?} -> {back:?}"
                    );
                }
                // Without a hint, an equivalent rotation comes back.
                let principal = quat_to_euler_deg(order, q, None);
                let q2 = quat_from_euler_deg(order, principal);
                assert!(q.dot(q2).abs() > 1.0 - 1e-12, "{order:?} {angles:?}");
            }
        }
    }

    #[test]
    fn euler_hint_picks_other_branch_and_wraps() {
        let order = EulerOrder::ZXY;
        let angles = [30.0, 120.0, -200.0]; // middle angle outside [-90, 90], last beyond -180
        let q = quat_from_euler_deg(order, angles);
        let back = quat_to_euler_deg(order, q, Some([29.0, 119.0, -199.0]));
        for i in 0..3 {
            assert!((back[i] - angles[i]).abs() < 1e-9, "{back:?}");
        }
    }

    #[test]
    fn ortho6d_round_trip() {
        for order in EulerOrder::ALL {
            for angles in ANGLES {
                let q = quat_from_euler_deg(order, angles);
                let v = quat_to_ortho6d(q);
                let q2 = ortho6d_to_quat(v);
                assert!(q.dot(q2).abs() > 1.0 - 1e-12);
                // Columns: the first is R·x, the second R·y.
                let rx = q * DVec3::X;
                assert!((DVec3::new(v[0], v[1], v[2]) - rx).length() < 1e-12);
            }
        }
        // Gram–Schmidt repairs a perturbed, unnormalised input into the nearest valid frame.
        let q = ortho6d_to_quat([2.0, 0.0, 0.0, 0.3, 5.0, 0.0]);
        assert!(q.abs_diff_eq(DQuat::IDENTITY, 1e-12));
        assert_eq!(ortho6d_to_quat([0.0; 6]), DQuat::IDENTITY);
    }

    #[test]
    fn discontinuities_are_removed() {
        let a = DQuat::from_rotation_y(0.1);
        let mut qs = vec![a, -a, a, -DQuat::from_rotation_y(0.2)];
        remove_quat_discontinuities(&mut qs, 1);
        for w in qs.windows(2) {
            assert!(w[0].dot(w[1]) >= 0.0);
        }
        assert_eq!(qs[0], a);
    }
}
