//! The humanoid in a skeleton: which joint plays which [`Role`] (hips, spine, chest, neck, head,
//! and on each side collar, upper arm, forearm, hand, upper leg, lower leg, foot, toe).
//!
//! [`HumanoidMap::detect`] finds the roles from the naming families in use — Mixamo
//! (`mixamorig7:LeftUpLeg`), CMU (`LHipJoint`, `LeftUpLeg`, `LowerBack`), LaFAN1/Ubisoft,
//! Perfume (`LeftHip`, `LeftKnee`, `LeftCollar`, `LeftShoulder` = upper arm), SFU, Bandai
//! (`UpperLeg_L`), Character Creator (`CC_Base_L_Thigh`), Unreal (`thigh_l`, `calf_l`, `ball_l`,
//! `spine_01`), Unity humanoid (`LeftUpperLeg`), Blender/Rigify (`thigh.L`, `DEF-forearm.L`),
//! 3ds Max Biped (`Bip01 L Thigh`) — and from the skeleton's topology and rest geometry where
//! names say nothing:
//!
//! 1. Each name is split into a side (`Left…`, `L_…`, `…_l`, `….L`, `l_…`, CMU's `LHip…`) and a
//!    core word (prefixes such as `mixamorig7:` and `CC_Base_` removed, separators and trailing
//!    digits dropped, lower case); limb roles match core words exactly (`forearm`, `lowerarm`,
//!    `elbow`, …), so end, twist and finger joints never take a role.
//! 2. The central joints come from the structure: the hips are the lowest common ancestor of the
//!    two upper legs and the arms, the chest is where the arms branch off, the neck is the first
//!    joint from the chest towards the head, and the spine is the joint between hips and chest
//!    nearest to 60 % of the way up (the model skeleton's proportion).
//! 3. A limb whose joints are not named is found by topology: the two leg chains leave the hips
//!    downwards, the arm chains leave the chest sideways; along a chain the two longest
//!    consecutive bones are the upper and lower limb, and sides come from the facing direction
//!    (toes point forward).
//!
//! A map can be edited ([`HumanoidMap::apply_overrides`], the `--joint-map` file of the CLI) and
//! is checked for consistency ([`HumanoidMap::validate`]): every required role present and each
//! limb chain in ancestor order.

use std::collections::BTreeMap;
use std::fmt;

use glam::{DQuat, DVec3};

use crate::error::{Error, Result};
use crate::fk::forward_kinematics_frame;
use crate::motion::Motion;
use crate::skeleton::Skeleton;

/// A side of the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The character's left.
    Left,
    /// The character's right.
    Right,
}

/// A joint's job in a humanoid body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[allow(missing_docs)]
pub enum Role {
    Hips,
    Spine,
    Chest,
    Neck,
    Head,
    LeftCollar,
    LeftUpperArm,
    LeftForearm,
    LeftHand,
    RightCollar,
    RightUpperArm,
    RightForearm,
    RightHand,
    LeftUpperLeg,
    LeftLowerLeg,
    LeftFoot,
    LeftToe,
    RightUpperLeg,
    RightLowerLeg,
    RightFoot,
    RightToe,
}

/// Number of roles.
pub const ROLES: usize = 21;

impl Role {
    /// Every role, parents before children.
    pub const ALL: [Role; ROLES] = [
        Role::Hips,
        Role::Spine,
        Role::Chest,
        Role::Neck,
        Role::Head,
        Role::LeftCollar,
        Role::LeftUpperArm,
        Role::LeftForearm,
        Role::LeftHand,
        Role::RightCollar,
        Role::RightUpperArm,
        Role::RightForearm,
        Role::RightHand,
        Role::LeftUpperLeg,
        Role::LeftLowerLeg,
        Role::LeftFoot,
        Role::LeftToe,
        Role::RightUpperLeg,
        Role::RightLowerLeg,
        Role::RightFoot,
        Role::RightToe,
    ];

    /// Index in [`Role::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The name used in joint-map files and printed mappings (`left_upper_leg`).
    pub fn name(self) -> &'static str {
        match self {
            Role::Hips => "hips",
            Role::Spine => "spine",
            Role::Chest => "chest",
            Role::Neck => "neck",
            Role::Head => "head",
            Role::LeftCollar => "left_collar",
            Role::LeftUpperArm => "left_upper_arm",
            Role::LeftForearm => "left_forearm",
            Role::LeftHand => "left_hand",
            Role::RightCollar => "right_collar",
            Role::RightUpperArm => "right_upper_arm",
            Role::RightForearm => "right_forearm",
            Role::RightHand => "right_hand",
            Role::LeftUpperLeg => "left_upper_leg",
            Role::LeftLowerLeg => "left_lower_leg",
            Role::LeftFoot => "left_foot",
            Role::LeftToe => "left_toe",
            Role::RightUpperLeg => "right_upper_leg",
            Role::RightLowerLeg => "right_lower_leg",
            Role::RightFoot => "right_foot",
            Role::RightToe => "right_toe",
        }
    }

    /// The role called `name` ([`Role::name`]), ignoring case and `-`/`_`.
    pub fn from_name(name: &str) -> Option<Role> {
        let key = |s: &str| s.to_ascii_lowercase().replace(['-', ' '], "_");
        let k = key(name);
        Role::ALL.into_iter().find(|r| r.name() == k)
    }

    /// The role this one hangs from (`None` for the hips).
    pub fn parent(self) -> Option<Role> {
        use Role::*;
        Some(match self {
            Hips => return None,
            Spine => Hips,
            Chest => Spine,
            Neck => Chest,
            Head => Neck,
            LeftCollar | RightCollar => Chest,
            LeftUpperArm => LeftCollar,
            RightUpperArm => RightCollar,
            LeftForearm => LeftUpperArm,
            RightForearm => RightUpperArm,
            LeftHand => LeftForearm,
            RightHand => RightForearm,
            LeftUpperLeg | RightUpperLeg => Hips,
            LeftLowerLeg => LeftUpperLeg,
            RightLowerLeg => RightUpperLeg,
            LeftFoot => LeftLowerLeg,
            RightFoot => RightLowerLeg,
            LeftToe => LeftFoot,
            RightToe => RightFoot,
        })
    }

    /// The side of a limb role (`None` for the central roles).
    pub fn side(self) -> Option<Side> {
        match self.index() {
            5..=8 | 13..=16 => Some(Side::Left),
            9..=12 | 17..=20 => Some(Side::Right),
            _ => None,
        }
    }

    /// The same role on the other side (central roles map to themselves).
    pub fn mirror(self) -> Role {
        match self.index() {
            i @ 5..=8 | i @ 13..=16 => Role::ALL[i + 4],
            i @ 9..=12 | i @ 17..=20 => Role::ALL[i - 4],
            _ => self,
        }
    }

    /// Whether a skeleton must have this role to be filled. Spine, neck, collars and toes may be
    /// missing (many rigs have none): their motion is then carried by the nearest role above.
    pub fn is_required(self) -> bool {
        !matches!(
            self,
            Role::Spine
                | Role::Neck
                | Role::LeftCollar
                | Role::RightCollar
                | Role::LeftToe
                | Role::RightToe
        )
    }

    /// The limb of a sided role, from its root down (`[collar, upper arm, forearm, hand]` or
    /// `[upper leg, lower leg, foot, toe]`).
    fn limb(side: Side, arm: bool) -> [Role; 4] {
        use Role::*;
        match (side, arm) {
            (Side::Left, true) => [LeftCollar, LeftUpperArm, LeftForearm, LeftHand],
            (Side::Right, true) => [RightCollar, RightUpperArm, RightForearm, RightHand],
            (Side::Left, false) => [LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftToe],
            (Side::Right, false) => [RightUpperLeg, RightLowerLeg, RightFoot, RightToe],
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How a role's joint was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Found {
    /// From the joint's name.
    Name,
    /// From the skeleton's structure or rest geometry.
    Topology,
    /// Given by the caller (a joint-map file).
    Given,
}

impl Found {
    fn label(self) -> &'static str {
        match self {
            Found::Name => "name",
            Found::Topology => "topology",
            Found::Given => "joint map",
        }
    }
}

/// The joint of each role in one skeleton (indices into its joints).
#[derive(Debug, Clone, PartialEq)]
pub struct HumanoidMap {
    joints: [Option<usize>; ROLES],
    found: [Found; ROLES],
    names: Vec<String>,
    parents: Vec<Option<usize>>,
}

impl HumanoidMap {
    /// Finds the humanoid in `skeleton` (see the module documentation). `reference` is a pose
    /// of the skeleton in which to judge directions (up, down, sideways, forward): a frame of
    /// the clip's motion, or `None` for the rest pose (zero rotations), which is only a human
    /// pose on some rigs. Fails with [`Error::Humanoid`] naming the required roles that could
    /// not be found.
    pub fn detect(skeleton: &Skeleton, reference: Option<(&Motion, usize)>) -> Result<Self> {
        let map = Self::detect_partial(skeleton, reference)?;
        map.validate()?;
        Ok(map)
    }

    /// Detection without the final check: a map with possibly missing roles, for tools that
    /// show what was found.
    pub fn detect_partial(
        skeleton: &Skeleton,
        reference: Option<(&Motion, usize)>,
    ) -> Result<Self> {
        let positions = reference_positions(skeleton, reference)?;
        let mut d = Detector {
            s: skeleton,
            pos: positions,
            joints: [None; ROLES],
            found: [Found::Name; ROLES],
        };
        d.limbs_by_name();
        d.central();
        d.limbs_by_topology();
        d.central();
        Ok(HumanoidMap {
            joints: d.joints,
            found: d.found,
            names: skeleton.names().to_vec(),
            parents: skeleton.parents().to_vec(),
        })
    }

    /// The joint playing `role`, if any.
    pub fn joint(&self, role: Role) -> Option<usize> {
        self.joints[role.index()]
    }

    /// How `role`'s joint was found.
    pub fn found(&self, role: Role) -> Found {
        self.found[role.index()]
    }

    /// Required roles without a joint.
    pub fn missing(&self) -> Vec<Role> {
        Role::ALL
            .into_iter()
            .filter(|r| r.is_required() && self.joint(*r).is_none())
            .collect()
    }

    /// Sets roles from a joint map: role name → joint name, or `null` to leave the role out.
    /// Unknown role or joint names are errors that list the valid ones.
    pub fn apply_overrides(
        &mut self,
        skeleton: &Skeleton,
        overrides: &BTreeMap<String, Option<String>>,
    ) -> Result<()> {
        for (role_name, joint) in overrides {
            let role = Role::from_name(role_name).ok_or_else(|| {
                let names: Vec<&str> = Role::ALL.iter().map(|r| r.name()).collect();
                Error::Humanoid(format!(
                    "unknown role '{role_name}' in the joint map (roles: {})",
                    names.join(", ")
                ))
            })?;
            let index = match joint {
                None => None,
                Some(name) => Some(skeleton.find(name).ok_or_else(|| {
                    Error::Humanoid(format!(
                        "the joint map gives '{name}' for {role}, but the skeleton has no \
                         joint of that name"
                    ))
                })?),
            };
            self.joints[role.index()] = index;
            self.found[role.index()] = Found::Given;
        }
        self.names = skeleton.names().to_vec();
        self.parents = skeleton.parents().to_vec();
        Ok(())
    }

    /// Parses a joint-map JSON document: an object of role names to joint names (or `null`).
    pub fn parse_overrides(json: &str) -> Result<BTreeMap<String, Option<String>>> {
        serde_json::from_str(json).map_err(|e| {
            Error::Humanoid(format!(
                "a joint map is a JSON object of role names to joint names, like \
                 {{\"left_upper_leg\": \"thigh_l\"}}: {e}"
            ))
        })
    }

    /// Checks the map: every required role has a joint, no joint has two roles, the hips are an
    /// ancestor of every other role's joint, and each role's joint descends from its parent
    /// role's joint.
    pub fn validate(&self) -> Result<()> {
        let missing = self.missing();
        if !missing.is_empty() {
            let list: Vec<&str> = missing.iter().map(|r| r.name()).collect();
            return Err(Error::Humanoid(format!(
                "not a humanoid mib can fill: no joint found for {}",
                list.join(", ")
            )));
        }
        let parents = &self.parents;
        for r in Role::ALL {
            let Some(j) = self.joint(r) else { continue };
            if let Some(other) = Role::ALL
                .into_iter()
                .find(|o| *o < r && self.joint(*o) == Some(j))
            {
                return Err(Error::Humanoid(format!(
                    "joint '{}' is given two roles, {other} and {r}",
                    self.names[j]
                )));
            }
            let mut up = r.parent();
            while let Some(p) = up {
                if let Some(pj) = self.joint(p) {
                    if pj == j || !is_ancestor(parents, pj, j) {
                        return Err(Error::Humanoid(format!(
                            "{r} ('{}') does not hang below {p} ('{}')",
                            self.names[j], self.names[pj]
                        )));
                    }
                    break;
                }
                up = p.parent();
            }
        }
        Ok(())
    }
}

/// World positions of every joint in the reference pose.
fn reference_positions(
    skeleton: &Skeleton,
    reference: Option<(&Motion, usize)>,
) -> Result<Vec<DVec3>> {
    let n = skeleton.len();
    let (rot, pos): (Vec<DQuat>, Vec<DVec3>) = match reference {
        Some((motion, f)) => {
            if motion.joints() != n || f >= motion.frames() {
                return Err(Error::Mismatch(format!(
                    "humanoid reference: frame {f} of a motion of {} frames and {} joints, the \
                     skeleton has {n} joints",
                    motion.frames(),
                    motion.joints()
                )));
            }
            (
                motion.frame_rotations(f).to_vec(),
                motion.frame_translations(f).to_vec(),
            )
        }
        None => (vec![DQuat::IDENTITY; n], skeleton.offsets().to_vec()),
    };
    let mut g_rot = vec![DQuat::IDENTITY; n];
    let mut g_pos = vec![DVec3::ZERO; n];
    forward_kinematics_frame(skeleton.parents(), &rot, &pos, &mut g_rot, &mut g_pos);
    Ok(g_pos)
}

impl HumanoidMap {
    /// The name of `role`'s joint, if any.
    pub fn joint_name(&self, role: Role) -> Option<&str> {
        self.joint(role).map(|j| self.names[j].as_str())
    }

    /// The map as a joint-map document (role name → joint name or `null`), the format
    /// [`HumanoidMap::parse_overrides`] reads.
    pub fn to_overrides(&self) -> BTreeMap<String, Option<String>> {
        Role::ALL
            .into_iter()
            .map(|r| (r.name().to_string(), self.joint_name(r).map(str::to_string)))
            .collect()
    }

    /// Joints of the skeleton that have no role.
    pub fn unmapped(&self) -> Vec<usize> {
        (0..self.names.len())
            .filter(|j| !self.joints.contains(&Some(*j)))
            .collect()
    }
}

impl fmt::Display for HumanoidMap {
    /// One line per role: role, joint (or `-`), how it was found.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in Role::ALL {
            match self.joint_name(r) {
                Some(name) => {
                    writeln!(f, "  {:<16} {name}  ({})", r.name(), self.found(r).label())?
                }
                None if r.is_required() => writeln!(f, "  {:<16} -  (not found)", r.name())?,
                None => writeln!(f, "  {:<16} -  (none; carried by the role above)", r.name())?,
            }
        }
        Ok(())
    }
}

/// Whether `a` is `j` or an ancestor of `j`.
fn is_ancestor(parents: &[Option<usize>], a: usize, mut j: usize) -> bool {
    loop {
        if j == a {
            return true;
        }
        match parents.get(j).copied().flatten() {
            Some(p) => j = p,
            None => return false,
        }
    }
}

/// A joint name split into side and core word: `mixamorig7:LeftUpLeg` → (Left, `upleg`),
/// `CC_Base_L_Thigh` → (Left, `thigh`), `thigh.L.001` → (Left, `thigh`), `LHipJoint` →
/// (Left, `hipjoint`), `spine_01` → (None, `spine`).
pub fn parse_joint_name(name: &str) -> (Option<Side>, String) {
    let base = name.rsplit([':', '|']).next().unwrap_or(name).trim();
    let mut s = base.to_ascii_lowercase();
    let mut cmu_side = None;
    // CMU: a capital L or R glued to a capitalised word (`LHipJoint`, `RThumb`).
    let b = base.as_bytes();
    if b.len() > 2
        && (b[0] == b'L' || b[0] == b'R')
        && b[1].is_ascii_uppercase()
        && b[2].is_ascii_lowercase()
    {
        cmu_side = Some(if b[0] == b'L' {
            Side::Left
        } else {
            Side::Right
        });
        s = s[1..].to_string();
    }
    for prefix in [
        "cc_base_", "bip001 ", "bip001_", "bip01 ", "bip01_", "def-", "org-", "mch-", "def_",
    ] {
        if let Some(rest) = s.strip_prefix(prefix) {
            s = rest.to_string();
        }
    }
    if let Some(rest) = s.strip_prefix("mixamorig") {
        s = rest
            .trim_start_matches(|c: char| c.is_ascii_digit() || c == '_')
            .to_string();
    }
    let is_sep = |c: char| matches!(c, '_' | '.' | '-' | ' ');
    let trim_tail = |s: &str| -> String {
        s.trim_end_matches(|c: char| c.is_ascii_digit() || is_sep(c))
            .to_string()
    };
    s = trim_tail(&s);
    let mut side = cmu_side;
    if side.is_none() {
        for (word, sd) in [("left", Side::Left), ("right", Side::Right)] {
            if let Some(rest) = s.strip_prefix(word) {
                side = Some(sd);
                s = rest.to_string();
                break;
            }
            if let Some(rest) = s.strip_suffix(word) {
                side = Some(sd);
                s = rest.to_string();
                break;
            }
        }
    }
    if side.is_none() {
        for (c, sd) in [('l', Side::Left), ('r', Side::Right)] {
            for sep in ['_', '.', '-', ' '] {
                let pre = format!("{c}{sep}");
                let suf = format!("{sep}{c}");
                if let Some(rest) = s.strip_prefix(&pre) {
                    side = Some(sd);
                    s = rest.to_string();
                } else if let Some(rest) = s.strip_suffix(&suf) {
                    side = Some(sd);
                    s = rest.to_string();
                }
                if side.is_some() {
                    break;
                }
            }
            if side.is_some() {
                break;
            }
        }
    }
    let core: String = s.chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    (side, trim_tail(&core))
}

/// Core words of each limb joint, best first.
const UPPER_ARM: &[&str] = &["upperarm", "uparm", "arm", "humerus", "armupper"];
const COLLAR: &[&str] = &["collar", "clavicle", "clav", "collarbone"];
const FOREARM: &[&str] = &[
    "forearm", "lowerarm", "elbow", "lowarm", "loarm", "armlower", "radius",
];
const HAND: &[&str] = &["hand", "wrist"];
const UPPER_LEG: &[&str] = &["upleg", "upperleg", "thigh", "legupper", "femur", "uleg"];
const LOWER_LEG: &[&str] = &[
    "leg", "lowerleg", "calf", "knee", "shin", "lowleg", "loleg", "leglower", "tibia",
];
const FOOT: &[&str] = &["foot", "ankle"];
const TOE: &[&str] = &["toebase", "toe", "toes", "ball"];

struct Detector<'a> {
    s: &'a Skeleton,
    pos: Vec<DVec3>,
    joints: [Option<usize>; ROLES],
    found: [Found; ROLES],
}

impl Detector<'_> {
    fn get(&self, r: Role) -> Option<usize> {
        self.joints[r.index()]
    }

    fn set(&mut self, r: Role, j: Option<usize>, how: Found) {
        if self.joints[r.index()].is_none() && j.is_some() {
            self.joints[r.index()] = j;
            self.found[r.index()] = how;
        }
    }

    fn depth(&self, mut j: usize) -> usize {
        let mut d = 0;
        while let Some(p) = self.s.parents()[j] {
            j = p;
            d += 1;
        }
        d
    }

    /// The joint with side `side` whose core word is earliest in `words` (then shallowest).
    fn best(
        &self,
        parsed: &[(Option<Side>, String)],
        side: Option<Side>,
        words: &[&str],
    ) -> Option<usize> {
        (0..parsed.len())
            .filter_map(|j| {
                let (sd, core) = &parsed[j];
                let w = words.iter().position(|w| w == core)?;
                (*sd == side).then_some((w, self.depth(j), j))
            })
            .min()
            .map(|(_, _, j)| j)
    }

    fn limbs_by_name(&mut self) {
        let parsed: Vec<(Option<Side>, String)> =
            self.s.names().iter().map(|n| parse_joint_name(n)).collect();
        for side in [Side::Left, Side::Right] {
            let [collar, upper, fore, hand] = Role::limb(side, true);
            let sd = Some(side);
            let upper_word = self.best(&parsed, sd, UPPER_ARM);
            let collar_j = match upper_word {
                // With an arm word, `shoulder` is the collar (CMU, Mixamo, SFU)…
                Some(_) => self
                    .best(&parsed, sd, COLLAR)
                    .or(self.best(&parsed, sd, &["shoulder"])),
                None => self.best(&parsed, sd, COLLAR),
            };
            // …without one, it is the upper arm (Perfume: LeftCollar, LeftShoulder, LeftElbow).
            let upper_j = upper_word.or(self.best(&parsed, sd, &["shoulder"]));
            self.set(collar, collar_j, Found::Name);
            self.set(upper, upper_j, Found::Name);
            self.set(fore, self.best(&parsed, sd, FOREARM), Found::Name);
            self.set(hand, self.best(&parsed, sd, HAND), Found::Name);
            let [ul, ll, foot, toe] = Role::limb(side, false);
            let upper_leg = self
                .best(&parsed, sd, UPPER_LEG)
                .or(self.best(&parsed, sd, &["hip"]));
            self.set(ul, upper_leg, Found::Name);
            self.set(ll, self.best(&parsed, sd, LOWER_LEG), Found::Name);
            self.set(foot, self.best(&parsed, sd, FOOT), Found::Name);
            self.set(toe, self.best(&parsed, sd, TOE), Found::Name);
        }
        self.set(Role::Head, self.best(&parsed, None, &["head"]), Found::Name);
        self.set(Role::Neck, self.best(&parsed, None, &["neck"]), Found::Name);
        // A limb chain out of ancestor order (a stray match) is dropped and found again by
        // topology.
        for side in [Side::Left, Side::Right] {
            for arm in [true, false] {
                let limb = Role::limb(side, arm);
                let mut last: Option<usize> = None;
                let mut broken = false;
                for r in limb {
                    if let Some(j) = self.get(r) {
                        if let Some(a) = last
                            && (a == j || !self.s.is_ancestor_or_self(a, j))
                        {
                            broken = true;
                        }
                        last = Some(j);
                    }
                }
                if broken {
                    for r in limb {
                        self.joints[r.index()] = None;
                    }
                }
            }
        }
    }

    /// Lowest common ancestor of the given joints.
    fn lca(&self, joints: &[usize]) -> Option<usize> {
        let (&first, rest) = joints.split_first()?;
        let mut a = first;
        for &j in rest {
            while !self.s.is_ancestor_or_self(a, j) {
                a = self.s.parents()[a]?;
            }
        }
        Some(a)
    }

    /// Joints strictly between ancestor `a` and `j`, from `a` down.
    fn between(&self, a: usize, j: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut k = self.s.parents()[j];
        while let Some(p) = k {
            if p == a {
                out.reverse();
                return out;
            }
            out.push(p);
            k = self.s.parents()[p];
        }
        Vec::new()
    }

    fn central(&mut self) {
        use Role::*;
        let arms: Vec<usize> = [LeftCollar, RightCollar, LeftUpperArm, RightUpperArm]
            .into_iter()
            .filter_map(|r| self.get(r))
            .collect();
        let legs: Vec<usize> = [LeftUpperLeg, RightUpperLeg]
            .into_iter()
            .filter_map(|r| self.get(r))
            .collect();
        let arm_roots: Vec<usize> = [LeftUpperArm, RightUpperArm]
            .into_iter()
            .filter_map(|r| self.get(r))
            .collect();
        if self.get(Chest).is_none() && arm_roots.len() == 2 {
            let mut c = self.lca(&arm_roots);
            // The chest is above the collars.
            for collar in [LeftCollar, RightCollar] {
                if let (Some(cj), Some(cc)) = (self.get(collar), c)
                    && self.s.is_ancestor_or_self(cj, cc)
                {
                    c = self.s.parents()[cj];
                }
            }
            self.set(Chest, c, Found::Topology);
        }
        if self.get(Hips).is_none() && legs.len() == 2 {
            let mut all = legs.clone();
            all.extend(arms.iter().copied());
            let hips = self.lca(&all);
            self.set(Hips, hips, Found::Topology);
        }
        let (Some(hips), Some(chest)) = (self.get(Hips), self.get(Chest)) else {
            return;
        };
        if hips == chest || !self.s.is_ancestor_or_self(hips, chest) {
            return;
        }
        if self.get(Spine).is_none() {
            let path = self.between(hips, chest);
            let p = &self.pos;
            let mut acc = vec![0.0];
            let mut prev = p[hips];
            for &j in path.iter().chain([chest].iter()) {
                let l = acc.last().copied().unwrap_or(0.0) + p[j].distance(prev);
                acc.push(l);
                prev = p[j];
            }
            let total = acc.last().copied().unwrap_or(0.0);
            let spine = path
                .iter()
                .enumerate()
                .filter(|(i, _)| acc[i + 1] > 0.05 * total && acc[i + 1] < 0.95 * total)
                .min_by(|(a, _), (b, _)| {
                    let da = (acc[a + 1] / total - 0.6).abs();
                    let db = (acc[b + 1] / total - 0.6).abs();
                    da.total_cmp(&db)
                })
                .map(|(_, &j)| j);
            self.set(Spine, spine, Found::Topology);
        }
        if self.get(Head).is_none() {
            // The deepest joint below the chest outside the arms, not an end marker.
            let head = (0..self.s.len())
                .filter(|&j| j != chest && self.s.is_ancestor_or_self(chest, j))
                .filter(|&j| !arms.iter().any(|&a| self.s.is_ancestor_or_self(a, j)))
                .filter(|&j| {
                    let core = parse_joint_name(&self.s.names()[j]).1;
                    !(core.contains("end") || core.contains("top") || core.contains("nub"))
                })
                .max_by_key(|&j| self.depth(j));
            self.set(Head, head, Found::Topology);
        }
        if let Some(head) = self.get(Head) {
            let neck_ok = self.get(Neck).is_some_and(|n| {
                n != chest
                    && self.s.is_ancestor_or_self(chest, n)
                    && self.s.is_ancestor_or_self(n, head)
                    && n != head
            });
            if !neck_ok {
                self.joints[Neck.index()] = None;
                let first = self.between(chest, head).first().copied();
                self.set(Neck, first, Found::Topology);
            }
        }
    }

    /// Limbs without names: chains below the hips (legs, going down) and the chest (arms).
    fn limbs_by_topology(&mut self) {
        use Role::*;
        let up = match (self.get(Hips), self.get(Chest).or(self.get(Head))) {
            (Some(h), Some(c)) => (self.pos[c] - self.pos[h]).normalize_or_zero(),
            _ => DVec3::Y,
        };
        let needs = |d: &Self, arm: bool| {
            [Side::Left, Side::Right].into_iter().any(|s| {
                let l = Role::limb(s, arm);
                d.get(l[1]).is_none()
                    || d.get(l[2]).is_none()
                    || d.get(l[3 - usize::from(arm)]).is_none()
            })
        };
        let hips = self.get(Hips).or_else(|| self.branching_joint(0));
        if needs(self, false)
            && let Some(h) = hips
        {
            let chains = self.limb_chains(h, up, false);
            self.assign_chains(chains, false);
            if self.get(Hips).is_none() {
                self.set(Hips, Some(h), Found::Topology);
            }
        }
        self.central();
        if needs(self, true) {
            let chest = self.get(Chest).or_else(|| {
                let h = self.get(Hips)?;
                let spine_child = self.s.parents().iter().position(|p| *p == Some(h));
                self.branching_joint(spine_child?)
            });
            if let Some(c) = chest {
                let chains = self.limb_chains(c, up, true);
                self.assign_chains(chains, true);
            }
        }
    }

    /// The shallowest joint at or below `from` with at least three children.
    fn branching_joint(&self, from: usize) -> Option<usize> {
        (from..self.s.len())
            .filter(|&j| self.s.is_ancestor_or_self(from, j))
            .find(|&j| self.s.parents().iter().filter(|p| **p == Some(j)).count() >= 3)
    }

    /// The two limb chains leaving `base`: for legs the two child subtrees reaching lowest, for
    /// arms the two reaching farthest sideways. Each chain follows the largest child subtree.
    fn limb_chains(&self, base: usize, up: DVec3, arm: bool) -> Vec<Vec<usize>> {
        let n = self.s.len();
        let kids: Vec<usize> = (0..n)
            .filter(|&j| self.s.parents()[j] == Some(base))
            .collect();
        let subtree = |c: usize| (0..n).filter(move |&j| self.s.is_ancestor_or_self(c, j));
        let score = |c: usize| -> f64 {
            subtree(c)
                .map(|j| {
                    let d = self.pos[j] - self.pos[base];
                    if arm {
                        (d - up * d.dot(up)).length() - d.dot(up).max(0.0)
                    } else {
                        -d.dot(up)
                    }
                })
                .fold(f64::MIN, f64::max)
        };
        let mut cands: Vec<(f64, usize)> = kids
            .iter()
            .filter(|&&c| {
                // Not the branch holding the other body half.
                let other = if arm {
                    self.get(Role::Head)
                } else {
                    self.get(Role::Chest)
                };
                other.is_none_or(|o| !self.s.is_ancestor_or_self(c, o))
            })
            .map(|&c| (score(c), c))
            .collect();
        cands.sort_by(|a, b| b.0.total_cmp(&a.0));
        cands
            .into_iter()
            .take(2)
            .map(|(_, c)| {
                let mut chain = vec![c];
                let mut j = c;
                loop {
                    let next = (0..n)
                        .filter(|&k| self.s.parents()[k] == Some(j))
                        .max_by_key(|&k| subtree(k).count());
                    match next {
                        Some(k) => {
                            chain.push(k);
                            j = k;
                        }
                        None => break,
                    }
                }
                chain
            })
            .collect()
    }

    /// Gives roles to two chains: the two longest consecutive bones are the upper and lower
    /// limb; the joint after them is the hand or foot, the next one the toe; the joint before
    /// them (arms) the collar. Sides from the facing direction.
    fn assign_chains(&mut self, chains: Vec<Vec<usize>>, arm: bool) {
        if chains.len() != 2 {
            return;
        }
        let p = &self.pos;
        let mut picks = Vec::new();
        for chain in &chains {
            if chain.len() < 3 {
                return;
            }
            // bone i: chain[i] → chain[i + 1]
            let len: Vec<f64> = chain
                .windows(2)
                .map(|w| p[w[0]].distance(p[w[1]]))
                .collect();
            let best = (0..len.len().saturating_sub(1))
                .max_by(|&a, &b| (len[a] + len[a + 1]).total_cmp(&(len[b] + len[b + 1])));
            let Some(i) = best else { return };
            let collar = (arm && i > 0).then(|| chain[i - 1]);
            let toe = (!arm).then(|| chain.get(i + 3).copied()).flatten();
            picks.push((collar, chain[i], chain[i + 1], chain[i + 2], toe));
        }
        // Which chain is on the left: forward × up points left.
        let forward = if arm {
            None
        } else {
            let f: DVec3 = picks
                .iter()
                .filter_map(|k| k.4.map(|t| p[t] - p[k.3]))
                .sum();
            Some(f)
        };
        let up = match (self.get(Role::Hips), self.get(Role::Chest)) {
            (Some(h), Some(c)) => (p[c] - p[h]).normalize_or_zero(),
            _ => DVec3::Y,
        };
        let lateral = p[picks[0].1] - p[picks[1].1];
        let first_is_left = match forward {
            Some(f) if f.length() > 0.0 => up.cross(f).dot(lateral) > 0.0,
            _ => {
                // Arms: the same side as the leg on that side.
                match (self.get(Role::LeftUpperLeg), self.get(Role::RightUpperLeg)) {
                    (Some(l), Some(r)) => (p[l] - p[r]).dot(lateral) > 0.0,
                    _ => return,
                }
            }
        };
        for (k, pick) in picks.into_iter().enumerate() {
            let side = if (k == 0) == first_is_left {
                Side::Left
            } else {
                Side::Right
            };
            let roles = Role::limb(side, arm);
            if roles
                .iter()
                .any(|r| self.found[r.index()] == Found::Name && self.get(*r).is_some())
            {
                continue;
            }
            let t = Found::Topology;
            if arm {
                self.set(roles[0], pick.0, t);
                self.set(roles[1], Some(pick.1), t);
                self.set(roles[2], Some(pick.2), t);
                self.set(roles[3], Some(pick.3), t);
            } else {
                self.set(roles[0], Some(pick.1), t);
                self.set(roles[1], Some(pick.2), t);
                self.set(roles[2], Some(pick.3), t);
                self.set(roles[3], pick.4, t);
            }
        }
    }
}
