//! Retargeting motion between two humanoid skeletons by what the bones do in the world.
//!
//! Local axes and rest poses differ between rigs (T-pose, A-pose, arms down, LaFAN1's
//! every-bone-along-+X zero pose, Z-up rigs turned by a root rotation), so mib never compares
//! them. Instead each skeleton gets a [`Calibration`], measured from motion:
//!
//! - For every role, an **anatomical frame** built from world joint positions alone (see
//!   [`anatomical_frame`]): its x axis along the bone (hips and spine: up the back; arms and legs:
//!   down the limb; feet: heel to toe), its z axis towards the body's left for the trunk and the
//!   collars, along the elbow's or knee's hinge axis for the limbs (where the limb is bent), and
//!   from the shin for the feet.
//! - The calibration stores, per role, the rotation `K` from the joint's own frame to that
//!   anatomical frame, averaged over frames (weighted by how well the frame is defined there):
//!   `W(t) ≈ G(t)·K` with `G(t)` the joint's global rotation.
//!
//! A joint of one skeleton then drives the same role of the other through
//! `G_target(t) = G_source(t) · K_source · K_target⁻¹`: the same world directions and twist,
//! whatever either rig's axes. Because `K` is measured from world positions, describing the same
//! motion with other joint axes (rotating a joint's rest frame and compensating its channels)
//! changes `K` by exactly that rotation and leaves the retargeted motion unchanged.
//!
//! Sizes are matched by leg length (hip to ankle along the bones), floors by the ankles' low
//! point over the clip, and a world that is not Y-up (its spine along another axis) is turned
//! Y-up first.

use std::collections::BTreeMap;

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::fk::{GlobalPoses, forward_kinematics_frame};
use crate::humanoid::{HumanoidMap, ROLES, Role};
use crate::skeleton::Skeleton;

/// What retargeting needs to know about one skeleton, measured from its motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Per role ([`Role::ALL`] order): the anatomical frame in the joint's frame (`None` for a
    /// role without a joint or never defined in the motion).
    pub frames: [Option<DQuat>; ROLES],
    /// Per role: the mean local rotation of the role's joint over the measured frames, used for
    /// a role another skeleton lacks.
    pub mean_locals: [Option<DQuat>; ROLES],
    /// Height of the floor: the 5th percentile over frames of the lower ankle's height.
    pub floor: f64,
    /// Leg length: hip to ankle along the bones, mean of both legs.
    pub leg_length: f64,
    /// Rotation that turns the clip's world Y-up (identity for Y-up clips).
    pub world_up: DQuat,
}

/// An anatomical frame from world positions: rotation (columns x, y, z) and weight in `0..=1`.
fn frame(x: DVec3, z_hint: DVec3) -> Option<(DQuat, f64)> {
    let x = x.try_normalize()?;
    let zl = z_hint.length();
    if zl == 0.0 {
        return None;
    }
    let z_perp = z_hint - x * x.dot(z_hint);
    let w = z_perp.length() / zl;
    let z = z_perp.try_normalize()?;
    let y = z.cross(x);
    Some((DQuat::from_mat3(&DMat3::from_cols(x, y, z)).normalize(), w))
}

/// The anatomical frame of `role` at one frame from world positions (`pos`, one per joint of
/// the mapped skeleton), with a weight saying how well it is defined (0: not at all). `None` if
/// a joint it needs has no role.
pub fn anatomical_frame(map: &HumanoidMap, pos: &[DVec3], role: Role) -> Option<(DQuat, f64)> {
    use Role::*;
    let p = |r: Role| map.joint(r).map(|j| pos[j]);
    let lateral_legs = || Some(p(LeftUpperLeg)? - p(RightUpperLeg)?);
    let lateral_arms = || Some(p(LeftUpperArm)? - p(RightUpperArm)?);
    let top = || p(Neck).or(p(Head));
    let limb = |r: Role| -> Option<[DVec3; 3]> {
        // upper joint, middle joint, end joint of the limb `r` belongs to
        let (a, b, c) = match r {
            LeftUpperArm | LeftForearm | LeftHand => (LeftUpperArm, LeftForearm, LeftHand),
            RightUpperArm | RightForearm | RightHand => (RightUpperArm, RightForearm, RightHand),
            LeftUpperLeg | LeftLowerLeg => (LeftUpperLeg, LeftLowerLeg, LeftFoot),
            _ => (RightUpperLeg, RightLowerLeg, RightFoot),
        };
        Some([p(a)?, p(b)?, p(c)?])
    };
    match role {
        Hips => frame(p(Chest)? - p(Hips)?, lateral_legs()?),
        Spine => frame(p(Chest)? - p(Spine)?, lateral_legs()? + lateral_arms()?),
        Chest => frame(top()? - p(Chest)?, lateral_arms()?),
        Neck => frame(p(Head)? - p(Neck)?, lateral_arms()?),
        Head => frame(
            p(Head)? - top().filter(|_| map.joint(Neck).is_some()).or(p(Chest))?,
            lateral_arms()?,
        ),
        LeftCollar | RightCollar => {
            let arm = if role == LeftCollar {
                LeftUpperArm
            } else {
                RightUpperArm
            };
            frame(p(arm)? - p(role)?, top()? - p(Chest)?)
        }
        LeftUpperArm | RightUpperArm | LeftUpperLeg | RightUpperLeg => {
            let [a, b, c] = limb(role)?;
            frame(b - a, (b - a).cross(c - b))
        }
        LeftForearm | RightForearm | LeftLowerLeg | RightLowerLeg => {
            let [a, b, c] = limb(role)?;
            frame(c - b, (b - a).cross(c - b))
        }
        LeftHand | RightHand => {
            let [a, b, c] = limb(role)?;
            frame(c - b, (b - a).cross(c - b))
        }
        LeftFoot | RightFoot | LeftToe | RightToe => {
            let (foot, toe, lower) = if matches!(role, LeftFoot | LeftToe) {
                (LeftFoot, LeftToe, LeftLowerLeg)
            } else {
                (RightFoot, RightToe, RightLowerLeg)
            };
            frame(p(toe)? - p(foot)?, p(lower)? - p(foot)?)
        }
    }
}

/// Quaternion mean with signs aligned to the first sample (exactly covariant: averaging
/// `C·qᵢ` gives `C·mean`).
#[derive(Debug, Default, Clone, Copy)]
struct QuatMean {
    sum: [f64; 4],
    first: Option<DQuat>,
    weight: f64,
}

impl QuatMean {
    fn add(&mut self, q: DQuat, w: f64) {
        if w <= 0.0 || !q.is_finite() {
            return;
        }
        let r = *self.first.get_or_insert(q);
        let q = if r.dot(q) < 0.0 { -q } else { q };
        for (s, v) in self.sum.iter_mut().zip([q.x, q.y, q.z, q.w]) {
            *s += w * v;
        }
        self.weight += w;
    }

    fn mean(&self) -> Option<DQuat> {
        let [x, y, z, w] = self.sum;
        let q = DQuat::from_xyzw(x, y, z, w);
        (self.weight > 0.0 && q.length() > 1e-9).then(|| q.normalize())
    }
}

/// Length of the path along the bones from ancestor `a` down to `j`.
fn path_length(skeleton: &Skeleton, a: usize, mut j: usize) -> f64 {
    let mut len = 0.0;
    while j != a {
        len += skeleton.offsets()[j].length();
        match skeleton.parents()[j] {
            Some(p) => j = p,
            None => return len,
        }
    }
    len
}

/// Leg length of a mapped skeleton: upper leg to foot along the bones, mean of both sides.
pub fn leg_length(skeleton: &Skeleton, map: &HumanoidMap) -> Option<f64> {
    let side = |u: Role, f: Role| Some(path_length(skeleton, map.joint(u)?, map.joint(f)?));
    let l = side(Role::LeftUpperLeg, Role::LeftFoot)?;
    let r = side(Role::RightUpperLeg, Role::RightFoot)?;
    let m = 0.5 * (l + r);
    (m > 0.0 && m.is_finite()).then_some(m)
}

/// Body height of a mapped skeleton: leg length plus the bones from the hips to the head.
pub fn body_height(skeleton: &Skeleton, map: &HumanoidMap) -> Option<f64> {
    let legs = leg_length(skeleton, map)?;
    let trunk = path_length(skeleton, map.joint(Role::Hips)?, map.joint(Role::Head)?);
    Some(legs + trunk)
}

/// The legs' proportions of a mapped skeleton: upper leg, lower leg and foot (ankle to toe, 0
/// without a toe) of each side, then the trunk (hips to head), each along the bones and divided
/// by the body height ([`body_height`]). The same for a rig renamed, re-rested or in other units.
pub fn leg_proportions(skeleton: &Skeleton, map: &HumanoidMap) -> Option<[f64; 7]> {
    let height = body_height(skeleton, map)?;
    let seg = |a: Role, b: Role| -> Option<f64> {
        Some(path_length(skeleton, map.joint(a)?, map.joint(b)?) / height)
    };
    let toe = |f: Role, t: Role| seg(f, t).or(map.joint(f).map(|_| 0.0));
    Some([
        seg(Role::LeftUpperLeg, Role::LeftLowerLeg)?,
        seg(Role::LeftLowerLeg, Role::LeftFoot)?,
        toe(Role::LeftFoot, Role::LeftToe)?,
        seg(Role::RightUpperLeg, Role::RightLowerLeg)?,
        seg(Role::RightLowerLeg, Role::RightFoot)?,
        toe(Role::RightFoot, Role::RightToe)?,
        seg(Role::Hips, Role::Head)?,
    ])
}

/// The `q`-quantile (0..=1) of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len().saturating_sub(1)) as f64 * q).round() as usize;
    v.get(i).copied().unwrap_or(0.0)
}

impl Calibration {
    /// Measures a calibration from the global poses of `frames` (frames of `poses`, all of a
    /// motion on `skeleton` mapped by `map`, whose local rotations are `locals`). Fails if no
    /// frame is given or the legs have no length.
    pub fn measure(
        skeleton: &Skeleton,
        map: &HumanoidMap,
        poses: &GlobalPoses,
        locals: &[DQuat],
        frames: &[usize],
    ) -> Result<Calibration> {
        let mut b = CalibrationBuilder::new(skeleton, map)?;
        b.add(poses, locals, frames)?;
        b.finish()
    }
}

/// Measures one [`Calibration`] over several motions of the same skeleton (a training set).
/// Each motion's world is turned Y-up on its own (see [`Calibration::world_up`]; the result
/// keeps the last motion's turn).
#[derive(Debug, Clone)]
pub struct CalibrationBuilder<'a> {
    skeleton: &'a Skeleton,
    map: &'a HumanoidMap,
    leg: f64,
    world_up: DQuat,
    means: [QuatMean; ROLES],
    local_means: [QuatMean; ROLES],
    lows: Vec<f64>,
    frames: usize,
}

/// The rotation that turns a clip's world Y-up: the mean hips → chest direction of `frames` to
/// the nearest of ±X, ±Y, ±Z, then that axis to +Y (identity for a Y-up clip; the turn of
/// [`Calibration::world_up`]).
pub fn world_up(map: &HumanoidMap, poses: &GlobalPoses, frames: &[usize]) -> DQuat {
    let mut up = DVec3::ZERO;
    if let (Some(h), Some(c)) = (map.joint(Role::Hips), map.joint(Role::Chest)) {
        for &f in frames {
            let p = poses.frame_positions(f);
            up += (p[c] - p[h]).normalize_or_zero();
        }
    }
    let axes = [
        DVec3::Y,
        DVec3::X,
        DVec3::NEG_X,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
    ];
    let axis = axes
        .into_iter()
        .max_by(|a, b| a.dot(up).total_cmp(&b.dot(up)))
        .unwrap_or(DVec3::Y);
    if axis == DVec3::NEG_Y {
        DQuat::from_rotation_z(std::f64::consts::PI)
    } else {
        DQuat::from_rotation_arc(axis, DVec3::Y)
    }
}

impl<'a> CalibrationBuilder<'a> {
    /// For motions on `skeleton` mapped by `map`.
    pub fn new(skeleton: &'a Skeleton, map: &'a HumanoidMap) -> Result<Self> {
        let leg = leg_length(skeleton, map).ok_or_else(|| {
            Error::Humanoid(
                "the legs have no length (hip to ankle); cannot scale the motion".into(),
            )
        })?;
        Ok(CalibrationBuilder {
            skeleton,
            map,
            leg,
            world_up: DQuat::IDENTITY,
            means: [QuatMean::default(); ROLES],
            local_means: [QuatMean::default(); ROLES],
            lows: Vec::new(),
            frames: 0,
        })
    }

    /// Adds `frames` of one motion (its global poses and local rotations).
    pub fn add(&mut self, poses: &GlobalPoses, locals: &[DQuat], frames: &[usize]) -> Result<()> {
        let n = self.skeleton.len();
        if poses.joints() != n
            || locals.len() != poses.rotations().len()
            || frames.iter().any(|&f| f >= poses.frames())
        {
            return Err(Error::Mismatch(
                "calibration: poses do not fit the skeleton".into(),
            ));
        }
        let map = self.map;
        let world_up = world_up(map, poses, frames);
        self.world_up = world_up;
        // Ankles only: every humanoid has them, toes not (a floor from toes on one rig and
        // ankles on another would put one of them into the ground).
        let feet: Vec<usize> = [Role::LeftFoot, Role::RightFoot]
            .into_iter()
            .filter_map(|r| map.joint(r))
            .collect();
        let mut pos = vec![DVec3::ZERO; n];
        for &f in frames {
            for (d, s) in pos.iter_mut().zip(poses.frame_positions(f)) {
                *d = world_up * *s;
            }
            let rot = poses.frame_rotations(f);
            for r in Role::ALL {
                let Some(j) = map.joint(r) else { continue };
                self.local_means[r.index()].add(locals[f * n + j], 1.0);
                if let Some((w, weight)) = anatomical_frame(map, &pos, r) {
                    self.means[r.index()].add((world_up * rot[j]).inverse() * w, weight);
                }
            }
            let low = feet.iter().map(|&j| pos[j].y).fold(f64::INFINITY, f64::min);
            if low.is_finite() {
                self.lows.push(low);
            }
        }
        self.frames += frames.len();
        Ok(())
    }

    /// The calibration over everything added.
    pub fn finish(&self) -> Result<Calibration> {
        if self.frames == 0 {
            return Err(Error::InvalidArgument(
                "calibration needs at least one frame of motion".into(),
            ));
        }
        let mut lows = self.lows.clone();
        Ok(Calibration {
            frames: std::array::from_fn(|i| self.means[i].mean()),
            mean_locals: std::array::from_fn(|i| self.local_means[i].mean()),
            floor: quantile(&mut lows, 0.05),
            leg_length: self.leg,
            world_up: self.world_up,
        })
    }
}

/// A calibration as stored in a model bundle: per role name the anatomical frame and mean local
/// rotation as `[x, y, z, w]`, plus floor and leg length (the bundle's units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationJson {
    /// Role name → `{"frame": [x, y, z, w], "mean_local": [x, y, z, w]}`.
    pub roles: BTreeMap<String, RoleCalibrationJson>,
    /// Floor height.
    pub floor: f64,
    /// Leg length.
    pub leg_length: f64,
    /// Frame time of the measured motion (the model's rate), seconds.
    pub frame_time: f64,
}

/// One role of [`CalibrationJson`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoleCalibrationJson {
    /// Anatomical frame in the joint's frame, `[x, y, z, w]`.
    pub frame: Option<[f64; 4]>,
    /// Mean local rotation, `[x, y, z, w]`.
    pub mean_local: Option<[f64; 4]>,
}

fn quat_of(v: [f64; 4], what: &str) -> Result<DQuat> {
    let q = DQuat::from_xyzw(v[0], v[1], v[2], v[3]);
    if !q.is_finite() || (q.length() - 1.0).abs() > 1e-3 {
        return Err(Error::InvalidArgument(format!(
            "{what}: not a unit quaternion"
        )));
    }
    Ok(q.normalize())
}

impl CalibrationJson {
    /// The stored form of `c`, measured on motion with frame time `frame_time`.
    pub fn new(c: &Calibration, frame_time: f64) -> Self {
        let arr = |q: DQuat| [q.x, q.y, q.z, q.w];
        CalibrationJson {
            roles: Role::ALL
                .into_iter()
                .map(|r| {
                    (
                        r.name().to_string(),
                        RoleCalibrationJson {
                            frame: c.frames[r.index()].map(arr),
                            mean_local: c.mean_locals[r.index()].map(arr),
                        },
                    )
                })
                .collect(),
            floor: c.floor,
            leg_length: c.leg_length,
            frame_time,
        }
    }
}

impl TryFrom<&CalibrationJson> for Calibration {
    type Error = Error;

    fn try_from(j: &CalibrationJson) -> Result<Self> {
        let mut frames = [None; ROLES];
        let mut mean_locals = [None; ROLES];
        for (name, rc) in &j.roles {
            let r = Role::from_name(name).ok_or_else(|| {
                Error::InvalidArgument(format!("calibration: unknown role {name:?}"))
            })?;
            frames[r.index()] = rc.frame.map(|v| quat_of(v, name)).transpose()?;
            mean_locals[r.index()] = rc.mean_local.map(|v| quat_of(v, name)).transpose()?;
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(j.leg_length) && positive(j.frame_time) && j.floor.is_finite()) {
            return Err(Error::InvalidArgument(
                "calibration: leg_length and frame_time must be positive, floor finite".into(),
            ));
        }
        Ok(Calibration {
            frames,
            mean_locals,
            floor: j.floor,
            leg_length: j.leg_length,
            world_up: DQuat::IDENTITY,
        })
    }
}

/// One skeleton and its humanoid map and calibration.
#[derive(Debug, Clone)]
pub struct Body<'a> {
    /// The skeleton.
    pub skeleton: &'a Skeleton,
    /// Its humanoid map.
    pub map: &'a HumanoidMap,
    /// Its calibration.
    pub calibration: &'a Calibration,
}

/// A pose of the target skeleton driven by a pose of the source: local rotations of every
/// target joint, and the world position of the target's hips.
#[derive(Debug, Clone, PartialEq)]
pub struct RetargetedPose {
    /// Local rotation per target joint.
    pub rotations: Vec<DQuat>,
    /// World position of the target's hips joint.
    pub hips: DVec3,
}

/// Global rotations (`[x, y, z, w]` order irrelevant) of the roles of a posed body.
fn role_globals(map: &HumanoidMap, rot: &[DQuat]) -> [Option<DQuat>; ROLES] {
    std::array::from_fn(|i| map.joint(Role::ALL[i]).map(|j| rot[j]))
}

/// World-space rotation taking one body's role frames to another's, per role:
/// `G_to = G_from · K_from · K_to⁻¹`.
fn offsets(from: &Calibration, to: &Calibration) -> [Option<DQuat>; ROLES] {
    std::array::from_fn(|i| Some(from.frames[i]? * to.frames[i]?.inverse()))
}

/// Drives `to` from one frame of `from`: `rot`/`pos` are the source's global rotations and
/// positions at that frame; `base` holds the target's local rotations for joints the source does
/// not drive (joints without a role, roles the source lacks). Central joints without a role
/// between two driven ones (extra spine or neck joints) share the bend between them evenly.
pub fn retarget_pose(
    from: &Body<'_>,
    to: &Body<'_>,
    rot: &[DQuat],
    pos: &[DVec3],
    base: &[DQuat],
) -> Result<RetargetedPose> {
    let n = to.skeleton.len();
    if rot.len() != from.skeleton.len() || pos.len() != rot.len() || base.len() != n {
        return Err(Error::Mismatch(
            "retarget: the pose does not fit the skeletons".into(),
        ));
    }
    let up_from = from.calibration.world_up;
    let up_to = to.calibration.world_up.inverse();
    let off = offsets(from.calibration, to.calibration);
    let src = role_globals(from.map, rot);
    let mut role_of = vec![None; n];
    for r in Role::ALL {
        if let Some(j) = to.map.joint(r) {
            role_of[j] = Some(r);
        }
    }
    let parents = to.skeleton.parents();
    let mut global = vec![DQuat::IDENTITY; n];
    let mut local = base.to_vec();
    for j in 0..n {
        let parent = parents[j].map(|p| global[p]).unwrap_or(DQuat::IDENTITY);
        let driven =
            role_of[j].and_then(|r| Some(up_to * up_from * src[r.index()]? * off[r.index()]?));
        if let Some(g) = driven {
            // Spread along unmapped central joints between this one and the driven role above.
            let chain = central_chain(to, &role_of, j);
            if !chain.is_empty() {
                let top = parents[chain[0]]
                    .map(|p| global[p])
                    .unwrap_or(DQuat::IDENTITY);
                let mut g_base = top;
                let mut bases = Vec::with_capacity(chain.len());
                for &c in &chain {
                    g_base *= base[c];
                    bases.push(g_base);
                }
                let g_end = g_base * base[j];
                let mut d = (g * g_end.inverse()).normalize();
                if d.w < 0.0 {
                    d = -d;
                }
                let k = chain.len() + 1;
                let mut prev = top;
                for (m, (&c, gb)) in chain.iter().zip(&bases).enumerate() {
                    let part = DQuat::IDENTITY.slerp(d, (m + 1) as f64 / k as f64);
                    let gc = (part * *gb).normalize();
                    local[c] = (prev.inverse() * gc).normalize();
                    global[c] = gc;
                    prev = gc;
                }
                local[j] = (prev.inverse() * g).normalize();
                global[j] = g.normalize();
                continue;
            }
            local[j] = (parent.inverse() * g).normalize();
        }
        global[j] = (parent * local[j]).normalize();
    }
    let hips_from = from
        .map
        .joint(Role::Hips)
        .map(|h| up_from * pos[h])
        .ok_or_else(|| Error::Humanoid("the source has no hips".into()))?;
    let s = to.calibration.leg_length / from.calibration.leg_length;
    let hips =
        (hips_from - DVec3::Y * from.calibration.floor) * s + DVec3::Y * to.calibration.floor;
    Ok(RetargetedPose {
        rotations: local,
        hips: up_to * hips,
    })
}

/// The unmapped joints directly above central joint `j` up to the next mapped joint, top
/// first; empty unless `j` plays a central role and its parent has no role.
fn central_chain(to: &Body<'_>, role_of: &[Option<Role>], j: usize) -> Vec<usize> {
    let central = |r: Role| matches!(r, Role::Spine | Role::Chest | Role::Neck | Role::Head);
    if !role_of[j].is_some_and(central) {
        return Vec::new();
    }
    let mut chain = Vec::new();
    let mut k = to.skeleton.parents()[j];
    while let Some(p) = k {
        if role_of[p].is_some() {
            chain.reverse();
            return chain;
        }
        chain.push(p);
        k = to.skeleton.parents()[p];
    }
    Vec::new()
}

/// Moves the hips of one frame to world position `hips` by changing the local translation of
/// the nearest joint at or above the hips that has position channels. Returns `false` (and
/// changes nothing) if no such joint exists.
pub fn place_hips(
    skeleton: &Skeleton,
    map: &HumanoidMap,
    rot: &[DQuat],
    trans: &mut [DVec3],
    hips: DVec3,
) -> bool {
    let Some(h) = map.joint(Role::Hips) else {
        return false;
    };
    let has_pos = |j: usize| skeleton.channels()[j].iter().any(|c| !c.is_rotation());
    let mut carrier = Some(h);
    while let Some(c) = carrier {
        if has_pos(c) {
            break;
        }
        carrier = skeleton.parents()[c];
    }
    let Some(c) = carrier else { return false };
    let (g_rot, g_pos) = pose_globals(skeleton, rot, trans);
    let delta = hips - g_pos[h];
    let parent_rot = skeleton.parents()[c]
        .map(|p| g_rot[p])
        .unwrap_or(DQuat::IDENTITY);
    trans[c] += parent_rot.inverse() * delta;
    true
}

/// Global poses of one frame of a skeleton from local rotations and translations.
pub fn pose_globals(
    skeleton: &Skeleton,
    rot: &[DQuat],
    trans: &[DVec3],
) -> (Vec<DQuat>, Vec<DVec3>) {
    let n = skeleton.len();
    let mut g_rot = vec![DQuat::IDENTITY; n];
    let mut g_pos = vec![DVec3::ZERO; n];
    forward_kinematics_frame(skeleton.parents(), rot, trans, &mut g_rot, &mut g_pos);
    (g_rot, g_pos)
}
