//! Physical plausibility of generated frames: foot skating, floor penetration and the velocity
//! jump at gap boundaries — the artefacts L2Q, L2P and NPSS do not see.
//!
//! Every measure is taken on the generated frames only, on global joint positions, with heights
//! along the clip's up direction and lengths in centimetres ([`Ground`]). The foot joints are the
//! humanoid's foot and toe joints ([`foot_joints`]); the floor is the lowest height any of them
//! reaches in the captured motion, over all of its frames.
//!
//! - *foot skate* (cm/s): mean horizontal speed of a foot joint over the (joint, frame) pairs
//!   where it is in contact in the method's own output — less than 3 cm above the floor. The
//!   speed at frame `t` is the displacement from frame `t − 1`, over the frame time.
//! - *skating frames*: share of generated frames where some foot joint is less than 5 cm above
//!   the floor and moves horizontally faster than 50 cm/s (the CondMDI/GMD definition).
//! - *floor penetration* (cm): mean over frames of `max(0, floor − lowest foot joint)`, and the
//!   share of frames where that exceeds 1 cm.
//! - *boundary pop*: at each gap boundary, the change of joint velocity (mean over the mapped
//!   joints of `|x(t+1) − 2·x(t) + x(t−1)|`) between the last known and the first generated frame
//!   (`t` = last known) and between the last generated and the first known frame (`t` = last
//!   generated), divided by the same quantity in the captured motion at the same boundaries.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::fk::{GlobalPoses, forward_kinematics};
use crate::humanoid::{HumanoidMap, Role};
use crate::known::KnownFrames;
use crate::motion::Motion;
use crate::skeleton::Skeleton;

/// Height within which a foot joint counts as in contact, for the foot-skate measure (cm).
pub const CONTACT_HEIGHT_CM: f64 = 3.0;
/// Height below which a fast foot joint counts as skating (cm).
pub const SKATE_HEIGHT_CM: f64 = 5.0;
/// Horizontal speed above which a low foot joint counts as skating (cm/s).
pub const SKATE_SPEED_CM_S: f64 = 50.0;
/// Depth below the floor from which a frame counts as penetrating (cm).
pub const PENETRATION_CM: f64 = 1.0;

/// Which way is up and how long a centimetre is, in a clip's world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// Unit vector pointing up, in the clip's world.
    pub up: DVec3,
    /// File units per centimetre.
    pub units_per_cm: f64,
}

impl Default for Ground {
    /// Y up, lengths in centimetres (the Bandai-Namco clips).
    fn default() -> Self {
        Ground {
            up: DVec3::Y,
            units_per_cm: 1.0,
        }
    }
}

impl Ground {
    /// A ground with `up` (normalised) and `units_per_cm`; an error if `up` is zero or not
    /// finite or `units_per_cm` is not positive.
    pub fn new(up: DVec3, units_per_cm: f64) -> Result<Self> {
        let up = up
            .try_normalize()
            .ok_or_else(|| Error::InvalidArgument(format!("up direction {up} has no length")))?;
        if !(units_per_cm.is_finite() && units_per_cm > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "{units_per_cm} units per centimetre is not positive"
            )));
        }
        Ok(Ground { up, units_per_cm })
    }

    /// Height of a point along the up direction, in file units.
    pub fn height(&self, p: DVec3) -> f64 {
        p.dot(self.up)
    }

    /// The horizontal part of a vector (its component across the up direction).
    pub fn horizontal(&self, v: DVec3) -> DVec3 {
        v - self.up * v.dot(self.up)
    }
}

/// The humanoid's foot and toe joints (left foot, left toe, right foot, right toe; those the
/// skeleton has).
pub fn foot_joints(map: &HumanoidMap) -> Vec<usize> {
    [
        Role::LeftFoot,
        Role::LeftToe,
        Role::RightFoot,
        Role::RightToe,
    ]
    .into_iter()
    .filter_map(|r| map.joint(r))
    .collect()
}

/// The lowest height any of `feet` reaches over `frames` of `poses` (file units); `None` if
/// there is no such joint or frame.
pub fn floor_height(
    poses: &GlobalPoses,
    feet: &[usize],
    ground: &Ground,
    frames: impl IntoIterator<Item = usize>,
) -> Option<f64> {
    let mut floor: Option<f64> = None;
    for f in frames {
        let p = poses.frame_positions(f);
        for &j in feet {
            let h = ground.height(p[j]);
            floor = Some(floor.map_or(h, |m| m.min(h)));
        }
    }
    floor
}

/// The physical measures of one method, pooled over the motions added (see the module
/// documentation).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Physics {
    /// Mean horizontal speed of foot joints in contact, cm/s.
    pub foot_skate: f64,
    /// Share of generated frames with a low foot joint moving faster than 50 cm/s.
    pub skating_frames: f64,
    /// Mean depth of the lowest foot joint below the floor, cm.
    pub penetration: f64,
    /// Share of generated frames more than 1 cm below the floor.
    pub penetrating_frames: f64,
    /// Velocity change at the gap boundaries, as a multiple of the captured motion's.
    pub boundary_pop: f64,
    /// Velocity change at the gap boundaries, cm per frame per frame (mean over joints).
    pub boundary_pop_cm: f64,
}

/// Accumulates [`Physics`] over (capture, prediction) pairs.
#[derive(Debug, Clone, Default)]
pub struct PhysicsAccumulator {
    skate_sum: f64,
    skate_n: f64,
    frames: f64,
    skating: f64,
    depth: f64,
    deep: f64,
    pop: f64,
    pop_truth: f64,
    pop_n: f64,
}

impl PhysicsAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one prediction `pred` of the captured motion `truth` (both on `skeleton`, mapped by
    /// `map`) whose generated frames are those not known in `known`. Pass the capture itself as
    /// `pred` for the reference row.
    pub fn add(
        &mut self,
        skeleton: &Skeleton,
        map: &HumanoidMap,
        ground: &Ground,
        truth: &Motion,
        pred: &Motion,
        known: &KnownFrames,
    ) -> Result<()> {
        let t = forward_kinematics(skeleton, truth)?;
        let p = forward_kinematics(skeleton, pred)?;
        self.add_poses(map, ground, &t, &p, known, pred.frame_time())
    }

    /// [`PhysicsAccumulator::add`] on global poses already computed.
    pub fn add_poses(
        &mut self,
        map: &HumanoidMap,
        ground: &Ground,
        truth: &GlobalPoses,
        pred: &GlobalPoses,
        known: &KnownFrames,
        frame_time: f64,
    ) -> Result<()> {
        let n = truth.frames();
        if pred.frames() != n || known.len() != n || pred.joints() != truth.joints() {
            return Err(Error::Mismatch(format!(
                "physics: capture of {n} frames, prediction of {}, mask of {}",
                pred.frames(),
                known.len()
            )));
        }
        let feet = foot_joints(map);
        let Some(floor) = floor_height(truth, &feet, ground, 0..n) else {
            return Err(Error::Humanoid(
                "physics: the skeleton has no foot or toe joint".into(),
            ));
        };
        let cm = ground.units_per_cm;
        for f in known.generated() {
            let pos = pred.frame_positions(f);
            let prev = (f > 0).then(|| pred.frame_positions(f - 1));
            let mut lowest = f64::INFINITY;
            let mut skating = false;
            for &j in &feet {
                let h = (ground.height(pos[j]) - floor) / cm;
                lowest = lowest.min(h);
                let Some(prev) = prev else { continue };
                let speed = ground.horizontal(pos[j] - prev[j]).length() / cm / frame_time;
                if h < CONTACT_HEIGHT_CM {
                    self.skate_sum += speed;
                    self.skate_n += 1.0;
                }
                skating |= h < SKATE_HEIGHT_CM && speed > SKATE_SPEED_CM_S;
            }
            let depth = (-lowest).max(0.0);
            self.frames += 1.0;
            self.depth += depth;
            self.deep += f64::from(u8::from(depth > PENETRATION_CM));
            self.skating += f64::from(u8::from(skating));
        }
        let joints: Vec<usize> = Role::ALL.iter().filter_map(|r| map.joint(*r)).collect();
        for gap in known.gaps() {
            // Centre frames of the two second differences: the last known frame before the gap
            // and the last generated frame.
            let centres = [gap.start.checked_sub(1), gap.end.checked_sub(1)];
            for c in centres.into_iter().flatten() {
                if c == 0 || c + 1 >= n {
                    continue;
                }
                let jump = |g: &GlobalPoses| {
                    let (a, b, d) = (
                        g.frame_positions(c - 1),
                        g.frame_positions(c),
                        g.frame_positions(c + 1),
                    );
                    joints
                        .iter()
                        .map(|&j| (d[j] - 2.0 * b[j] + a[j]).length())
                        .sum::<f64>()
                        / joints.len().max(1) as f64
                        / cm
                };
                self.pop += jump(pred);
                self.pop_truth += jump(truth);
                self.pop_n += 1.0;
            }
        }
        Ok(())
    }

    /// The pooled measures.
    pub fn finish(&self) -> Physics {
        let div = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        Physics {
            foot_skate: div(self.skate_sum, self.skate_n),
            skating_frames: div(self.skating, self.frames),
            penetration: div(self.depth, self.frames),
            penetrating_frames: div(self.deep, self.frames),
            boundary_pop: div(self.pop, self.pop_truth),
            boundary_pop_cm: div(self.pop, self.pop_n),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::skeleton::Channel;
    use glam::DQuat;

    /// Hips with two legs of hip, knee, foot, toe (Y up, centimetres).
    pub(crate) fn legs() -> Skeleton {
        let six = Channel::POSITION_ZXY.to_vec();
        let three = Channel::POSITION_ZXY[3..].to_vec();
        let mut names = vec!["Hips".to_string()];
        let mut parents = vec![None];
        let mut offsets = vec![DVec3::new(0.0, 90.0, 0.0)];
        let mut channels = vec![six];
        for (side, x) in [("Left", 10.0), ("Right", -10.0)] {
            let base = names.len();
            for (k, (n, o)) in [
                ("UpLeg", DVec3::new(x, 0.0, 0.0)),
                ("Leg", DVec3::new(0.0, -42.0, 0.0)),
                ("Foot", DVec3::new(0.0, -40.0, 0.0)),
                ("ToeBase", DVec3::new(0.0, -6.0, 14.0)),
            ]
            .into_iter()
            .enumerate()
            {
                names.push(format!("{side}{n}"));
                parents.push(Some(if k == 0 { 0 } else { base + k - 1 }));
                offsets.push(o);
                channels.push(three.clone());
            }
        }
        for (n, p, o) in [
            ("Spine", 0, DVec3::new(0.0, 10.0, 0.0)),
            ("Head", 9, DVec3::new(0.0, 50.0, 0.0)),
        ] {
            names.push(n.into());
            parents.push(Some(p));
            offsets.push(o);
            channels.push(three.clone());
        }
        for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
            let base = names.len();
            for (k, (n, o)) in [
                ("Arm", DVec3::new(15.0 * x, 40.0, 0.0)),
                ("ForeArm", DVec3::new(25.0 * x, 0.0, 0.0)),
                ("Hand", DVec3::new(25.0 * x, 0.0, 0.0)),
            ]
            .into_iter()
            .enumerate()
            {
                names.push(format!("{side}{n}"));
                parents.push(Some(if k == 0 { 9 } else { base + k - 1 }));
                offsets.push(o);
                channels.push(three.clone());
            }
        }
        let ends = vec![None; names.len()];
        Skeleton::new(names, parents, offsets, channels, ends).expect("test data")
    }

    /// `frames` frames of the rest pose with the hips at `hips(f)`.
    pub(crate) fn rest(s: &Skeleton, frames: usize, hips: impl Fn(usize) -> DVec3) -> Motion {
        let j = s.len();
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..frames {
            rot.extend(std::iter::repeat_n(DQuat::IDENTITY, j));
            pos.extend_from_slice(s.offsets());
            pos[f * j] = hips(f);
        }
        Motion::new(j, 1.0 / 30.0, rot, pos).expect("test data")
    }

    #[test]
    fn the_capture_is_its_own_reference() {
        let s = legs();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let m = rest(&s, 40, |f| DVec3::new(0.0, 90.0, f as f64 * 0.5));
        let known = KnownFrames::from_gaps(40, &[10..25]).expect("test data");
        let mut acc = PhysicsAccumulator::new();
        acc.add(&s, &map, &Ground::default(), &m, &m, &known)
            .expect("test data");
        let p = acc.finish();
        // Feet glide at 0.5 cm/frame = 15 cm/s, every foot joint is in contact (the toes at the
        // floor, the ankles 6 cm above: only the toes count).
        assert!((p.foot_skate - 15.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.skating_frames, 0.0);
        assert_eq!(p.penetration, 0.0);
        assert_eq!(
            p.boundary_pop, 0.0,
            "no velocity change at all: 0/0 reads 0"
        );
    }

    #[test]
    fn sinking_sliding_and_popping_are_measured() {
        let s = legs();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let g = Ground::default();
        let known = KnownFrames::from_gaps(30, &[10..20]).expect("test data");
        // Capture: constant acceleration of the hips (1 cm/frame²) along Z.
        let truth = rest(&s, 30, |f| DVec3::new(0.0, 90.0, 0.5 * (f * f) as f64));
        // Prediction: the gap 2 cm lower and sliding 60 cm/s along X.
        let mut pred = truth.clone();
        let j = s.len();
        for f in 10..20 {
            let p = &mut pred.translations_mut()[f * j];
            p.y -= 2.0;
            p.x += 2.0 * (f - 9) as f64;
        }
        let mut acc = PhysicsAccumulator::new();
        acc.add(&s, &map, &g, &truth, &pred, &known)
            .expect("test data");
        let p = acc.finish();
        assert!((p.penetration - 2.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.penetrating_frames, 1.0);
        assert_eq!(p.skating_frames, 1.0);
        // In contact (below 3 cm): the toes, whose speed combines 60 cm/s along X with the
        // capture's growing Z speed (30·f cm/s) — at the first generated frame also the 2 cm
        // drop does not count (vertical).
        let want: f64 = (10..20)
            .map(|f| DVec3::new(60.0, 0.0, 30.0 * (2 * f - 1) as f64 / 2.0).length())
            .sum::<f64>()
            / 10.0;
        assert!(
            (p.foot_skate - want).abs() < 1e-6,
            "{} vs {want}",
            p.foot_skate
        );
        assert!(p.boundary_pop > 1.0, "{p:?}");
        // The capture's own pop: every mapped joint moves with the hips, 1 cm/frame².
        assert!((acc.pop_truth / acc.pop_n - 1.0).abs() < 1e-9);
    }
}
