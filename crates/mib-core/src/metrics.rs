//! The LaFAN1 metrics, in f64, over the generated frames of a set of windows (Harvey et al. 2020,
//! "Robust Motion In-betweening"; the conventions of REFERENCE.md):
//! - **L2Q**: mean over windows and evaluated frames of the L2 norm of the difference of all
//!   joints' global quaternions (`J×4` values, no sign canonicalisation).
//! - **L2P**: the same over global positions normalised per dimension by training statistics
//!   (a dimension with std 0 uses 1).
//! - **NPSS** (Gopalakrishnan et al. 2019): per window and quaternion dimension, the power
//!   spectrum `real(DFT(x))²` over the evaluated frames normalised to sum 1; the earth mover's
//!   distance between the cumulative spectra of truth and prediction; averaged with the truth's
//!   total power as weight (dimensions with zero power have weight 0).

use crate::error::{Error, Result};
use crate::fk::{GlobalPoses, forward_kinematics};
use crate::known::KnownFrames;
use crate::motion::Motion;
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Per-dimension statistics of global joint positions (flattened `(joint, xyz)`), for L2P.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosStats {
    /// Mean of each dimension (`pos_mean` in JSON: bundles, statistics files).
    #[serde(rename = "pos_mean")]
    pub mean: Vec<f64>,
    /// Population standard deviation (ddof 0) of each dimension (`pos_std` in JSON; 0 means
    /// "use 1").
    #[serde(rename = "pos_std")]
    pub std: Vec<f64>,
}

/// Streaming accumulator for [`PosStats`] (Welford's algorithm, f64).
#[derive(Debug, Clone)]
pub struct PosStatsBuilder {
    n: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl PosStatsBuilder {
    /// For a skeleton of `joints` joints.
    pub fn new(joints: usize) -> Self {
        PosStatsBuilder {
            n: 0,
            mean: vec![0.0; joints * 3],
            m2: vec![0.0; joints * 3],
        }
    }

    /// Adds every frame of a window; an error if the window's joints are not the skeleton's or
    /// not the builder's.
    pub fn add_window(&mut self, skeleton: &Skeleton, window: &Motion) -> Result<()> {
        if self.mean.len() != skeleton.len() * 3 {
            return Err(Error::Mismatch(format!(
                "position statistics for {} joints, the skeleton has {}",
                self.mean.len() / 3,
                skeleton.len()
            )));
        }
        let g = forward_kinematics(skeleton, window)?;
        for f in 0..g.frames() {
            self.add_positions(g.frame_positions(f))?;
        }
        Ok(())
    }

    /// Adds one frame's positions (any joints, the builder's count); an error if the count is
    /// not the builder's.
    pub fn add_positions(&mut self, positions: &[DVec3]) -> Result<()> {
        if self.mean.len() != positions.len() * 3 {
            return Err(Error::Mismatch(format!(
                "position statistics for {} joints, the frame has {}",
                self.mean.len() / 3,
                positions.len()
            )));
        }
        self.n += 1;
        let n = self.n as f64;
        for (j, p) in positions.iter().enumerate() {
            for a in 0..3 {
                let d = j * 3 + a;
                let x = p[a];
                let delta = x - self.mean[d];
                self.mean[d] += delta / n;
                self.m2[d] += delta * (x - self.mean[d]);
            }
        }
        Ok(())
    }

    /// Number of frames added.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The statistics.
    pub fn finish(&self) -> PosStats {
        let n = self.n.max(1) as f64;
        PosStats {
            mean: self.mean.clone(),
            std: self.m2.iter().map(|m| (m / n).sqrt()).collect(),
        }
    }
}

/// L2Q, L2P and NPSS of one method on one set of windows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Global quaternion error.
    pub l2q: f64,
    /// Normalised global position error.
    pub l2p: f64,
    /// Normalised power spectrum similarity.
    pub npss: f64,
    /// Mean joint position error over the evaluated frames and all joints, in the skeleton's
    /// units (cm for the Bandai-Namco skeleton). Windows differ from world space by one rigid
    /// motion, so this is the world-space error, trajectory included: L2P, normalised per axis
    /// by the training spread, hides a root that lags behind.
    #[serde(default)]
    pub mpjpe: f64,
}

/// Accumulates the metrics window by window.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    l2q_sum: f64,
    l2p_sum: f64,
    mpjpe_sum: f64,
    frames: u64,
    npss_weighted: f64,
    npss_weight: f64,
}

/// The evaluated (generated) frames of a mask.
pub fn evaluated_frames(known: &KnownFrames) -> Vec<usize> {
    (0..known.len()).filter(|&f| !known.is_known(f)).collect()
}

fn quat_dims(g: &GlobalPoses, f: usize) -> impl Iterator<Item = f64> + '_ {
    g.frame_rotations(f)
        .iter()
        .flat_map(|q| [q.w, q.x, q.y, q.z])
}

/// L2Q of one frame: the L2 norm of the difference of the joints' global quaternions (`w, x,
/// y, z` of each joint in turn; no sign canonicalisation). Joints past the shorter slice are
/// not counted.
pub fn frame_l2q(truth: &[DQuat], pred: &[DQuat]) -> f64 {
    let dq: f64 = truth
        .iter()
        .flat_map(|q| [q.w, q.x, q.y, q.z])
        .zip(pred.iter().flat_map(|q| [q.w, q.x, q.y, q.z]))
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    dq.sqrt()
}

/// L2P and the summed joint distance of one frame: the L2 norm of the position difference
/// with each dimension `j·3 + axis` divided by `std[j·3 + axis]` (a non-positive std counts as
/// 1), and `Σ_j |truth_j − pred_j|`. Joints past the shorter slice, or past `std`, are not
/// counted.
pub fn frame_l2p_distance(truth: &[DVec3], pred: &[DVec3], std: &[f64]) -> (f64, f64) {
    let mut dp = 0.0;
    let mut de = 0.0;
    for ((a, b), s) in truth.iter().zip(pred).zip(std.chunks_exact(3)) {
        de += a.distance(*b);
        for ax in 0..3 {
            let s = if s[ax] > 0.0 { s[ax] } else { 1.0 };
            dp += ((a[ax] - b[ax]) / s).powi(2);
        }
    }
    (dp.sqrt(), de)
}

/// Normalised cumulative power spectrum of one signal and its total power, with the real-part
/// convention of the LaFAN1 code: `P_k = (Σ_n x_n cos(2πkn/T))²`.
fn cumulative_spectrum(x: &[f64]) -> (Vec<f64>, f64) {
    let t = x.len();
    let power: Vec<f64> = (0..t)
        .map(|k| {
            let re: f64 = x
                .iter()
                .enumerate()
                .map(|(n, v)| {
                    v * (2.0 * std::f64::consts::PI * (k * n % t) as f64 / t as f64).cos()
                })
                .sum();
            re * re
        })
        .collect();
    let total: f64 = power.iter().sum();
    let mut acc = 0.0;
    let cdf = power
        .iter()
        .map(|p| {
            acc += if total > 0.0 { p / total } else { 0.0 };
            acc
        })
        .collect();
    (cdf, total)
}

impl MetricsAccumulator {
    /// A new, empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one window: ground truth and prediction (local motion, same canonical frame) and the
    /// frames to evaluate.
    pub fn add(
        &mut self,
        skeleton: &Skeleton,
        truth: &Motion,
        pred: &Motion,
        frames: &[usize],
        stats: &PosStats,
    ) -> Result<()> {
        if truth.frames() != pred.frames()
            || truth.joints() != pred.joints()
            || truth.joints() != skeleton.len()
        {
            return Err(Error::Mismatch(
                "truth and prediction differ in shape".into(),
            ));
        }
        if stats.std.len() != skeleton.len() * 3 {
            return Err(Error::Mismatch(format!(
                "L2P statistics have {} dimensions, the skeleton needs {}",
                stats.std.len(),
                skeleton.len() * 3
            )));
        }
        if frames.iter().any(|&f| f >= truth.frames()) {
            return Err(Error::InvalidArgument(
                "evaluated frame outside the window".into(),
            ));
        }
        let gt = forward_kinematics(skeleton, truth)?;
        let pr = forward_kinematics(skeleton, pred)?;
        for &f in frames {
            self.l2q_sum += frame_l2q(gt.frame_rotations(f), pr.frame_rotations(f));
            let (l2p, de) =
                frame_l2p_distance(gt.frame_positions(f), pr.frame_positions(f), &stats.std);
            self.l2p_sum += l2p;
            self.mpjpe_sum += de / skeleton.len() as f64;
            self.frames += 1;
        }
        if !frames.is_empty() {
            let dims = skeleton.len() * 4;
            let mut xs = vec![Vec::with_capacity(frames.len()); dims];
            let mut ys = vec![Vec::with_capacity(frames.len()); dims];
            for &f in frames {
                for (d, v) in quat_dims(&gt, f).enumerate() {
                    xs[d].push(v);
                }
                for (d, v) in quat_dims(&pr, f).enumerate() {
                    ys[d].push(v);
                }
            }
            for d in 0..dims {
                let (cg, wg) = cumulative_spectrum(&xs[d]);
                if wg <= 0.0 {
                    continue;
                }
                let (cp, _) = cumulative_spectrum(&ys[d]);
                let emd: f64 = cg.iter().zip(&cp).map(|(a, b)| (a - b).abs()).sum();
                self.npss_weighted += emd * wg;
                self.npss_weight += wg;
            }
        }
        Ok(())
    }

    /// The metrics over everything added.
    pub fn finish(&self) -> Metrics {
        let n = self.frames.max(1) as f64;
        Metrics {
            l2q: self.l2q_sum / n,
            l2p: self.l2p_sum / n,
            mpjpe: self.mpjpe_sum / n,
            npss: if self.npss_weight > 0.0 {
                self.npss_weighted / self.npss_weight
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_per_frame_metrics_follow_their_definitions() {
        let q = [DQuat::from_rotation_y(0.3), DQuat::from_rotation_x(-1.1)];
        assert_eq!(frame_l2q(&q, &q), 0.0);
        // No sign canonicalisation: -q is 2 away from q per joint.
        let neg = q.map(|r| -r);
        assert!((frame_l2q(&q, &neg) - 2.0 * 2f64.sqrt()).abs() < 1e-12);
        let a = [DVec3::new(1.0, 2.0, 3.0), DVec3::ZERO];
        let b = [DVec3::new(1.0, 2.0, 7.0), DVec3::new(3.0, 0.0, 0.0)];
        // std 0 counts as 1; z of joint 0 divided by 2.
        let (l2p, distance) = frame_l2p_distance(&a, &b, &[1.0, 1.0, 2.0, 0.0, 1.0, 1.0]);
        assert!((l2p - (4.0f64 + 9.0).sqrt()).abs() < 1e-12);
        assert!((distance - 7.0).abs() < 1e-12);
        let mut stats = PosStatsBuilder::new(2);
        stats.add_positions(&a).expect("two joints");
        stats.add_positions(&b).expect("two joints");
        assert!(stats.add_positions(&a[..1]).is_err());
        let st = stats.finish();
        assert_eq!(st.mean, vec![1.0, 2.0, 5.0, 1.5, 0.0, 0.0]);
        assert_eq!(st.std, vec![0.0, 0.0, 2.0, 1.5, 0.0, 0.0]);
    }
    use crate::skeleton::Channel;
    use glam::{DQuat, DVec3};

    fn one_joint() -> Skeleton {
        Skeleton::new(
            vec!["r".into()],
            vec![None],
            vec![DVec3::ZERO],
            vec![Channel::POSITION_ZXY.to_vec()],
            vec![None],
        )
        .expect("valid")
    }

    #[test]
    fn l2q_and_l2p_by_hand() {
        let s = one_joint();
        let gt =
            Motion::new(1, 0.1, vec![DQuat::IDENTITY; 2], vec![DVec3::ZERO; 2]).expect("valid");
        let q = DQuat::from_rotation_z(1.0);
        let pred = Motion::new(
            1,
            0.1,
            vec![DQuat::IDENTITY, q],
            vec![DVec3::ZERO, DVec3::new(3.0, 4.0, 0.0)],
        )
        .expect("valid");
        let stats = PosStats {
            mean: vec![5.0; 3],
            std: vec![1.0, 2.0, 0.0],
        };
        let mut acc = MetricsAccumulator::new();
        acc.add(&s, &gt, &pred, &[0, 1], &stats).expect("adds");
        let m = acc.finish();
        // Frame 1: |(1,0,0,0) - (cos .5, 0, 0, sin .5)|; frame 0: 0.
        let dq = ((1.0 - 0.5f64.cos()).powi(2) + 0.5f64.sin().powi(2)).sqrt();
        assert!((m.l2q - dq / 2.0).abs() < 1e-12);
        // Frame 1: sqrt((3/1)^2 + (4/2)^2) = sqrt(13); std 0 counts as 1.
        assert!((m.l2p - 13f64.sqrt() / 2.0).abs() < 1e-12);
        // Frame 1: |(3, 4, 0)| = 5 in the skeleton's units, unnormalised.
        assert!((m.mpjpe - 5.0 / 2.0).abs() < 1e-12);
    }

    #[test]
    fn npss_uses_real_part_of_dft() {
        // x = [1, 0, 0, 0]: DFT is all ones, real part squared = 1 each → flat spectrum.
        let (cdf, total) = cumulative_spectrum(&[1.0, 0.0, 0.0, 0.0]);
        assert!((total - 4.0).abs() < 1e-12);
        assert!(
            cdf.iter()
                .zip([0.25, 0.5, 0.75, 1.0])
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
        // x = [0, 1, 0, 0]: DFT_k = exp(-iπk/2) → real parts 1, 0, -1, 0 → power 1, 0, 1, 0.
        // (|X|² would be flat; the real-part convention is not.)
        let (cdf, total) = cumulative_spectrum(&[0.0, 1.0, 0.0, 0.0]);
        assert!((total - 2.0).abs() < 1e-12);
        assert!(
            cdf.iter()
                .zip([0.5, 0.5, 1.0, 1.0])
                .all(|(a, b)| (a - b).abs() < 1e-12),
            "{cdf:?}"
        );
    }

    #[test]
    fn npss_by_hand_and_zero_for_identical() {
        // Truth signal in the w component only varies; prediction constant.
        let s = one_joint();
        let gt_q: Vec<DQuat> = [0.0, 0.6, 1.2, 0.6]
            .iter()
            .map(|a| DQuat::from_rotation_x(*a))
            .collect();
        let gt = Motion::new(1, 0.1, gt_q.clone(), vec![DVec3::ZERO; 4]).expect("valid");
        let stats = PosStats {
            mean: vec![0.0; 3],
            std: vec![1.0; 3],
        };
        let mut same = MetricsAccumulator::new();
        same.add(&s, &gt, &gt, &[0, 1, 2, 3], &stats).expect("adds");
        assert_eq!(same.finish().npss, 0.0);
        let pred = Motion::new(
            1,
            0.1,
            vec![DQuat::from_rotation_x(0.3); 4],
            vec![DVec3::ZERO; 4],
        )
        .expect("valid");
        let mut acc = MetricsAccumulator::new();
        acc.add(&s, &gt, &pred, &[0, 1, 2, 3], &stats)
            .expect("adds");
        // By hand: dimensions w and x of the truth; prediction is constant (all power at k=0).
        let mut num = 0.0;
        let mut den = 0.0;
        for comp in [|q: &DQuat| q.w, |q: &DQuat| q.x] {
            let x: Vec<f64> = gt_q.iter().map(comp).collect();
            let (c, w) = cumulative_spectrum(&x);
            if w == 0.0 {
                continue;
            }
            let emd: f64 = c.iter().map(|v| (v - 1.0).abs()).sum();
            num += emd * w;
            den += w;
        }
        assert!((acc.finish().npss - num / den).abs() < 1e-12);
        assert!(acc.finish().npss > 0.0);
    }
}
