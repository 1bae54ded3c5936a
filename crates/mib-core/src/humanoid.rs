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
    // CMU: a capital L or R glued to a capitalised word (`LHipJoint`, `RThumb`); Daz and
    // Poser: a small l or r glued to one (`lShldr`, `rForeArm`).
    let b = base.as_bytes();
    let cmu = b.len() > 2
        && matches!(b[0], b'L' | b'R')
        && b[1].is_ascii_uppercase()
        && b[2].is_ascii_lowercase();
    let daz = b.len() > 2 && matches!(b[0], b'l' | b'r') && b[1].is_ascii_uppercase();
    if cmu || daz {
        cmu_side = Some(if b[0].eq_ignore_ascii_case(&b'L') {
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
    let mut core = trim_tail(
        &s.chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>(),
    );
    // CMU's ASF names: a small l or r glued to a small limb word (`lfemur`, `rhumerus`).
    let glued = match core.as_bytes().first() {
        Some(b'l') => Some(Side::Left),
        Some(b'r') => Some(Side::Right),
        _ => None,
    };
    if side.is_none()
        && let Some(sd) = glued
        && LIMB_WORDS.iter().any(|words| words.contains(&&core[1..]))
    {
        side = Some(sd);
        core.remove(0);
    }
    (side, core)
}

/// Core words of each limb joint, best first.
const UPPER_ARM: &[&str] = &["upperarm", "uparm", "arm", "humerus", "armupper", "shldr"];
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
/// Words that only name a sided joint: with a glued `l` or `r` in front they give its side.
const LIMB_WORDS: &[&[&str]] = &[
    UPPER_ARM,
    COLLAR,
    FOREARM,
    HAND,
    UPPER_LEG,
    LOWER_LEG,
    FOOT,
    TOE,
    &[
        "shoulder", "hip", "hipjoint", "buttock", "fingers", "thumb", "index", "heel",
    ],
];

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
                // The child of the hips that holds neither leg.
                let legs: Vec<usize> = [LeftUpperLeg, RightUpperLeg]
                    .into_iter()
                    .filter_map(|r| self.get(r))
                    .collect();
                let spine_child = (0..self.s.len()).find(|&c| {
                    self.s.parents()[c] == Some(h)
                        && !legs.iter().any(|&l| self.s.is_ancestor_or_self(c, l))
                })?;
                self.branching_joint(spine_child)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::Channel;

    /// Names of one rig family for a T-pose humanoid template (Y up, facing +Z, left +X).
    struct Family {
        root: Option<&'static str>,
        hips: &'static str,
        /// Between the hips and the legs (Character Creator's pelvis), if any.
        pelvis: Option<&'static str>,
        spine: &'static [&'static str],
        neck: &'static str,
        head: &'static str,
        /// collar, upper arm, forearm, hand; `{}` is replaced by the side's marker.
        arm: [&'static str; 4],
        /// upper leg, lower leg, foot, toe.
        leg: [&'static str; 4],
        /// The side markers (left, right).
        sides: [&'static str; 2],
        /// Extra children of the upper arm (twist bones) and of the hand (fingers).
        twist: Option<&'static str>,
        /// A joint of each side between the hips and the upper leg (Daz's buttock, CMU's hip
        /// joint), if any.
        leg_root: Option<&'static str>,
    }

    fn build(f: &Family) -> Skeleton {
        let mut names: Vec<String> = Vec::new();
        let mut parents: Vec<Option<usize>> = Vec::new();
        let mut offsets: Vec<DVec3> = Vec::new();
        let mut add = |name: String, parent: Option<usize>, o: [f64; 3]| -> usize {
            names.push(name);
            parents.push(parent);
            offsets.push(DVec3::from_array(o));
            names.len() - 1
        };
        let root = f.root.map(|r| add(r.into(), None, [0.0, 0.0, 0.0]));
        let hips = add(f.hips.into(), root, [0.0, 90.0, 0.0]);
        let leg_base = match f.pelvis {
            Some(p) => add(p.into(), Some(hips), [0.0, 0.0, 0.0]),
            None => hips,
        };
        let mut top = hips;
        for s in f.spine {
            top = add((*s).into(), Some(top), [0.0, 10.0, 0.0]);
        }
        let chest = top;
        let neck = add(f.neck.into(), Some(chest), [0.0, 12.0, 0.0]);
        add(f.head.into(), Some(neck), [0.0, 10.0, 0.0]);
        for (i, side) in f.sides.iter().enumerate() {
            let x = if i == 0 { 1.0 } else { -1.0 };
            let name = |t: &str| t.replace("{}", side);
            let collar = add(name(f.arm[0]), Some(chest), [5.0 * x, 8.0, 0.0]);
            let upper = add(name(f.arm[1]), Some(collar), [12.0 * x, 0.0, 0.0]);
            if let Some(t) = f.twist {
                add(name(t), Some(upper), [14.0 * x, 0.0, 0.0]);
            }
            let fore = add(name(f.arm[2]), Some(upper), [28.0 * x, 0.0, 0.0]);
            let hand = add(name(f.arm[3]), Some(fore), [25.0 * x, 0.0, 0.0]);
            add(name("{}Index1_finger"), Some(hand), [8.0 * x, 0.0, 0.0]);
            let base = match f.leg_root {
                Some(r) => add(name(r), Some(leg_base), [4.0 * x, -2.0, 0.0]),
                None => leg_base,
            };
            let up = add(name(f.leg[0]), Some(base), [5.0 * x, -3.0, 0.0]);
            let low = add(name(f.leg[1]), Some(up), [0.0, -42.0, 0.0]);
            let foot = add(name(f.leg[2]), Some(low), [0.0, -40.0, 0.0]);
            // An empty toe name: a rig without toes (Daz).
            if !f.leg[3].is_empty() {
                add(name(f.leg[3]), Some(foot), [0.0, -7.0, 12.0]);
            }
        }
        let n = names.len();
        let mut channels =
            vec![vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]; n];
        channels[0].splice(
            0..0,
            [Channel::Xposition, Channel::Yposition, Channel::Zposition],
        );
        // Parents must come before children: the template adds them in that order.
        Skeleton::new(names, parents, offsets, channels, vec![None; n]).expect("valid template")
    }

    fn check(f: &Family, expect: &[(Role, &str)]) -> HumanoidMap {
        let s = build(f);
        let map = HumanoidMap::detect(&s, None).unwrap_or_else(|e| panic!("{}: {e}", f.hips));
        for (role, name) in expect {
            assert_eq!(
                map.joint_name(*role),
                Some(*name),
                "{role} in the {} family",
                f.hips
            );
        }
        map
    }

    #[test]
    fn names_split_into_side_and_core() {
        let cases = [
            ("mixamorig7:LeftUpLeg", Some(Side::Left), "upleg"),
            ("CC_Base_L_Thigh", Some(Side::Left), "thigh"),
            ("thigh.L.001", Some(Side::Left), "thigh"),
            ("DEF-upper_arm.R", Some(Side::Right), "upperarm"),
            ("LHipJoint", Some(Side::Left), "hipjoint"),
            ("LowerBack", None, "lowerback"),
            ("spine_01", None, "spine"),
            ("calf_r", Some(Side::Right), "calf"),
            ("Bip01 L Thigh", Some(Side::Left), "thigh"),
            ("Hand_L", Some(Side::Left), "hand"),
            ("L_Wrist_End", Some(Side::Left), "wristend"),
            ("RightToe_End", Some(Side::Right), "toeend"),
            ("Neck1", None, "neck"),
            ("lShldr", Some(Side::Left), "shldr"),
            ("rForeArm", Some(Side::Right), "forearm"),
            ("lButtock", Some(Side::Left), "buttock"),
            ("abdomen", None, "abdomen"),
            ("lfemur", Some(Side::Left), "femur"),
            ("rhipjoint", Some(Side::Right), "hipjoint"),
            ("lowerback", None, "lowerback"),
            ("root", None, "root"),
            ("leg", None, "leg"),
        ];
        for (name, side, core) in cases {
            assert_eq!(parse_joint_name(name), (side, core.to_string()), "{name}");
        }
    }

    #[test]
    fn finds_the_naming_families() {
        let mixamo = Family {
            root: None,
            hips: "mixamorig:Hips",
            pelvis: None,
            spine: &["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
            neck: "mixamorig:Neck",
            head: "mixamorig:Head",
            arm: [
                "mixamorig:{}Shoulder",
                "mixamorig:{}Arm",
                "mixamorig:{}ForeArm",
                "mixamorig:{}Hand",
            ],
            leg: [
                "mixamorig:{}UpLeg",
                "mixamorig:{}Leg",
                "mixamorig:{}Foot",
                "mixamorig:{}ToeBase",
            ],
            sides: ["Left", "Right"],
            twist: None,
            leg_root: None,
        };
        check(
            &mixamo,
            &[
                (Role::Hips, "mixamorig:Hips"),
                (Role::Chest, "mixamorig:Spine2"),
                (Role::LeftCollar, "mixamorig:LeftShoulder"),
                (Role::LeftUpperArm, "mixamorig:LeftArm"),
                (Role::RightLowerLeg, "mixamorig:RightLeg"),
            ],
        );
        let unreal = Family {
            root: Some("root"),
            hips: "pelvis",
            pelvis: None,
            spine: &["spine_01", "spine_02", "spine_03"],
            neck: "neck_01",
            head: "head",
            arm: ["clavicle_{}", "upperarm_{}", "lowerarm_{}", "hand_{}"],
            leg: ["thigh_{}", "calf_{}", "foot_{}", "ball_{}"],
            sides: ["l", "r"],
            twist: Some("upperarm_twist_01_{}"),
            leg_root: None,
        };
        check(
            &unreal,
            &[
                (Role::Hips, "pelvis"),
                (Role::Chest, "spine_03"),
                (Role::Neck, "neck_01"),
                (Role::LeftForearm, "lowerarm_l"),
                (Role::RightToe, "ball_r"),
            ],
        );
        let cc = Family {
            root: Some("CC_Base_BoneRoot"),
            hips: "CC_Base_Hip",
            pelvis: Some("CC_Base_Pelvis"),
            spine: &["CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02"],
            neck: "CC_Base_NeckTwist01",
            head: "CC_Base_Head",
            arm: [
                "CC_Base_{}_Clavicle",
                "CC_Base_{}_Upperarm",
                "CC_Base_{}_Forearm",
                "CC_Base_{}_Hand",
            ],
            leg: [
                "CC_Base_{}_Thigh",
                "CC_Base_{}_Calf",
                "CC_Base_{}_Foot",
                "CC_Base_{}_ToeBase",
            ],
            sides: ["L", "R"],
            twist: Some("CC_Base_{}_UpperarmTwist01"),
            leg_root: None,
        };
        check(
            &cc,
            &[
                (Role::Hips, "CC_Base_Hip"),
                (Role::Chest, "CC_Base_Spine02"),
                (Role::Neck, "CC_Base_NeckTwist01"),
                (Role::LeftUpperLeg, "CC_Base_L_Thigh"),
                (Role::RightUpperArm, "CC_Base_R_Upperarm"),
            ],
        );
        let rigify = Family {
            root: None,
            hips: "DEF-spine",
            pelvis: None,
            spine: &["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"],
            neck: "DEF-spine.004",
            head: "DEF-spine.006",
            arm: [
                "DEF-shoulder.{}",
                "DEF-upper_arm.{}",
                "DEF-forearm.{}",
                "DEF-hand.{}",
            ],
            leg: ["DEF-thigh.{}", "DEF-shin.{}", "DEF-foot.{}", "DEF-toe.{}"],
            sides: ["L", "R"],
            twist: Some("DEF-upper_arm.{}.001"),
            leg_root: None,
        };
        // Rigify's spine joints are all "spine": the structure finds hips, chest and head.
        check(
            &rigify,
            &[
                (Role::Hips, "DEF-spine"),
                (Role::Chest, "DEF-spine.003"),
                (Role::Head, "DEF-spine.006"),
                (Role::LeftUpperArm, "DEF-upper_arm.L"),
                (Role::LeftLowerLeg, "DEF-shin.L"),
            ],
        );
        let biped = Family {
            root: Some("Bip01"),
            hips: "Bip01 Pelvis",
            pelvis: None,
            spine: &["Bip01 Spine", "Bip01 Spine1"],
            neck: "Bip01 Neck",
            head: "Bip01 Head",
            arm: [
                "Bip01 {} Clavicle",
                "Bip01 {} UpperArm",
                "Bip01 {} Forearm",
                "Bip01 {} Hand",
            ],
            leg: [
                "Bip01 {} Thigh",
                "Bip01 {} Calf",
                "Bip01 {} Foot",
                "Bip01 {} Toe0",
            ],
            sides: ["L", "R"],
            twist: None,
            leg_root: None,
        };
        check(
            &biped,
            &[
                (Role::Hips, "Bip01 Pelvis"),
                (Role::LeftHand, "Bip01 L Hand"),
                (Role::RightFoot, "Bip01 R Foot"),
                (Role::LeftToe, "Bip01 L Toe0"),
            ],
        );
        let perfume = Family {
            root: None,
            hips: "Hips",
            pelvis: None,
            spine: &["Chest", "Chest2", "Chest3", "Chest4"],
            neck: "Neck",
            head: "Head",
            arm: ["{}Collar", "{}Shoulder", "{}Elbow", "{}Wrist"],
            leg: ["{}Hip", "{}Knee", "{}Ankle", "{}Toe"],
            sides: ["Left", "Right"],
            twist: None,
            leg_root: None,
        };
        // Daz / Poser (cgspeed's CMU conversion): a small side letter glued to the word, a
        // buttock joint above each thigh, `Shldr` for the upper arm, no toes.
        let daz = Family {
            root: None,
            hips: "hip",
            pelvis: None,
            spine: &["abdomen", "chest"],
            neck: "neck",
            head: "head",
            arm: ["{}Collar", "{}Shldr", "{}ForeArm", "{}Hand"],
            leg: ["{}Thigh", "{}Shin", "{}Foot", ""],
            sides: ["l", "r"],
            twist: None,
            leg_root: Some("{}Buttock"),
        };
        let map = check(
            &daz,
            &[
                (Role::Hips, "hip"),
                (Role::Spine, "abdomen"),
                (Role::Chest, "chest"),
                (Role::LeftCollar, "lCollar"),
                (Role::LeftUpperArm, "lShldr"),
                (Role::RightForearm, "rForeArm"),
                (Role::LeftUpperLeg, "lThigh"),
                (Role::RightLowerLeg, "rShin"),
                (Role::RightFoot, "rFoot"),
            ],
        );
        assert_eq!(map.joint(Role::LeftToe), None);
        // CMU's ASF names, all small: `lhipjoint`, `lfemur`, `ltibia`, `lclavicle`, `lhumerus`.
        let asf = Family {
            root: None,
            hips: "hip",
            pelvis: None,
            spine: &["lowerback", "upperback", "thorax"],
            neck: "lowerneck",
            head: "head",
            arm: ["{}clavicle", "{}humerus", "{}radius", "{}wrist"],
            leg: ["{}femur", "{}tibia", "{}foot", "{}toes"],
            sides: ["l", "r"],
            twist: None,
            leg_root: Some("{}hipjoint"),
        };
        check(
            &asf,
            &[
                (Role::Chest, "thorax"),
                (Role::LeftCollar, "lclavicle"),
                (Role::LeftUpperArm, "lhumerus"),
                (Role::RightForearm, "rradius"),
                (Role::LeftUpperLeg, "lfemur"),
                (Role::RightLowerLeg, "rtibia"),
                (Role::LeftToe, "ltoes"),
            ],
        );
        check(
            &perfume,
            &[
                (Role::LeftCollar, "LeftCollar"),
                (Role::LeftUpperArm, "LeftShoulder"),
                (Role::LeftUpperLeg, "LeftHip"),
                (Role::Chest, "Chest4"),
            ],
        );
    }

    #[test]
    fn finds_unnamed_limbs_by_topology() {
        let plain = Family {
            root: None,
            hips: "b0",
            pelvis: None,
            spine: &["b1", "b2"],
            neck: "b3",
            head: "b4",
            arm: ["arm{}0", "arm{}1", "arm{}2", "arm{}3"],
            leg: ["leg{}0", "leg{}1", "leg{}2", "leg{}3"],
            // Markers that say nothing about the side.
            sides: ["A", "B"],
            twist: None,
            leg_root: None,
        };
        let map = check(
            &plain,
            &[
                (Role::Hips, "b0"),
                (Role::Chest, "b2"),
                // Side A is at +X, the character's left (it faces +Z, where its toes point).
                (Role::LeftUpperLeg, "legA0"),
                (Role::LeftLowerLeg, "legA1"),
                (Role::LeftFoot, "legA2"),
                (Role::LeftToe, "legA3"),
                (Role::RightUpperLeg, "legB0"),
                (Role::LeftUpperArm, "armA1"),
                (Role::LeftForearm, "armA2"),
                (Role::LeftHand, "armA3"),
                (Role::RightCollar, "armB0"),
            ],
        );
        assert_eq!(map.found(Role::LeftFoot), Found::Topology);
    }

    #[test]
    fn a_chain_is_not_a_humanoid() {
        let s = Skeleton::new(
            (0..4).map(|i| format!("bone{i}")).collect(),
            vec![None, Some(0), Some(1), Some(2)],
            vec![DVec3::Y; 4],
            vec![vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]; 4],
            vec![None; 4],
        )
        .expect("valid");
        let e = HumanoidMap::detect(&s, None)
            .expect_err("not a humanoid")
            .to_string();
        assert!(e.contains("no joint found for hips"), "{e}");
        assert!(e.contains("left_foot"), "{e}");
    }

    #[test]
    fn overrides_replace_and_remove_roles() {
        let unreal = Family {
            root: Some("root"),
            hips: "pelvis",
            pelvis: None,
            spine: &["spine_01", "spine_02", "spine_03"],
            neck: "neck_01",
            head: "head",
            arm: ["clavicle_{}", "upperarm_{}", "lowerarm_{}", "hand_{}"],
            leg: ["thigh_{}", "calf_{}", "foot_{}", "ball_{}"],
            sides: ["l", "r"],
            twist: None,
            leg_root: None,
        };
        let s = build(&unreal);
        let mut map = HumanoidMap::detect(&s, None).expect("humanoid");
        let o = HumanoidMap::parse_overrides(r#"{"spine": "spine_01", "left_toe": null}"#)
            .expect("parses");
        map.apply_overrides(&s, &o).expect("applies");
        assert_eq!(map.joint_name(Role::Spine), Some("spine_01"));
        assert_eq!(map.joint_name(Role::LeftToe), None);
        assert_eq!(map.found(Role::Spine), Found::Given);
        map.validate().expect("still a humanoid: toes are optional");
        let bad = HumanoidMap::parse_overrides(r#"{"left_elbow": "x"}"#).expect("parses");
        assert!(map.apply_overrides(&s, &bad).is_err());
        let missing = HumanoidMap::parse_overrides(r#"{"hips": "nope"}"#).expect("parses");
        assert!(map.apply_overrides(&s, &missing).is_err());
        let swapped = HumanoidMap::parse_overrides(
            r#"{"left_hand": "lowerarm_l", "left_forearm": "hand_l"}"#,
        )
        .expect("parses");
        map.apply_overrides(&s, &swapped).expect("applies");
        assert!(
            map.validate().is_err(),
            "a hand above its forearm is refused"
        );
    }
}
