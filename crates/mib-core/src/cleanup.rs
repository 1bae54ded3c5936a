//! Clean-up of generated frames: the feet on the ground and no velocity jump at the keyframes.
//!
//! [`clean_feet`] runs after sampling, on the clip's own skeleton, and changes generated frames
//! only (known frames stay bit for bit). Its stages, in order (stage 6 runs right after stage 1,
//! so that the lift, the glide and the pins, which keep the feet above the floor, work on the
//! blended motion):
//!
//! 1. **Boundary continuity.** At each side of a gap, every joint's local rotation and
//!    translation gets an offset that makes the first (last) generated frame continue the known
//!    frames' velocity: the offset matches position and velocity at the boundary and fades to
//!    zero across the gap (a cubic Hermite), so the generated motion keeps its shape. Leg joints
//!    take a smaller share of their rotation offsets: their continuity comes mostly from the
//!    pins of stage 5, which start at the keyframes' feet.
//! 2. **Root height.** Where a foot joint is below the floor, the trajectory joint is raised
//!    until the lowest one reaches it, so that the legs keep their sampled shape; the same holds
//!    for a joint that rests on the floor in the keyframes (the hips of a body sitting, a knee
//!    kneeling, a back lying, a hand on the ground: [`RESTING_HEIGHT_CM`],
//!    [`RESTING_SPEED_CM_S`]), over the height it rests at. Where the joint nearest its floor is
//!    slow and a little above it (at most
//!    [`FeetCleanup::settle_cm`]), the body is lowered onto it, so that a stance foot does not
//!    float: on the model's proportions fully, where it floats for at least
//!    [`SETTLE_MIN_SECONDS`], and smoothly around. Smoothed over time and faded in from the
//!    keyframes over [`FeetCleanup::fade_seconds`]. On a [`Rig::Retargeted`] a raise never takes the hips
//!    above the straight line between their heights at the gap's keyframes: on a rig the
//!    motion was retargeted to, a sinking foot is more often the legs' shape than a low body,
//!    and stage 5's leg IK takes it up instead.
//! 3. **Contacts.** A foot joint is in contact when it is less than
//!    [`FeetCleanup::contact_height_cm`] above the floor and slower than
//!    [`FeetCleanup::contact_speed_cm_s`]. The floor is the lowest height a foot joint reaches in
//!    the known frames.
//! 4. **Glide.** The trajectory joint moves along the floor against the mean slide of the feet
//!    in contact (smoothed, faded in from the keyframes, and handed back to the next keyframe
//!    mostly over frames without a contact): a slide the stance feet share is the body's to
//!    take, not the legs'. Not on a [`Rig::Retargeted`]: there the slide is more often the
//!    legs' other proportions, and moving the body moved every joint away from the capture.
//! 5. **Foot pinning with leg IK.** A contact's horizontal position is held fixed: at the
//!    keyframe's position when the contact touches a keyframe (blended between the two when it
//!    touches both), else at its mean position. Between holds (and between a hold and the
//!    keyframes) the foot joint carries the difference from one to the next with a smooth step,
//!    so that a foot let go of catches up with the sampled motion over its whole swing; it
//!    leaves a hold from rest and comes to rest at the next, over [`HOLD_EASE_SECONDS`]. No foot
//!    joint of a generated frame goes below the floor, and one not in contact clears it
//!    ([`SWING_CLEARANCE_CM`]; the contact height on a [`Rig::Retargeted`]), eased in from the
//!    holds and the keyframes: a low foot joint too fast for a contact is a toe skimming the
//!    floor or a foot sliding over it. An analytic two-bone IK (hip, knee) puts the ankle where
//!    it must be and turns the foot so that the toe follows; a toe that must clear the floor
//!    pitches the foot up about the ankle. On a [`Rig::Retargeted`] (the model's motion on other
//!    legs, often at another frame rate, where the sampled feet touch and leave the floor from
//!    frame to frame): a touch shorter than [`MIN_HOLD_SECONDS`] inside a gap is not held but
//!    lifted as a swing; a toe held while its ankle is free puts the ankle a foot's length from
//!    the toe's pin, so that the toe stands and the heel turns about it; and a toe hold ends
//!    where the ankle has gone on more than [`TOE_REACH_TOLERANCE`] past a foot's length from
//!    it. On the model's skeleton the three together cost L2Q 8–17 % and NPSS 5–19 % on the val
//!    split, whose skate is the capture's without them.
//! 6. **Key blend.** Over the first and last moments of a gap, every joint's local rotation
//!    and translation blends from the continuation of the two keyframes beside it (their
//!    velocity, carried on) into the cleaned motion, with a smooth step, so that at the clip's
//!    own rate the velocity at a key changes over that time, not in one clip frame. On the
//!    model's skeleton that time is [`KEY_BLEND_SECONDS`], the model's frame time: a fill made
//!    at 30 fps and resampled to 120 fps otherwise jumps in velocity between the key and its
//!    next clip frame, and a clip at 30 fps has no frame inside it (it is left as it is). On a
//!    [`Rig::Retargeted`] it is [`RETARGETED_KEY_BLEND_SECONDS`]: there the keys' velocity is a
//!    better guess near them than the retargeted model's.
//!
//! The shares and times below were chosen on every other window of the Bandai-Namco val split
//! (gaps 5, 15 and 30, DDIM-5) with `cargo run --release -p mib-model --example
//! cleanup_ablation`, against four targets at once: foot skate at most 1.5× the capture's, no
//! floor penetration, a boundary pop at most 1.3× the capture's, and L2Q, L2P and NPSS within
//! 3 % of the raw model's. Each share trades the pop against NPSS: the keyframes' velocity is a
//! worse guess of the motion inside the gap than the model's own.

use glam::{DQuat, DVec3};

use crate::error::{Error, Result};
use crate::fk::{
    GlobalPoses, forward_kinematics, forward_kinematics_frame_of, forward_kinematics_into,
    with_ancestors,
};
use crate::humanoid::{HumanoidMap, Role};
use crate::known::KnownFrames;
use crate::motion::Motion;
use crate::physics::{Ground, floor_height, foot_joints};
use crate::skeleton::Skeleton;

/// Time over which stage 1 hands the keyframes' velocity over to the generated motion, and over
/// which stage 4 fades in from the keyframes, seconds.
pub const VELOCITY_SECONDS: f64 = 0.2;
/// Share of the velocity mismatch at a gap's ends that stage 1 removes.
pub const VELOCITY_SHARE: f64 = 0.9;
/// Share of the rotation offsets at a gap's ends that stage 1 applies to joints other than the
/// legs' (translations get all of theirs). More raises NPSS; less leaves a larger pop.
pub const ROTATION_SHARE: f64 = 0.45;
/// Share of the rotation offsets that stage 1 applies to the legs (the upper legs and every
/// joint below them). More turns the feet away from the model's and raises NPSS.
pub const LEG_ROTATION_SHARE: f64 = 0.2;
/// Radius over which stage 2 spreads a raise before smoothing it, seconds.
pub const LIFT_DILATE_SECONDS: f64 = 1.0 / 15.0;
/// Radius of stage 4's smoothing of the body's slide correction, seconds.
pub const GLIDE_SMOOTH_SECONDS: f64 = 0.1;
/// Weight of a frame with a foot in contact, against 1 for a frame without, when stage 4 hands
/// the body's displacement back to the next keyframe.
pub const GLIDE_CONTACT_WEIGHT: f64 = 0.1;
/// Longest gap, seconds between its known frames, that stage 4 works on by default: 49 frames
/// at 30 fps, the default model's window less its two keys. A longer gap is generated in pieces
/// with its trajectory planned between the keys (mib-model), and stage 4 would carry the body
/// after the sliding stance feet and off that plan: on the val split's 90-frame gaps it raised
/// the mean joint error from 6.7 to 9.4 cm (MODEL_CARD.md, "Gaps beyond one second").
pub const GLIDE_MAX_SECONDS: f64 = 49.0 / 30.0;

/// Settings of [`clean_feet`]. The default is what `mib fill` runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeetCleanup {
    /// Stage 1: make the generated frames continue the keyframes' velocities.
    pub boundaries: bool,
    /// Stage 2: raise the trajectory joint where a foot joint is below the floor (or a joint that
    /// rests on the floor in the keyframes below the height it rests at), lower it onto a slow
    /// one a little above it.
    pub lift: bool,
    /// Stage 4: move the trajectory joint against the common slide of the feet in contact (not
    /// on a [`Rig::Retargeted`]).
    pub glide: bool,
    /// Stage 4 leaves gaps longer than this alone, seconds between their known frames
    /// ([`GLIDE_MAX_SECONDS`]; infinity: every gap).
    pub glide_max_seconds: f64,
    /// Stage 5: pin feet in contact and keep every foot joint above the floor.
    pub pin: bool,
    /// Height above the floor under which a foot joint may be in contact, cm.
    pub contact_height_cm: f64,
    /// Horizontal speed under which a low foot joint is in contact, cm/s. 120 by default: chosen
    /// on the val split (`cleanup_ablation`, every window, gaps 5 / 15 / 30, seeds 0–3) and
    /// checked on every 40th window of the train split, where against 150 it lowered L2Q and NPSS
    /// at every gap by 0.1–0.5 % with the skate still under the capture's (MODEL_CARD.md, "Ninth
    /// session").
    pub contact_speed_cm_s: f64,
    /// Time over which stage 2's height change fades in from the keyframes, seconds.
    pub fade_seconds: f64,
    /// Stage 2 lowers the body onto a slow lowest foot joint at most this far above the floor,
    /// cm (0: it only raises). A hop lower than this with slow feet is flattened.
    pub settle_cm: f64,
    /// Stage 6: blend the first and last moments of a gap from the keyframes' velocity.
    pub key_blend: bool,
    /// What the rig is to the model: stages 2 and 6 differ on a rig the fill was retargeted to.
    pub rig: Rig,
    /// Scale of stage 1's rotation shares ([`ROTATION_SHARE`], [`LEG_ROTATION_SHARE`]); 1 by
    /// default. `mib_model` multiplies it by its `HERMITE_ROTATION_SCALE` for a model whose
    /// rotations already carry the keys' angular velocity (one trained on the Hermite base), on
    /// a rig of the model's proportions.
    pub rotation_scale: f64,
}

/// Stage 5's swing clearance on the model's skeleton, cm: a foot joint not in contact is raised
/// to at least this far above the floor. On a [`Rig::Retargeted`] it is the contact height,
/// [`FeetCleanup::contact_height_cm`]: a foot joint lower than that is held or clears it. Chosen
/// on the Bandai-Namco val split (`cleanup_ablation`) and the CMU pool's train subjects
/// (`cleanup_rigs`), MODEL_CARD.md "The clean-up on other rigs": on the model's skeleton 4 cm
/// cost L2Q 2–3.5 % and NPSS 2–7 % (the toes pitched up where the capture's skim too), 2 cm
/// stays within 1 %.
pub const SWING_CLEARANCE_CM: f64 = 2.0;

/// Time over which stage 5's swing clearance spreads a raise and eases it in from the frames
/// the foot stays on, seconds.
pub const SWING_CLEARANCE_SECONDS: f64 = 0.1;

/// A toe goal this share of the foot's length nearer or farther from the ankle's goal than the
/// foot is long is followed in full; twice as far off, not at all (`toe_goal_trust`).
pub const TOE_REACH_TOLERANCE: f64 = 0.25;

/// A toe goal reached by turning the foot at most this many degrees is followed in full; one
/// that needs 1.5 times as much, not at all (`toe_goal_trust`).
pub const TOE_TURN_DEGREES: f64 = 60.0;

/// Stage 5 holds a foot joint only for contacts at least this long, seconds, or touching a
/// keyframe: a shorter touch inside a gap is the sampled foot skimming the floor in its swing,
/// and the swing clearance lifts it (on a 60 fps walk the toes flickered between held and free
/// every two or three frames, each switch a jump).
pub const MIN_HOLD_SECONDS: f64 = 0.1;

/// Time over which stage 5 brings a foot joint from rest when a hold lets it go, and to rest
/// when one catches it, seconds.
pub const HOLD_EASE_SECONDS: f64 = 0.1;

/// On the model's proportions, stage 2 lowers a body that floats over a slow foot joint (at
/// most [`FeetCleanup::settle_cm`] above the floor) for at least this long, seconds, fully onto
/// it. Chosen on the val split (`cleanup_ablation`; MODEL_CARD.md, "Sixth session"): frames
/// with both feet up fell to the capture's share at gaps 10–30 and L2P by 9–11 %, with L2Q and
/// NPSS within 0.7 %; lowering shorter floats too cost L2P 2.6 % at gap 5.
pub const SETTLE_MIN_SECONDS: f64 = 0.1;

/// A joint other than the feet's that is at most this far above the floor (cm) in a known
/// frame, and slower than [`RESTING_SPEED_CM_S`], rests on it (see [`FeetCleanup::lift`]).
pub const RESTING_HEIGHT_CM: f64 = 15.0;
/// Horizontal speed under which a low joint other than the feet's rests on the floor, cm/s.
pub const RESTING_SPEED_CM_S: f64 = 30.0;
/// Stage 2 looks for joints resting on the floor in the keyframes this close to a gap, seconds.
pub const RESTING_SECONDS: f64 = 1.0;

/// Stage 6's time on the model's skeleton, seconds: the frame time of mib's models (30 fps).
pub const KEY_BLEND_SECONDS: f64 = 1.0 / 30.0;
/// Stage 6's time on a [`Rig::Retargeted`], seconds: stage 1's hand-over time,
/// [`VELOCITY_SECONDS`]. Chosen on the CMU pool's train subjects (MODEL_CARD.md, "The clean-up
/// on other rigs"), where every measure improved from 1/30 s up to this and beyond.
pub const RETARGETED_KEY_BLEND_SECONDS: f64 = VELOCITY_SECONDS;

/// What a rig is to the model that filled it: [`clean_feet`] trusts the keyframes more, and
/// the body's height less, on a rig the fill was retargeted to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rig {
    /// The model's own skeleton, or one of its proportions: a sinking foot means a low body
    /// (stage 2 raises it until the lowest foot joint is on the floor), and stage 6 lasts
    /// [`KEY_BLEND_SECONDS`].
    Model,
    /// A rig of other proportions the fill was retargeted to: stage 2 never raises the hips
    /// above the straight line between their heights at the gap's keyframes (its one keyframe's
    /// height at a clip end), stage 4 stands aside, stage 5 lifts a foot joint not in contact
    /// to the contact height, and stage 6 lasts [`RETARGETED_KEY_BLEND_SECONDS`].
    Retargeted,
    /// Chosen by the skeleton (the default): `mib_model` takes [`Rig::Model`] on a rig of the
    /// model skeleton's proportions and [`Rig::Retargeted`] on any other. [`clean_feet`] itself
    /// takes it as [`Rig::Model`].
    #[default]
    Auto,
}

impl Default for FeetCleanup {
    fn default() -> Self {
        FeetCleanup {
            boundaries: true,
            lift: true,
            glide: true,
            glide_max_seconds: GLIDE_MAX_SECONDS,
            pin: true,
            contact_height_cm: 4.0,
            contact_speed_cm_s: 120.0,
            fade_seconds: 1.0 / 6.0,
            settle_cm: 6.0,
            key_blend: true,
            rig: Rig::Auto,
            rotation_scale: 1.0,
        }
    }
}

/// Which foot joints are held in contact at which frames (the result of [`clean_feet`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Contacts {
    /// The foot joints ([`foot_joints`] order: left foot, left toe, right foot, right toe).
    pub joints: Vec<usize>,
    /// Frames.
    pub frames: usize,
    /// Frame-major flags, `frames × joints.len()`: the joint is in contact at that frame
    /// (detected in known frames, held in generated ones).
    pub flags: Vec<bool>,
    /// Height of the floor, file units along the up direction.
    pub floor: f64,
}

impl Contacts {
    /// Whether foot joint `joint` (a skeleton joint index) is in contact at frame `frame`.
    pub fn is_contact(&self, frame: usize, joint: usize) -> bool {
        let Some(k) = self.joints.iter().position(|&j| j == joint) else {
            return false;
        };
        frame < self.frames && self.flags[frame * self.joints.len() + k]
    }
}

/// One leg's joints.
#[derive(Debug, Clone, Copy)]
struct Leg {
    upper: usize,
    lower: usize,
    foot: usize,
    toe: Option<usize>,
}

fn legs(map: &HumanoidMap) -> Result<[Leg; 2]> {
    let leg = |u: Role, l: Role, f: Role, t: Role| -> Result<Leg> {
        let get = |r: Role| {
            map.joint(r)
                .ok_or_else(|| Error::Humanoid(format!("clean-up: the skeleton has no {r} joint")))
        };
        Ok(Leg {
            upper: get(u)?,
            lower: get(l)?,
            foot: get(f)?,
            toe: map.joint(t),
        })
    };
    Ok([
        leg(
            Role::LeftUpperLeg,
            Role::LeftLowerLeg,
            Role::LeftFoot,
            Role::LeftToe,
        )?,
        leg(
            Role::RightUpperLeg,
            Role::RightLowerLeg,
            Role::RightFoot,
            Role::RightToe,
        )?,
    ])
}

/// What stages 2 to 5 work with: the rig, the frames to clean, the settings and the floor.
struct Pass<'a> {
    skeleton: &'a Skeleton,
    map: &'a HumanoidMap,
    legs: [Leg; 2],
    /// The foot joints ([`foot_joints`] order).
    feet: Vec<usize>,
    ground: &'a Ground,
    known: &'a KnownFrames,
    opts: &'a FeetCleanup,
    /// Height of the floor, file units along the up direction.
    floor: f64,
    /// The joints whose global poses the stages read (the legs, the feet, the hips, the joints
    /// resting on the floor and every joint above them), with their ancestors.
    read: Vec<usize>,
    /// Per leg, its joints with their ancestors: what the leg IK of a frame reads.
    leg_read: [Vec<usize>; 2],
}

impl Pass<'_> {
    /// `Pass::read` and `Pass::leg_read` for these legs, feet and resting joints.
    fn reads(
        skeleton: &Skeleton,
        map: &HumanoidMap,
        legs: &[Leg; 2],
        feet: &[usize],
        resting: &[Vec<(usize, f64)>],
    ) -> (Vec<usize>, [Vec<usize>; 2]) {
        let parents = skeleton.parents();
        let chain = |l: &Leg| [l.upper, l.lower, l.foot].into_iter().chain(l.toe);
        let read = with_ancestors(
            parents,
            legs.iter()
                .flat_map(chain)
                .chain(feet.iter().copied())
                .chain(map.joint(Role::Hips))
                .chain(trajectory_carrier(skeleton, map))
                .chain(resting.iter().flatten().map(|&(j, _)| j)),
        );
        let leg_read = legs.map(|l| with_ancestors(parents, chain(&l)));
        (read, leg_read)
    }

    /// Recomputes `poses` for the joints the stages read (`read`) at the generated frames of
    /// `motion`: the known frames' are those of the first forward kinematics, as no stage
    /// changes a known frame.
    fn update(&self, poses: &mut GlobalPoses, motion: &Motion) -> Result<()> {
        forward_kinematics_into(
            self.skeleton,
            motion,
            &self.read,
            self.known.generated(),
            poses,
        )
    }
}

/// Cleans the generated frames of `motion` (on `skeleton`, mapped by `map`) in place; see the
/// module documentation. Returns the contacts it found and held.
pub fn clean_feet(
    skeleton: &Skeleton,
    map: &HumanoidMap,
    ground: &Ground,
    motion: &mut Motion,
    known: &KnownFrames,
    opts: &FeetCleanup,
) -> Result<Contacts> {
    check_cleanup_input(skeleton, motion, known, opts)?;
    let frames = motion.frames();
    let legs = legs(map)?;
    let feet = foot_joints(map);
    let known_frames: Vec<usize> = (0..frames).filter(|&f| known.is_known(f)).collect();
    // Forward kinematics only where a stage reads it, and once for the known frames, which no
    // stage changes: here the floor's feet and every mapped joint (the joints that may rest on
    // the floor), with the joints above them; later the generated frames of the joints the
    // stages read (`Pass::read`, a subset of these).
    let parents = skeleton.parents();
    let mapped = Role::ALL.iter().filter_map(|&r| map.joint(r));
    let read = with_ancestors(parents, feet.iter().copied().chain(mapped));
    let mut poses = GlobalPoses::default();
    forward_kinematics_into(
        skeleton,
        motion,
        &read,
        known_frames.iter().copied(),
        &mut poses,
    )?;
    let floor = floor_height(&poses, &feet, ground, known_frames.iter().copied())
        .ok_or_else(|| Error::InvalidArgument("clean-up: no known frame".into()))?;
    let mut contacts = Contacts {
        joints: feet.clone(),
        frames,
        flags: vec![false; frames * feet.len()],
        floor,
    };
    if known.generated_count() == 0 {
        return Ok(contacts);
    }
    let fade = (opts.fade_seconds / motion.frame_time()).round() as usize;
    // The sampled rotations of the generated frames, whose signs the cleaned ones keep.
    let sampled: Vec<DQuat> = known
        .generated()
        .flat_map(|f| motion.frame_rotations(f).iter().copied())
        .collect();
    if opts.boundaries {
        let shares: Vec<f64> = rotation_shares(skeleton, &legs)
            .into_iter()
            .map(|share| share * opts.rotation_scale)
            .collect();
        continue_boundaries(motion, known, &shares);
    }
    // Stage 6 runs second: the lift, the glide and the pins work on the blended motion.
    if opts.key_blend {
        let seconds = match opts.rig {
            Rig::Retargeted => RETARGETED_KEY_BLEND_SECONDS,
            Rig::Model | Rig::Auto => KEY_BLEND_SECONDS,
        };
        blend_keys(motion, known, seconds);
    }
    let resting: Vec<Vec<(usize, f64)>> = match opts.lift {
        true => {
            let plane = FloorPlane {
                ground,
                height: floor,
            };
            resting_near_gaps(&poses, map, &feet, plane, known, motion.frame_time())
        }
        false => Vec::new(),
    };
    let (stage_read, leg_read) = Pass::reads(skeleton, map, &legs, &feet, &resting);
    let pass = Pass {
        skeleton,
        map,
        legs,
        feet,
        ground,
        known,
        opts,
        floor,
        read: stage_read,
        leg_read,
    };
    debug_assert!(pass.read.iter().all(|j| read.contains(j)));
    if opts.lift {
        lift_root(&pass, motion, &mut poses, &resting, fade);
    }
    // On a retargeted rig the feet's common slide is more often the legs' other proportions
    // than the body's: moving the body against it moved every joint away from the capture.
    if opts.glide && opts.rig != Rig::Retargeted {
        glide_root(&pass, motion, &mut poses);
    }
    if opts.pin {
        pin_feet(&pass, motion, &mut poses, &mut contacts)?;
    }
    keep_signs(motion, known, &sampled);
    Ok(contacts)
}

/// What [`clean_feet`] requires of its input: the motion, mask and skeleton agree, and the
/// settings are finite and not negative.
fn check_cleanup_input(
    skeleton: &Skeleton,
    motion: &Motion,
    known: &KnownFrames,
    opts: &FeetCleanup,
) -> Result<()> {
    let frames = motion.frames();
    if known.len() != frames || motion.joints() != skeleton.len() {
        return Err(Error::Mismatch(format!(
            "clean-up: {frames} frames of {} joints, a mask of {} frames, a skeleton of {} joints",
            motion.joints(),
            known.len(),
            skeleton.len()
        )));
    }
    if !(opts.contact_height_cm.is_finite()
        && opts.contact_speed_cm_s.is_finite()
        && opts.fade_seconds.is_finite()
        && opts.fade_seconds >= 0.0
        && opts.settle_cm.is_finite()
        && opts.settle_cm >= 0.0
        && opts.glide_max_seconds >= 0.0
        && opts.rotation_scale.is_finite()
        && opts.rotation_scale >= 0.0)
    {
        return Err(Error::InvalidArgument(format!(
            "clean-up settings {opts:?}"
        )));
    }
    Ok(())
}

/// Per gap, the joints resting on the floor in the keyframes within [`RESTING_SECONDS`] of it:
/// sitting, kneeling or lying is a state of the moment, not of the whole clip.
fn resting_near_gaps(
    poses: &GlobalPoses,
    map: &HumanoidMap,
    feet: &[usize],
    plane: FloorPlane<'_>,
    known: &KnownFrames,
    dt: f64,
) -> Vec<Vec<(usize, f64)>> {
    let frames = known.len();
    let reach = (RESTING_SECONDS / dt).round() as usize;
    known
        .gaps()
        .into_iter()
        .map(|gap| {
            let near = (gap.start.saturating_sub(reach)..gap.start)
                .chain(gap.end..(gap.end + reach).min(frames));
            resting_joints(poses, map, feet, plane, known, dt, near)
        })
        .collect()
}

/// Each generated rotation of `motion` keeps the sign of its `sampled` one (q and −q are the
/// same rotation; metrics and blending compare components).
fn keep_signs(motion: &mut Motion, known: &KnownFrames, sampled: &[DQuat]) {
    let nj = motion.joints();
    for (f, sampled) in known.generated().zip(sampled.chunks_exact(nj)) {
        for (q, s) in motion.rotations_mut()[f * nj..(f + 1) * nj]
            .iter_mut()
            .zip(sampled)
        {
            if q.dot(*s) < 0.0 {
                *q = -*q;
            }
        }
    }
}

/// Frame-major contact flags of `feet` over every frame of `poses`: less than
/// `contact_height_cm` above `floor` and slower than `contact_speed_cm_s` (central differences).
fn contact_flags(
    poses: &GlobalPoses,
    feet: &[usize],
    ground: &Ground,
    floor: f64,
    dt: f64,
    opts: &FeetCleanup,
) -> Vec<bool> {
    let frames = poses.frames();
    let nf = feet.len();
    let cm = ground.units_per_cm;
    let pos = |f: usize, j: usize| poses.frame_positions(f)[j];
    let mut detected = vec![false; frames * nf];
    for f in 0..frames {
        for (k, &j) in feet.iter().enumerate() {
            let h = (ground.height(pos(f, j)) - floor) / cm;
            let (f0, f1) = (f.saturating_sub(1), (f + 1).min(frames - 1));
            let speed = if f1 > f0 {
                ground.horizontal(pos(f1, j) - pos(f0, j)).length() / cm / ((f1 - f0) as f64 * dt)
            } else {
                0.0
            };
            detected[f * nf + k] = h < opts.contact_height_cm && speed < opts.contact_speed_cm_s;
        }
    }
    detected
}

/// The foot contacts of a whole motion as [`clean_feet`] detects them (every frame taken as
/// known, the floor the lowest foot joint of the motion), for display.
pub fn detect_contacts(
    skeleton: &Skeleton,
    map: &HumanoidMap,
    ground: &Ground,
    motion: &Motion,
    opts: &FeetCleanup,
) -> Result<Contacts> {
    let poses = forward_kinematics(skeleton, motion)?;
    let feet = foot_joints(map);
    let floor = floor_height(&poses, &feet, ground, 0..motion.frames())
        .ok_or_else(|| Error::Humanoid("the skeleton has no foot or toe joint".into()))?;
    let flags = contact_flags(&poses, &feet, ground, floor, motion.frame_time(), opts);
    Ok(Contacts {
        joints: feet,
        frames: motion.frames(),
        flags,
        floor,
    })
}

/// Rotation vector of `q` taken the short way round.
fn log(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    q.to_scaled_axis()
}

/// The rotation of `v` (axis times angle, radians), as [`DQuat::from_scaled_axis`]: below 1 rad
/// with the half angle's sine and cosine by their series in the squared angle (no square root,
/// no division, no `sin_cos`; within an ulp or two of the library's), above it by the library.
/// Stages 1 and 6 take one per generated frame and joint, and at 120 fps they were most of the
/// clean-up's time.
fn exp(v: DVec3) -> DQuat {
    let x = v.length_squared() * 0.25; // (angle / 2)²
    if x >= 0.25 {
        return DQuat::from_scaled_axis(v);
    }
    // cos(h) = Σ (−x)^k / (2k)!, sin(h) / h = Σ (−x)^k / (2k + 1)!, h = angle / 2, x = h², by
    // Horner's rule; at x < 1/4 the first term left out is below 1e-17.
    const COS: [f64; 9] = [
        1.0,
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    const SINC: [f64; 9] = [
        1.0,
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5_040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
    ];
    let horner =
        |coefficients: &[f64; 9]| coefficients.iter().rev().fold(0.0, |acc, &a| acc * x + a);
    let (c, s) = (horner(&COS), horner(&SINC));
    // sin(h) / h · h / angle = sin(h) / h / 2 per unit of v.
    let v = v * (0.5 * s);
    DQuat::from_xyzw(v.x, v.y, v.z, c)
}

/// Cubic Hermite basis from value 1, slope 0 (`h00`) and value 0, slope 1 (`h10`) at `s = 0`
/// to value and slope 0 at `s = 1`.
fn hermite(s: f64) -> (f64, f64) {
    let s = s.clamp(0.0, 1.0);
    (
        2.0 * s * s * s - 3.0 * s * s + 1.0,
        s * s * s - 2.0 * s * s + s,
    )
}

/// Stage 1: per gap and joint, an offset in the rotation's tangent space and in translation
/// that turns the gap's first generated frame into the continuation of the last two keyframes
/// (where their velocity leads) and the last generated frame into the continuation of the next
/// two, fading between the two across the gap (a cubic with flat ends); plus, near each end, a
/// short bump (over [`VELOCITY_SECONDS`]) that moves the generated frames' velocity there
/// towards the keyframes'. Rotations take [`ROTATION_SHARE`] of their offset, velocities
/// [`VELOCITY_SHARE`] of their mismatch. A side with fewer than two keyframes gets no offset
/// there.
fn continue_boundaries(motion: &mut Motion, known: &KnownFrames, rotation_shares: &[f64]) {
    let frames = motion.frames();
    let nj = motion.joints();
    let reach = ((VELOCITY_SECONDS / motion.frame_time()).round() as usize).max(2);
    for gap in known.gaps() {
        let (a, b) = (gap.start, gap.end);
        let last = b - 1;
        let left = a >= 2 && known.is_known(a - 2);
        let right = b + 1 < frames && known.is_known(b + 1);
        if !left && !right {
            continue;
        }
        let span = last - a;
        // The generated motion's own velocity at each end, over up to two frames.
        let k = span.clamp(1, 2);
        let bump_len = reach.min(span + 1);
        let bump = |t: usize| {
            let (t, n) = (t as f64, bump_len as f64);
            if t >= n {
                0.0
            } else {
                t * (1.0 - t / n).powi(2)
            }
        };
        // Per generated frame, the weights of the offsets at the two ends and of the two bumps.
        let weights: Vec<[f64; 4]> = (a..b)
            .map(|f| {
                let (h00, _) = hermite((f - a) as f64 / span.max(1) as f64);
                [h00, 1.0 - h00, bump(f - a), bump(last - f)]
            })
            .collect();
        // Per joint, the rotation and translation offsets and velocity mismatches at both ends.
        let ends = GapEnds {
            a,
            b,
            k,
            left,
            right,
        };
        let ends: Vec<([DVec3; 4], [DVec3; 4])> = (0..nj)
            .map(|j| ends.mismatches(motion, j, rotation_shares[j]))
            .collect();
        let offset = |v: &[DVec3; 4], w: &[f64; 4]| {
            if span == 0 {
                // One generated frame: halfway between the two continuations.
                let w = if left && right { 0.5 } else { 1.0 };
                return (v[0] + v[2]) * w;
            }
            v[0] * w[0] + v[2] * w[1] + v[1] * w[2] - v[3] * w[3]
        };
        // Frame by frame, joint after joint, as the motion is laid out.
        for (f, w) in (a..b).zip(&weights) {
            let r = f * nj..(f + 1) * nj;
            for (q, (rot, _)) in motion.rotations_mut()[r.clone()].iter_mut().zip(&ends) {
                let c = offset(rot, w);
                if c != DVec3::ZERO {
                    *q = renormalize(exp(c) * *q);
                }
            }
            for (t, (_, pos)) in motion.translations_mut()[r].iter_mut().zip(&ends) {
                let d = offset(pos, w);
                if d != DVec3::ZERO {
                    *t += d;
                }
            }
        }
    }
}

/// The ends of one gap as [`continue_boundaries`] reads them: generated frames `a..b`, the
/// velocity measured over `k` frames inside, and which sides have two known frames.
struct GapEnds {
    a: usize,
    b: usize,
    k: usize,
    left: bool,
    right: bool,
}

impl GapEnds {
    /// Joint `j`'s rotation and translation mismatches: offset and velocity mismatch on the
    /// left, offset and mismatch on the right, the velocities' at their partial share and the
    /// rotations' scaled by `rotation_share`.
    fn mismatches(
        &self,
        motion: &Motion,
        j: usize,
        rotation_share: f64,
    ) -> ([DVec3; 4], [DVec3; 4]) {
        let (a, b, k, left, right) = (self.a, self.b, self.k, self.left, self.right);
        let (nj, last) = (motion.joints(), b - 1);
        let span = last - a;
        let r = motion.rotations();
        let at = |f: usize| r[f * nj + j];
        // Offset and velocity mismatch on the left, offset and mismatch on the right.
        let mut rot = [DVec3::ZERO; 4];
        if left {
            let vk = at(a - 1) * at(a - 2).inverse();
            rot[0] = log(vk * at(a - 1) * at(a).inverse());
            if span > 0 {
                rot[1] = log(vk) - log(at(a + k) * at(a).inverse()) / k as f64;
            }
        }
        if right {
            let vk = at(b + 1) * at(b).inverse();
            rot[2] = log(vk.inverse() * at(b) * at(last).inverse());
            if span > 0 {
                rot[3] = log(vk) - log(at(last) * at(last - k).inverse()) / k as f64;
            }
        }
        let t = motion.translations();
        let at = |f: usize| t[f * nj + j];
        let mut pos = [DVec3::ZERO; 4];
        if left {
            pos[0] = 2.0 * at(a - 1) - at(a - 2) - at(a);
            if span > 0 {
                pos[1] = (at(a - 1) - at(a - 2)) - (at(a + k) - at(a)) / k as f64;
            }
        }
        if right {
            pos[2] = 2.0 * at(b) - at(b + 1) - at(last);
            if span > 0 {
                pos[3] = (at(b + 1) - at(b)) - (at(last) - at(last - k)) / k as f64;
            }
        }
        // Partial shares (see the constants): the sampled motion keeps part of its own
        // start and end.
        for v in [&mut rot, &mut pos] {
            v[1] *= VELOCITY_SHARE;
            v[3] *= VELOCITY_SHARE;
        }
        for r in rot.iter_mut() {
            *r *= rotation_share;
        }
        (rot, pos)
    }
}

/// `q` scaled to unit length: by one Newton step of the reciprocal square root where it is
/// within 1e-6 of unit length (the product of two unit quaternions, to rounding; as exact as
/// [`DQuat::normalize`], without its square root and division), else by `normalize`.
fn renormalize(q: DQuat) -> DQuat {
    let e = q.length_squared() - 1.0;
    if e.abs() < 1e-6 {
        q * (1.0 - 0.5 * e)
    } else {
        q.normalize()
    }
}

/// Stage 6: over the first and last `seconds` of every gap, each joint's local rotation and
/// translation blend from the continuation of the two keyframes beside it into the motion, with
/// weight `1 − smoothstep(t / seconds)` of the continuation at time `t` from the key. A side
/// with fewer than two keyframes is left alone, and so is a frame `seconds` or more from its
/// key (every frame of a clip at `1 / seconds` fps or less).
fn blend_keys(motion: &mut Motion, known: &KnownFrames, seconds: f64) {
    let frames = motion.frames();
    let nj = motion.joints();
    let dt = motion.frame_time();
    let weight = |steps: usize| {
        let u = steps as f64 * dt / seconds;
        if u >= 1.0 {
            0.0
        } else {
            1.0 - u * u * (3.0 - 2.0 * u)
        }
    };
    // Frames at most this many steps from a key get a weight above 0.
    let reach = (seconds / dt).ceil() as usize;
    for gap in known.gaps() {
        let (a, b) = (gap.start, gap.end);
        // Each side with two keyframes: the key, the keyframe beyond it, and the gap frames
        // within reach of the key with their steps from it.
        let left = (a >= 2 && known.is_known(a - 2)).then(|| (a - 1, a - 2));
        let right = (b + 1 < frames && known.is_known(b + 1)).then_some((b, b + 1));
        for (key, prev) in left.into_iter().chain(right) {
            let near: Vec<(usize, usize)> = if key < a {
                (a..b.min(a + reach)).map(|f| (f, f - key)).collect()
            } else {
                (a.max(b.saturating_sub(reach))..b)
                    .map(|f| (f, key - f))
                    .collect()
            };
            // Each joint's step between the two keyframes, carried on from the key.
            let steps_at_key: Vec<DVec3> = (0..nj)
                .map(|j| {
                    let rk = motion.rotations()[key * nj + j];
                    log(rk * motion.rotations()[prev * nj + j].inverse())
                })
                .collect();
            for (f, steps) in near {
                let w = weight(steps);
                if w <= 0.0 {
                    continue;
                }
                for (j, &step) in steps_at_key.iter().enumerate() {
                    let rk = motion.rotations()[key * nj + j];
                    let carried = (exp(step * steps as f64) * rk).normalize();
                    let i = f * nj + j;
                    let q = motion.rotations()[i];
                    let carried = if carried.dot(q) < 0.0 {
                        -carried
                    } else {
                        carried
                    };
                    // A normalised blend: within a small angle of each other, as the
                    // continuation and the motion are this near a key, it is the spherical one
                    // to within a fraction of that angle's cube, at a third of the cost.
                    motion.rotations_mut()[i] = (q * (1.0 - w) + carried * w).normalize();
                    let tk = motion.translations()[key * nj + j];
                    let tp = motion.translations()[prev * nj + j];
                    let t = motion.translations()[i];
                    motion.translations_mut()[i] = t.lerp(tk + (tk - tp) * steps as f64, w);
                }
            }
        }
    }
}

/// Stage 1's share of the rotation offset per joint: [`LEG_ROTATION_SHARE`] for the upper legs
/// and every joint below them, [`ROTATION_SHARE`] for the others.
fn rotation_shares(skeleton: &Skeleton, legs: &[Leg; 2]) -> Vec<f64> {
    let parents = skeleton.parents();
    (0..skeleton.len())
        .map(|j| {
            let mut c = Some(j);
            while let Some(x) = c {
                if legs.iter().any(|l| l.upper == x) {
                    return LEG_ROTATION_SHARE;
                }
                c = parents[x];
            }
            ROTATION_SHARE
        })
        .collect()
}

/// The joint that carries the trajectory: the hips or the nearest joint above with position
/// channels.
fn trajectory_carrier(skeleton: &Skeleton, map: &HumanoidMap) -> Option<usize> {
    let mut c = map.joint(Role::Hips);
    while let Some(j) = c {
        if skeleton.channels()[j].iter().any(|ch| !ch.is_rotation()) {
            return Some(j);
        }
        c = skeleton.parents()[j];
    }
    None
}

/// The floor a stage works against: the clip's up direction and units, and the floor's height
/// along it (file units).
#[derive(Debug, Clone, Copy)]
struct FloorPlane<'a> {
    ground: &'a Ground,
    height: f64,
}

/// The mapped joints other than the feet's that rest on the floor in the known ones of `near`
/// (a body sitting, kneeling or lying, a hand on the ground): at most [`RESTING_HEIGHT_CM`] above
/// it, or below it, and slower than [`RESTING_SPEED_CM_S`]. Each comes with the lowest height it
/// rests at, which stage 2 keeps it from going below.
fn resting_joints(
    poses: &GlobalPoses,
    map: &HumanoidMap,
    feet: &[usize],
    floor: FloorPlane<'_>,
    known: &KnownFrames,
    dt: f64,
    near: impl Iterator<Item = usize> + Clone,
) -> Vec<(usize, f64)> {
    let (ground, floor) = (floor.ground, floor.height);
    let frames = poses.frames();
    let cm = ground.units_per_cm;
    let mut out = Vec::new();
    for role in Role::ALL {
        let Some(j) = map.joint(role) else { continue };
        if feet.contains(&j) || out.iter().any(|&(k, _)| k == j) {
            continue;
        }
        let mut level = f64::INFINITY;
        for f in near.clone().filter(|&f| known.is_known(f)) {
            let h = ground.height(poses.frame_positions(f)[j]);
            if h - floor > RESTING_HEIGHT_CM * cm {
                continue;
            }
            // Its speed over the known frames beside it (none: not resting).
            let (f0, f1) = (
                if f > 0 && known.is_known(f - 1) {
                    f - 1
                } else {
                    f
                },
                if f + 1 < frames && known.is_known(f + 1) {
                    f + 1
                } else {
                    f
                },
            );
            if f1 == f0 {
                continue;
            }
            let step = ground
                .horizontal(poses.frame_positions(f1)[j] - poses.frame_positions(f0)[j])
                .length()
                / (f1 - f0) as f64;
            if step < RESTING_SPEED_CM_S * cm * dt {
                level = level.min(h);
            }
        }
        if level.is_finite() {
            out.push((j, level));
        }
    }
    out
}

/// Moves the trajectory joint `carrier` of frame `f` by `world` (a world-space displacement),
/// through its parent's rotation in `poses`.
fn shift_carrier(
    skeleton: &Skeleton,
    poses: &GlobalPoses,
    motion: &mut Motion,
    carrier: usize,
    f: usize,
    world: DVec3,
) {
    let parent_rot = skeleton.parents()[carrier]
        .map(|p| poses.frame_rotations(f)[p])
        .unwrap_or(DQuat::IDENTITY);
    let nj = motion.joints();
    motion.translations_mut()[f * nj + carrier] += parent_rot.inverse() * world;
}

/// Stage 2: raise the trajectory where a foot joint is below the floor, or a `resting` joint
/// below the height it rests at, until the lowest one (against its floor) reaches it, and lower
/// it where that joint is slow (under [`FeetCleanup::contact_speed_cm_s`]) and at most
/// [`FeetCleanup::settle_cm`] above it, onto it: raises dilated over [`LIFT_DILATE_SECONDS`],
/// then averaged over `fade` frames, and
/// faded in over as many from the keyframes on either side.
fn lift_root(
    pass: &Pass,
    motion: &mut Motion,
    poses: &mut GlobalPoses,
    resting: &[Vec<(usize, f64)>],
    fade: usize,
) {
    let Some(carrier) = trajectory_carrier(pass.skeleton, pass.map) else {
        return;
    };
    if pass.update(poses, motion).is_err() {
        return;
    }
    let dt = motion.frame_time();
    let lift = Lift {
        pass,
        poses,
        frames: motion.frames(),
        dt,
        cm: pass.ground.units_per_cm,
        r: fade.max(1),
        dilate: (LIFT_DILATE_SECONDS / dt).round() as usize,
        carrier,
    };
    for (gap, resting) in pass.known.gaps().into_iter().zip(resting) {
        lift.gap(gap, resting, motion);
    }
}

/// What stage 2's lift of one clean-up reads.
struct Lift<'a> {
    pass: &'a Pass<'a>,
    poses: &'a GlobalPoses,
    frames: usize,
    dt: f64,
    cm: f64,
    /// The averaging radius, frames (the fade, at least 1).
    r: usize,
    /// Frames a raise is dilated over.
    dilate: usize,
    /// The joint that carries the trajectory.
    carrier: usize,
}

impl Lift<'_> {
    /// The joint nearest its floor at frame `f`, and how far above it: a foot joint over the
    /// floor, or a joint resting on it in the keyframes over the height it rested at.
    fn nearest(&self, f: usize, resting: &[(usize, f64)]) -> (f64, usize) {
        let (legs, ground, floor) = (&self.pass.legs, self.pass.ground, self.pass.floor);
        let p = self.poses.frame_positions(f);
        let (mut above, mut joint) = (f64::INFINITY, legs[0].foot);
        let feet = legs
            .iter()
            .flat_map(|leg| std::iter::once(leg.foot).chain(leg.toe))
            .map(|j| (j, floor));
        for (j, level) in feet.chain(resting.iter().copied()) {
            let h = ground.height(p[j]) - level;
            if h < above {
                (above, joint) = (h, j);
            }
        }
        (above, joint)
    }

    /// Signed height change frame `f` needs: up until the lowest foot joint is on the floor, or
    /// down onto it when it is slow and at most `settle_cm` above the floor.
    fn need(&self, f: usize, resting: &[(usize, f64)]) -> f64 {
        let (ground, opts, cm) = (self.pass.ground, self.pass.opts, self.cm);
        let (above, joint) = self.nearest(f, resting);
        if above < 0.0 {
            return -above;
        }
        if above == 0.0 || above > opts.settle_cm * cm || f == 0 || f + 1 >= self.frames {
            return 0.0;
        }
        let (p0, p1) = (
            self.poses.frame_positions(f - 1),
            self.poses.frame_positions(f + 1),
        );
        let speed = ground.horizontal(p1[joint] - p0[joint]).length() / cm / (2.0 * self.dt);
        if speed < opts.contact_speed_cm_s {
            -above
        } else {
            0.0
        }
    }

    /// The hips' height at frame `f` (0 without hips).
    fn hips_height(&self, f: usize) -> f64 {
        self.pass.map.joint(Role::Hips).map_or(0.0, |h| {
            self.pass.ground.height(self.poses.frame_positions(f)[h])
        })
    }

    /// The hips' height on its straight line between the keyframes of `gap`, at frame `f`.
    fn keys_line(&self, gap: &std::ops::Range<usize>, f: usize) -> Option<f64> {
        self.pass.map.joint(Role::Hips)?;
        let (a, b) = (gap.start, gap.end);
        match (a > 0, b < self.frames) {
            (true, true) => {
                let s = (f + 1 - a) as f64 / (b + 1 - a) as f64;
                Some(self.hips_height(a - 1) * (1.0 - s) + self.hips_height(b) * s)
            }
            (true, false) => Some(self.hips_height(a - 1)),
            (false, true) => Some(self.hips_height(b)),
            (false, false) => None,
        }
    }

    /// Lifts (or settles) the body over the frames of `gap`.
    fn gap(&self, gap: std::ops::Range<usize>, resting: &[(usize, f64)], motion: &mut Motion) {
        let (opts, ground, r) = (self.pass.opts, self.pass.ground, self.r);
        let (a, b, frames) = (gap.start, gap.end, self.frames);
        let need: Vec<f64> = (a..b).map(|f| self.need(f, resting)).collect();
        if need.iter().all(|&n| n == 0.0) {
            return;
        }
        // Raises dilated over `dilate` frames, then averaged over `r`: at least the raise,
        // smooth in time. On a retargeted rig a lowering stays as it is where no raise is near
        // and goes through the same average; on the model's proportions it is `settled`.
        let n = need.len();
        let settle = opts.rig != Rig::Retargeted;
        let dilated: Vec<f64> = (0..n)
            .map(|i| {
                let start = if settle { 0.0 } else { need[i].min(0.0) };
                need[i.saturating_sub(self.dilate)..(i + self.dilate + 1).min(n)]
                    .iter()
                    .fold(start, |m: f64, &v| m.max(v))
            })
            .collect();
        let settled = if settle {
            let room: Vec<f64> = (a..b)
                .map(|f| self.nearest(f, resting).0.max(0.0))
                .collect();
            settle_floats(
                &need,
                &room,
                r,
                (SETTLE_MIN_SECONDS / self.dt).round() as usize,
            )
        } else {
            vec![0.0; n]
        };
        for (i, f) in (a..b).enumerate() {
            let w = &dilated[i.saturating_sub(r)..(i + r + 1).min(n)];
            let mut lift = w.iter().sum::<f64>() / w.len() as f64 + settled[i];
            // Faded in from the keyframes on either side (none at a clip end).
            let from_left = if a > 0 { i + 1 } else { usize::MAX };
            let from_right = if b < frames { n - i } else { usize::MAX };
            let edge = from_left.min(from_right);
            if edge <= r {
                let (h0, _) = hermite(edge as f64 / (r + 1) as f64);
                lift *= 1.0 - h0;
            }
            if lift > 0.0
                && opts.rig == Rig::Retargeted
                && let Some(line) = self.keys_line(&gap, f)
            {
                lift = lift.min((line - self.hips_height(f)).max(0.0));
            }
            if lift == 0.0 {
                continue;
            }
            shift_carrier(
                self.pass.skeleton,
                self.poses,
                motion,
                self.carrier,
                f,
                ground.up * lift,
            );
        }
    }
}

/// Stage 2's settling on the model's proportions: the lower envelope of the lowerings `need`
/// asks for (its negative values) over stretches of at least `min_run` frames, each spread over
/// `r` frames on either side with a smooth step, and never more at a frame than its `room` (how
/// far its nearest joint is above its floor). A body that floats over a slow foot for that long
/// comes down onto it, and its neighbours follow smoothly without going below the floor; a
/// shorter float (a hop, or one frame's noise) is left alone.
fn settle_floats(need: &[f64], room: &[f64], r: usize, min_run: usize) -> Vec<f64> {
    let n = need.len();
    let mut lowering = vec![0.0; n];
    let mut i0 = 0;
    while i0 < n {
        if need[i0] >= 0.0 {
            i0 += 1;
            continue;
        }
        let mut i1 = i0;
        while i1 < n && need[i1] < 0.0 {
            i1 += 1;
        }
        if i1 - i0 >= min_run {
            lowering[i0..i1].copy_from_slice(&need[i0..i1]);
        }
        i0 = i1;
    }
    (0..n)
        .map(|i| {
            (i.saturating_sub(r)..(i + r + 1).min(n))
                .map(|m| {
                    let x = m.abs_diff(i) as f64 / (r + 1) as f64;
                    lowering[m] * (1.0 - x * x * (3.0 - 2.0 * x))
                })
                .fold(0.0, f64::min)
                .max(-room[i])
        })
        .collect()
}

/// Stage 4: move the trajectory joint along the floor against the mean slide of the foot joints
/// in contact, so that the body, not the legs, takes up a slide the stance feet share. The
/// correction of each frame's velocity is smoothed over [`GLIDE_SMOOTH_SECONDS`] and faded in
/// over [`VELOCITY_SECONDS`] from the keyframes; what it moves the body by is handed back before
/// the next keyframe, mostly over frames without a contact ([`GLIDE_CONTACT_WEIGHT`]). A gap at
/// the clip's start (no keyframe before it) is left to stage 5, and so is a gap longer than
/// [`FeetCleanup::glide_max_seconds`].
fn glide_root(pass: &Pass, motion: &mut Motion, poses: &mut GlobalPoses) {
    let (skeleton, map, feet, ground) = (pass.skeleton, pass.map, &pass.feet[..], pass.ground);
    let (known, floor, opts) = (pass.known, pass.floor, pass.opts);
    let Some(carrier) = trajectory_carrier(skeleton, map) else {
        return;
    };
    if pass.update(poses, motion).is_err() {
        return;
    }
    let poses = &*poses;
    let frames = motion.frames();
    let nf = feet.len();
    let dt = motion.frame_time();
    let radius = (GLIDE_SMOOTH_SECONDS / dt).round() as usize;
    let reach = ((VELOCITY_SECONDS / dt).round() as usize).max(1);
    let detected = contact_flags(poses, feet, ground, floor, dt, opts);
    let pos = |f: usize, j: usize| ground.horizontal(poses.frame_positions(f)[j]);
    for gap in known.gaps() {
        let (a, b) = (gap.start, gap.end);
        if a == 0 {
            continue;
        }
        let n = b - a;
        if (n + 1) as f64 * dt > opts.glide_max_seconds + 1e-9 {
            continue;
        }
        let open_end = b == frames;
        // Per generated frame: the velocity correction (against the mean step of the foot
        // joints in contact at this frame and the one before) and its weight in the hand-back.
        let mut correction = vec![DVec3::ZERO; n];
        let mut weight = vec![1.0; n];
        for (i, f) in (a..b).enumerate() {
            let (mut step, mut count) = (DVec3::ZERO, 0);
            for (k, &j) in feet.iter().enumerate() {
                if detected[f * nf + k] && detected[(f - 1) * nf + k] {
                    step += pos(f, j) - pos(f - 1, j);
                    count += 1;
                }
            }
            if count > 0 {
                correction[i] = -step / count as f64;
                weight[i] = GLIDE_CONTACT_WEIGHT;
            }
        }
        // A triangular average over `radius` frames on either side.
        let smooth = |i: usize| -> (DVec3, f64) {
            let (mut v, mut w, mut total) = (DVec3::ZERO, 0.0, 0.0);
            for m in i.saturating_sub(radius)..(i + radius + 1).min(n) {
                let t = (radius + 1 - m.abs_diff(i)) as f64;
                v += correction[m] * t;
                w += weight[m] * t;
                total += t;
            }
            (v / total, w / total)
        };
        // Zero at the keyframes, one from `reach` frames inside the gap.
        let edge = |i: usize| {
            let left = hermite((i + 1) as f64 / (reach + 1) as f64).0;
            let right = if open_end {
                0.0
            } else {
                hermite((n - i) as f64 / (reach + 1) as f64).0
            };
            (1.0 - left).min(1.0 - right)
        };
        let (velocity, back): (Vec<DVec3>, Vec<f64>) = (0..n)
            .map(|i| {
                let (v, w) = smooth(i);
                (v * edge(i), w * edge(i))
            })
            .unzip();
        let moved: DVec3 = velocity.iter().sum();
        let back_total: f64 = back.iter().sum();
        let mut offset = DVec3::ZERO;
        for (i, f) in (a..b).enumerate() {
            offset += velocity[i];
            if !open_end && back_total > 0.0 {
                offset -= moved * (back[i] / back_total);
            }
            shift_carrier(skeleton, poses, motion, carrier, f, offset);
        }
    }
}

/// Stage 5: contacts, pins and leg IK.
fn pin_feet(
    pass: &Pass,
    motion: &mut Motion,
    poses: &mut GlobalPoses,
    contacts: &mut Contacts,
) -> Result<()> {
    pass.update(poses, motion)?;
    let poses = &*poses;
    let dt = motion.frame_time();
    let floor = contacts.floor;
    let retargeted = pass.opts.rig == Rig::Retargeted;
    let planner = PinPlanner {
        pass,
        poses,
        floor,
        retargeted,
        // On a retargeted rig a touch shorter than MIN_HOLD_SECONDS inside a gap is a foot
        // skimming the floor, not a step: it is let go of, and the swing clearance lifts it;
        // and a toe hold the ankle has left behind ends (the module's stage 5).
        min_hold: match retargeted {
            true => (MIN_HOLD_SECONDS / dt).round() as usize,
            false => 0,
        },
        holds: Holds {
            known: pass.known,
            nf: pass.feet.len(),
            frames: motion.frames(),
            ease: ((HOLD_EASE_SECONDS / dt).round() as usize).max(1),
        },
    };
    let pins = planner.plan(
        contact_flags(poses, &pass.feet, pass.ground, floor, dt, pass.opts),
        contacts,
    );
    let raise = swing_clearance(pass, poses, floor, dt, &pins.detected);
    let ik = LegIk {
        pass,
        poses,
        pins: &pins,
        raise: &raise,
        floor,
        retargeted,
        eps: 1e-6 * pass.ground.units_per_cm,
    };
    ik.run(motion);
    Ok(())
}

/// Where stage 5 puts the feet: per frame and foot joint (frame-major over [`Pass::feet`]),
/// whether the joint is held, and the horizontal offset from where the sampled foot joint is
/// to where it goes. Held frames get the offset to their pin; a free run between two anchors
/// (held frames, or the known frames on either side of the gap, whose offset is zero) carries
/// the offset from one anchor to the next with a smooth step, so that a foot let go of catches
/// up with the sampled motion over its whole swing, not in a few frames.
struct Pins {
    detected: Vec<bool>,
    offset: Vec<DVec3>,
}

/// What planning the [`Pins`] of one clean-up reads.
struct PinPlanner<'a> {
    pass: &'a Pass<'a>,
    poses: &'a GlobalPoses,
    floor: f64,
    retargeted: bool,
    /// Held runs shorter than this inside a gap are let go of (0: none).
    min_hold: usize,
    holds: Holds<'a>,
}

impl PinPlanner<'_> {
    fn pos(&self, f: usize, j: usize) -> DVec3 {
        self.poses.frame_positions(f)[j]
    }

    /// Where foot joint `k` is at frame `f`, on the floor's plane.
    fn here(&self, f: usize, k: usize) -> DVec3 {
        self.pass.ground.horizontal(self.pos(f, self.pass.feet[k]))
    }

    /// The pins from the `detected` contacts; the generated frames' holds go into
    /// `contacts.flags`, and the known frames' flags are the detected ones.
    fn plan(&self, mut detected: Vec<bool>, contacts: &mut Contacts) -> Pins {
        let (known, nf) = (self.pass.known, self.pass.feet.len());
        for gap in known.gaps() {
            for k in 0..nf {
                drop_short_holds(&mut detected, gap.clone(), k, nf, self.min_hold);
            }
        }
        let mut pins = Pins {
            detected,
            offset: vec![DVec3::ZERO; self.holds.frames * nf],
        };
        for gap in known.gaps() {
            for k in 0..nf {
                self.offsets(gap.clone(), k, &mut pins, &mut contacts.flags);
            }
            if self.retargeted {
                for leg in &self.pass.legs {
                    self.release_stale_toe(leg, gap.clone(), &mut pins, &mut contacts.flags);
                }
            }
        }
        for f in (0..self.holds.frames).filter(|&f| known.is_known(f)) {
            for k in 0..nf {
                contacts.flags[f * nf + k] = pins.detected[f * nf + k];
            }
        }
        pins
    }

    /// [`Holds::offsets`] of foot joint `k` on `gap`.
    fn offsets(&self, gap: std::ops::Range<usize>, k: usize, pins: &mut Pins, flags: &mut [bool]) {
        let here = |f: usize, k: usize| self.here(f, k);
        self.holds
            .offsets(gap, k, &here, &pins.detected, &mut pins.offset, flags);
    }

    /// A toe held where the ankle's goal has gone on past a foot's reach is a toe dragged over
    /// the floor, not one standing on it: its hold ends there, and the toe clears the floor as
    /// in a swing.
    fn release_stale_toe(
        &self,
        leg: &Leg,
        gap: std::ops::Range<usize>,
        pins: &mut Pins,
        flags: &mut [bool],
    ) {
        let (feet, ground, nf) = (&self.pass.feet, self.pass.ground, self.pass.feet.len());
        let (Some(t), Some(ka)) = (leg.toe, feet.iter().position(|&x| x == leg.foot)) else {
            return;
        };
        let Some(kt) = feet.iter().position(|&x| x == t) else {
            return;
        };
        let mut released = false;
        for f in gap.clone() {
            if !pins.detected[f * nf + kt] {
                continue;
            }
            let len = self.pos(f, t).distance(self.pos(f, leg.foot));
            let ankle = self.pos(f, leg.foot) + pins.offset[f * nf + ka];
            let toe = self.pos(f, t) + pins.offset[f * nf + kt];
            let toe = toe + ground.up * (self.floor - ground.height(toe)).max(0.0);
            if toe.distance(ankle) > len * (1.0 + TOE_REACH_TOLERANCE) {
                pins.detected[f * nf + kt] = false;
                released = true;
            }
        }
        if released {
            // What is left of a hold cut short is a touch like any other.
            drop_short_holds(&mut pins.detected, gap.clone(), kt, nf, self.min_hold);
            for f in gap.clone() {
                flags[f * nf + kt] = false;
            }
            self.offsets(gap, kt, pins, flags);
        }
    }
}

/// Stage 5's leg IK: each generated frame's legs put on their pins, with their swing clearance.
struct LegIk<'a> {
    pass: &'a Pass<'a>,
    poses: &'a GlobalPoses,
    pins: &'a Pins,
    /// Per frame and foot joint, how far the swing clearance lifts it.
    raise: &'a [f64],
    floor: f64,
    retargeted: bool,
    /// Moves shorter than this are none.
    eps: f64,
}

/// One leg at one frame: its global poses as the IK changes them, and the frame's local
/// translations, which the IK leaves as they are.
struct LegFrame<'a> {
    f: usize,
    leg: &'a Leg,
    read: &'a [usize],
    g_rot: &'a mut [DQuat],
    g_pos: &'a mut [DVec3],
    trans: &'a [DVec3],
}

impl LegIk<'_> {
    fn run(&self, motion: &mut Motion) {
        let nj = motion.joints();
        let mut g_rot = vec![DQuat::IDENTITY; nj];
        let mut g_pos = vec![DVec3::ZERO; nj];
        let mut trans = Vec::with_capacity(nj);
        for f in self.pass.known.generated() {
            for (leg, read) in self.pass.legs.iter().zip(&self.pass.leg_read) {
                // The leg's global poses before its IK: the other leg's IK changed none of them.
                for &j in read {
                    g_rot[j] = self.poses.frame_rotations(f)[j];
                    g_pos[j] = self.poses.frame_positions(f)[j];
                }
                trans.clear();
                trans.extend_from_slice(&motion.translations()[f * nj..(f + 1) * nj]);
                let frame = LegFrame {
                    f,
                    leg,
                    read,
                    g_rot: &mut g_rot,
                    g_pos: &mut g_pos,
                    trans: &trans,
                };
                self.pin_leg(frame, &mut motion.rotations_mut()[f * nj..(f + 1) * nj]);
            }
        }
    }

    /// Foot joint `j`'s index in [`Pass::feet`].
    fn foot_index(&self, j: usize) -> Option<usize> {
        self.pass.feet.iter().position(|&x| x == j)
    }

    /// How far the swing clearance lifts joint `j` at frame `f` (0 for a joint that is not a
    /// foot joint).
    fn lift(&self, f: usize, j: usize) -> f64 {
        let nf = self.pass.feet.len();
        self.foot_index(j).map_or(0.0, |k| self.raise[f * nf + k])
    }

    fn held(&self, f: usize, j: usize) -> bool {
        let nf = self.pass.feet.len();
        self.foot_index(j)
            .is_some_and(|k| self.pins.detected[f * nf + k])
    }

    /// Where joint `j` at `p` goes at frame `f`: its pin's offset, the swing clearance (the
    /// ankle's; the toe's is reached by pitching the foot), never below the floor.
    fn goal(&self, f: usize, leg: &Leg, j: usize, p: DVec3) -> DVec3 {
        let (ground, nf) = (self.pass.ground, self.pass.feet.len());
        let mut t = p;
        if let Some(k) = self.foot_index(j) {
            t += self.pins.offset[f * nf + k];
        }
        if Some(j) != leg.toe {
            t += ground.up * self.lift(f, j);
        }
        let h = ground.height(t);
        if h < self.floor {
            t += ground.up * (self.floor - h);
        }
        t
    }

    /// The IK of one leg at one frame, on the frame's local rotations `rot`.
    fn pin_leg(&self, frame: LegFrame<'_>, rot: &mut [DQuat]) {
        let LegFrame {
            f,
            leg,
            read,
            g_rot,
            g_pos,
            trans,
        } = frame;
        let (ground, floor, eps) = (self.pass.ground, self.floor, self.eps);
        let parents = self.pass.skeleton.parents();
        let ankle = g_pos[leg.foot];
        let mut ankle_goal = self.goal(f, leg, leg.foot, g_pos[leg.foot]);
        let toe = leg.toe.map(|t| (g_pos[t], self.goal(f, leg, t, g_pos[t])));
        // A toe held while its ankle is free: the ankle goes a foot's length from the toe's
        // pin (it is at most TOE_REACH_TOLERANCE of that off, or the hold was released), so
        // that the toe stands where it is held and the foot turns about it.
        if let (Some(t), Some((p, q))) = (leg.toe, toe)
            && self.retargeted
            && self.held(f, t)
            && !self.held(f, leg.foot)
        {
            let len = p.distance(ankle);
            let along = (ankle_goal - q).normalize_or_zero();
            if along != DVec3::ZERO {
                ankle_goal = q + along * len;
                let h = ground.height(ankle_goal);
                if h < floor {
                    ankle_goal += ground.up * (floor - h);
                }
            }
        }
        let moved_ankle = ankle_goal.distance(ankle) > eps;
        let moved_toe = toe.is_some_and(|(p, q)| p.distance(q) > eps);
        // The toe's clearance: at least this high.
        let toe_lift = leg
            .toe
            .map(|t| (t, ground.height(g_pos[t]) + self.lift(f, t)))
            .filter(|&(t, _)| self.lift(f, t) > 0.0);
        if !moved_ankle && !moved_toe && toe_lift.is_none() {
            return;
        }
        let foot_rot = g_rot[leg.foot];
        let (ankle_target, foot_target) = match toe {
            Some((p, q)) if moved_toe && !moved_ankle => (ankle + (q - p), foot_rot),
            Some((p, q)) if moved_toe => (
                ankle_goal,
                self.toe_turn(ankle, ankle_goal, p, q) * foot_rot,
            ),
            _ => (ankle_goal, foot_rot),
        };
        two_bone_ik(parents, rot, g_rot, g_pos, leg, ankle_target, ground);
        forward_kinematics_frame_of(parents, read, rot, trans, g_rot, g_pos);
        let parent = parents[leg.foot]
            .map(|p| g_rot[p])
            .unwrap_or(DQuat::IDENTITY);
        rot[leg.foot] = (parent.inverse() * foot_target).normalize();
        // The toe at least as high as its clearance, and never below the floor (a toe goal
        // faded out by `toe_goal_trust` leaves the toe where the foot's turn puts it).
        let Some(t) = leg.toe else {
            return;
        };
        let height = toe_lift.map_or(floor, |(_, h)| h.max(floor));
        // The foot pitched about the ankle, its heading kept, until the toe is as high.
        forward_kinematics_frame_of(parents, read, rot, trans, g_rot, g_pos);
        let (ankle, toe) = (g_pos[leg.foot], g_pos[t]);
        let (len, rise) = (toe.distance(ankle), height - ground.height(ankle));
        let flat = ground.horizontal(toe - ankle).normalize_or_zero();
        if ground.height(toe) < height && rise.abs() < len && flat != DVec3::ZERO {
            let to = ground.up * rise + flat * (len * len - rise * rise).sqrt();
            let arc =
                DQuat::from_rotation_arc((toe - ankle).normalize_or_zero(), to.normalize_or_zero());
            rot[leg.foot] = (parent.inverse() * arc * g_rot[leg.foot]).normalize();
        }
    }

    /// The foot's turn that points its toe (at `p`, the ankle at `ankle`) toward the toe's goal
    /// `q` from the ankle's goal, at the foot's length and no lower than the floor; faded out
    /// where the goal is out of the foot's reach ([`toe_goal_trust`]).
    fn toe_turn(&self, ankle: DVec3, ankle_goal: DVec3, p: DVec3, q: DVec3) -> DQuat {
        let (ground, floor) = (self.pass.ground, self.floor);
        let len = p.distance(ankle);
        let mut toe_at = ankle_goal + (q - ankle_goal).normalize_or_zero() * len;
        let rise = floor - ground.height(ankle_goal);
        if ground.height(toe_at) < floor && rise.abs() < len {
            let flat = ground.horizontal(q - ankle_goal).normalize_or_zero();
            toe_at = ankle_goal + ground.up * rise + flat * (len * len - rise * rise).sqrt();
        }
        let arc = DQuat::from_rotation_arc(
            (p - ankle).normalize_or_zero(),
            (toe_at - ankle_goal).normalize_or_zero(),
        );
        match toe_goal_trust(q.distance(ankle_goal) / len.max(self.eps), arc) {
            1.0 => arc,
            0.0 => DQuat::IDENTITY,
            trust => DQuat::IDENTITY.slerp(arc, trust),
        }
    }
}

/// Within `gap`, foot joint `k`'s held runs (frame-major flags over `nf` foot joints) of fewer
/// than `min_hold` frames that touch neither end of the gap become free.
fn drop_short_holds(
    detected: &mut [bool],
    gap: std::ops::Range<usize>,
    k: usize,
    nf: usize,
    min_hold: usize,
) {
    let mut f = gap.start;
    while f < gap.end {
        if !detected[f * nf + k] {
            f += 1;
            continue;
        }
        let start = f;
        while f < gap.end && detected[f * nf + k] {
            f += 1;
        }
        if start > gap.start && f < gap.end && f - start < min_hold {
            for g in start..f {
                detected[g * nf + k] = false;
            }
        }
    }
}

/// Stage 5's holds of one gap: where each foot joint goes, as a horizontal offset from where the
/// sampled one is.
struct Holds<'a> {
    known: &'a KnownFrames,
    /// Foot joints.
    nf: usize,
    frames: usize,
    /// Frames over which a foot leaves a hold from rest and comes to rest at one.
    ease: usize,
}

impl Holds<'_> {
    /// Fills `offset` (frame-major over foot joints) for foot joint `k` on the frames of `gap`,
    /// and marks its held frames in `flags`. `here(f, k)` is the sampled joint's horizontal
    /// position. Held frames (`detected`) get the offset to their pin: the keyframe's position
    /// when the contact touches a keyframe (blended between the two when it touches both), else
    /// its mean position. A free run between two anchors (held frames, or the known frames on
    /// either side of the gap, whose offset is zero) carries the offset from one anchor to the
    /// next with a smooth step, so that a foot let go of catches up with the sampled motion
    /// over its whole swing, not in a few frames.
    fn offsets(
        &self,
        gap: std::ops::Range<usize>,
        k: usize,
        here: &dyn Fn(usize, usize) -> DVec3,
        detected: &[bool],
        offset: &mut [DVec3],
        flags: &mut [bool],
    ) {
        let (a, b, nf, frames) = (gap.start, gap.end, self.nf, self.frames);
        let here = |f: usize| here(f, k);
        // Anchors: (frame, offset) in frame order; the known frames around the gap first and
        // last (where they exist).
        let mut anchors: Vec<(usize, DVec3)> = Vec::new();
        if a > 0 {
            anchors.push((a - 1, DVec3::ZERO));
        }
        let mut f = a;
        while f < b {
            if !detected[f * nf + k] {
                f += 1;
                continue;
            }
            let start = f;
            while f < b && detected[f * nf + k] {
                f += 1;
            }
            let end = f; // exclusive
            let before = (start == a && a > 0 && detected[(a - 1) * nf + k]).then(|| here(a - 1));
            let after = (end == b && b < frames && detected[b * nf + k]).then(|| here(b));
            let mean = (start..end).map(here).sum::<DVec3>() / (end - start) as f64;
            let pin = |g: usize| match (before, after) {
                (Some(p), Some(q)) => p.lerp(q, (g + 1 - a) as f64 / (b + 1 - a) as f64),
                (Some(p), None) => p,
                (None, Some(q)) => q,
                (None, None) => mean,
            };
            for g in start..end {
                offset[g * nf + k] = pin(g) - here(g);
                flags[g * nf + k] = true;
            }
            anchors.push((start, offset[start * nf + k]));
            if end - 1 > start {
                anchors.push((end - 1, offset[(end - 1) * nf + k]));
            }
        }
        if b < frames {
            anchors.push((b, DVec3::ZERO));
        }
        let held = |g: usize| !self.known.is_known(g) && detected[g * nf + k];
        for w in anchors.windows(2) {
            let ((f0, o0), (f1, o1)) = (w[0], w[1]);
            // A foot let go of by a hold leaves it from rest, and one caught by a hold comes to
            // rest: the sampled step there is taken back over `ease` frames.
            let ease = self.ease.min(f1 - f0);
            let leave = held(f0).then(|| here(f0 + 1) - here(f0));
            let land = held(f1).then(|| here(f1) - here(f1 - 1));
            for g in f0 + 1..f1 {
                if detected[g * nf + k] {
                    continue;
                }
                let (h0, _) = hermite((g - f0) as f64 / (f1 - f0) as f64);
                let mut o = o0 * h0 + o1 * (1.0 - h0);
                if let Some(v) = leave {
                    o -= v * ease_bump(g - f0, ease);
                }
                if let Some(v) = land {
                    o += v * ease_bump(f1 - g, ease);
                }
                offset[g * nf + k] = o;
            }
        }
        // A free run at a clip end (no known frame beyond it) keeps the offset of its anchor.
        if let (Some(&(f0, o0)), true) = (anchors.last(), b == frames) {
            for g in f0 + 1..b {
                offset[g * nf + k] = o0;
            }
        }
        if let (Some(&(f1, o1)), true) = (anchors.first(), a == 0) {
            for g in a..f1 {
                offset[g * nf + k] = o1;
            }
        }
    }
}

/// How far the foot turns toward a toe goal, 0 to 1, from the goal's distance to the ankle's
/// goal as a share of the foot's length (`reach`) and the turn it asks for (`arc`). A toe held
/// where the ankle's goal cannot be a foot's length from it (the ankle has gone on past a toe
/// hold) or that only a turn past [`TOE_TURN_DEGREES`] reaches is a stale hold: following it
/// would spin the foot about the ankle (seen: 170° on a 120 fps walk). The trust fades out
/// between [`TOE_REACH_TOLERANCE`] and twice it off the foot's length, and between the turn
/// limit and 1.5 times it, so that it changes smoothly from frame to frame.
fn toe_goal_trust(reach: f64, arc: DQuat) -> f64 {
    let fade = |x: f64, start: f64, end: f64| ((end - x) / (end - start)).clamp(0.0, 1.0);
    let off = (reach - 1.0).abs();
    let by_reach = fade(off, TOE_REACH_TOLERANCE, 2.0 * TOE_REACH_TOLERANCE);
    // A turn within the limit (|w| at least the cosine of half of it) needs no angle.
    if by_reach == 0.0 || arc.w.abs() >= (TOE_TURN_DEGREES.to_radians() * 0.5).cos() {
        return by_reach;
    }
    let turn = arc.angle_between(DQuat::IDENTITY).to_degrees();
    by_reach * fade(turn, TOE_TURN_DEGREES, 1.5 * TOE_TURN_DEGREES)
}

/// `t (1 − t/n)²` for `t < n`, else 0: slope 1 at 0, back to 0 with slope 0 at `n`.
fn ease_bump(t: usize, n: usize) -> f64 {
    if t >= n {
        return 0.0;
    }
    let (t, n) = (t as f64, n as f64);
    t * (1.0 - t / n).powi(2)
}

/// Stage 5's swing clearance: per frame and foot joint (frame-major, as `detected`), how far up
/// a generated frame's foot joint goes so that one not in contact (`detected`) clears the floor
/// by [`SWING_CLEARANCE_CM`] on the model's skeleton and by [`FeetCleanup::contact_height_cm`]
/// on a [`Rig::Retargeted`]. Such a low joint is moving faster than a contact (the toes of a
/// swing skimming the floor, or the model's feet sliding over it); the raise is the upper
/// envelope of what each frame needs, each spread over
/// [`SWING_CLEARANCE_SECONDS`] with a smooth step, and it eases in from the frames held in
/// contact and the keyframes over the same time, so that a foot leaves the floor, not jumps off
/// it.
fn swing_clearance(
    pass: &Pass,
    poses: &GlobalPoses,
    floor: f64,
    dt: f64,
    detected: &[bool],
) -> Vec<f64> {
    let (feet, ground, known, opts) = (&pass.feet[..], pass.ground, pass.known, pass.opts);
    let frames = poses.frames();
    let nf = feet.len();
    let mut raise = vec![0.0; frames * nf];
    let clear = match opts.rig {
        Rig::Retargeted => opts.contact_height_cm,
        Rig::Model | Rig::Auto => SWING_CLEARANCE_CM,
    } * ground.units_per_cm;
    // Rounded, not ceiled: 0.1 s at a frame time of 1/30 s is 3.0 frames, at a file's 0.033333 s
    // 3.00003, and a ceiling would give the same clip two different clean-ups.
    let reach = (SWING_CLEARANCE_SECONDS / dt).round().max(1.0) as usize;
    // 1 at no distance, 0 from `reach` frames on.
    let fall = |d: usize| {
        let u = d as f64 / reach as f64;
        if u >= 1.0 {
            0.0
        } else {
            1.0 - u * u * (3.0 - 2.0 * u)
        }
    };
    let falls: Vec<f64> = (0..=reach).map(fall).collect();
    for gap in known.gaps() {
        let (a, b) = (gap.start, gap.end);
        for (k, &j) in feet.iter().enumerate() {
            let held = |f: usize| detected[f * nf + k];
            let need: Vec<f64> = (a..b)
                .map(|f| {
                    if held(f) {
                        0.0
                    } else {
                        (floor + clear - ground.height(poses.frame_positions(f)[j])).max(0.0)
                    }
                })
                .collect();
            if need.iter().all(|&n| n == 0.0) {
                continue;
            }
            // Per frame of the gap, how far the nearest frame the foot stays on is (held ones
            // and the keyframes beside the gap), by a sweep each way.
            let n = b - a;
            let mut near: Vec<Option<usize>> = vec![None; n];
            let mut last = (a > 0).then(|| a - 1);
            for (i, f) in (a..b).enumerate() {
                if held(f) {
                    last = Some(f);
                }
                near[i] = last.map(|g| f - g);
            }
            let mut next = (b < frames).then_some(b);
            for (i, f) in (a..b).enumerate().rev() {
                if held(f) {
                    next = Some(f);
                }
                near[i] = match (near[i], next.map(|g| g - f)) {
                    (Some(x), Some(y)) => Some(x.min(y)),
                    (x, y) => x.or(y),
                };
            }
            for (i, f) in (a..b).enumerate() {
                if held(f) {
                    continue;
                }
                let lo = i.saturating_sub(reach);
                let envelope = (lo..(i + reach).min(n))
                    .map(|m| need[m] * falls[m.abs_diff(i)])
                    .fold(0.0, f64::max);
                let ease = near[i].map_or(1.0, |d| 1.0 - fall(d));
                raise[f * nf + k] = envelope * ease;
            }
        }
    }
    raise
}

/// Analytic two-bone IK: turns the lower leg about the knee's hinge, then the upper leg about
/// the hip, so that the ankle reaches `target` (or the nearest reachable point on the line to
/// it). `g_rot`/`g_pos` are the frame's global poses before the change.
fn two_bone_ik(
    parents: &[Option<usize>],
    rot: &mut [DQuat],
    g_rot: &mut [DQuat],
    g_pos: &[DVec3],
    leg: &Leg,
    target: DVec3,
    ground: &Ground,
) {
    let (h, k, a) = (g_pos[leg.upper], g_pos[leg.lower], g_pos[leg.foot]);
    let (u, v) = (k - h, a - k);
    let (l1, l2) = (u.length(), v.length());
    if l1 <= 0.0 || l2 <= 0.0 {
        return;
    }
    let reach = target - h;
    let d = reach
        .length()
        .clamp((l1 - l2).abs() * 1.0001, (l1 + l2) * 0.9999);
    let mut n = u.cross(v);
    if n.length() < 1e-3 * l1 * l2 {
        // A straight leg: bend the knee forward, towards where the toes point.
        let forward = leg
            .toe
            .map(|t| ground.horizontal(g_pos[t] - a))
            .unwrap_or(DVec3::ZERO);
        n = forward.cross(-ground.up);
    }
    let Some(n) = n.try_normalize() else { return };
    let beta = (u.dot(v) / (l1 * l2)).clamp(-1.0, 1.0).acos();
    let beta_goal = ((d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2))
        .clamp(-1.0, 1.0)
        .acos();
    let knee = DQuat::from_axis_angle(n, beta_goal - beta);
    let kp = parents[leg.lower]
        .map(|p| g_rot[p])
        .unwrap_or(DQuat::IDENTITY);
    g_rot[leg.lower] = knee * g_rot[leg.lower];
    rot[leg.lower] = (kp.inverse() * g_rot[leg.lower]).normalize();
    let a2 = k + knee * v;
    let (Some(from), Some(to)) = ((a2 - h).try_normalize(), reach.try_normalize()) else {
        return;
    };
    let hip = DQuat::from_rotation_arc(from, to);
    let hp = parents[leg.upper]
        .map(|p| g_rot[p])
        .unwrap_or(DQuat::IDENTITY);
    g_rot[leg.upper] = hip * g_rot[leg.upper];
    rot[leg.upper] = (hp.inverse() * g_rot[leg.upper]).normalize();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::forward_kinematics_frame;
    use crate::physics::PhysicsAccumulator;
    use crate::physics::tests::{legs as skeleton, rest};

    fn physics(
        s: &Skeleton,
        map: &HumanoidMap,
        truth: &Motion,
        pred: &Motion,
        known: &KnownFrames,
    ) -> crate::Physics {
        let mut acc = PhysicsAccumulator::new();
        acc.add(s, map, &Ground::default(), truth, pred, known)
            .expect("test data");
        acc.finish()
    }

    /// The standing `truth` raised by `dy` over `raised` and cleaned with stage 2 alone: each
    /// frame's lowest foot joint above the floor of the known frames.
    fn lowest_after_lift(
        truth: &Motion,
        known: &KnownFrames,
        raised: std::ops::Range<usize>,
        dy: f64,
    ) -> Vec<f64> {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let (ground, feet, nj) = (Ground::default(), foot_joints(&map), s.len());
        let lift_only = FeetCleanup {
            boundaries: false,
            lift: true,
            glide: false,
            pin: false,
            ..FeetCleanup::default()
        };
        let mut m = truth.clone();
        for f in raised {
            m.translations_mut()[f * nj].y += dy;
        }
        clean_feet(&s, &map, &ground, &mut m, known, &lift_only).expect("test data");
        let poses = forward_kinematics(&s, &m).expect("test data");
        let keys = (0..m.frames()).filter(|&f| known.is_known(f));
        let floor = floor_height(&poses, &feet, &ground, keys).expect("test data");
        (0..m.frames())
            .map(|f| floor_height(&poses, &feet, &ground, [f]).expect("test data") - floor)
            .collect()
    }

    #[test]
    fn a_stale_toe_hold_does_not_spin_the_foot() {
        let turn = |deg: f64| DQuat::from_rotation_y(deg.to_radians());
        // a toe goal a foot's length away, a small turn: followed in full
        assert_eq!(toe_goal_trust(1.0, turn(20.0)), 1.0);
        assert_eq!(
            toe_goal_trust(1.0 + TOE_REACH_TOLERANCE, turn(TOE_TURN_DEGREES)),
            1.0
        );
        // the ankle gone on past the toe (seen: 2.7 foot lengths, a 168° turn): not at all
        assert_eq!(toe_goal_trust(2.7, turn(168.0)), 0.0);
        assert_eq!(toe_goal_trust(1.0, turn(1.5 * TOE_TURN_DEGREES)), 0.0);
        assert_eq!(
            toe_goal_trust(1.0 - 2.0 * TOE_REACH_TOLERANCE, turn(0.0)),
            0.0
        );
        // in between it fades, without a step
        let mut last = 1.0;
        for i in 0..=100 {
            let t = toe_goal_trust(1.0, turn(TOE_TURN_DEGREES + 0.3 * i as f64));
            assert!(t <= last && last - t < 0.02, "{i}: {t} after {last}");
            last = t;
        }
    }

    #[test]
    fn sliding_sinking_feet_are_pinned_above_the_floor_and_keyframes_kept() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let knee = s.find("LeftLeg").expect("test data");
        // Both knees a little bent, the hips 1 cm lower for it: the feet flat on the floor.
        let mut truth = rest(&s, 40, |_| DVec3::new(0.0, 89.0, 0.0));
        let nj = s.len();
        for f in 0..40 {
            for k in [knee, s.find("RightLeg").expect("test data")] {
                truth.rotations_mut()[f * nj + k] = DQuat::from_rotation_x(0.15);
                truth.rotations_mut()[f * nj + k - 1] = DQuat::from_rotation_x(-0.075);
            }
        }
        let known = KnownFrames::from_gaps(40, &[12..28]).expect("test data");
        // A "model" that sways the whole body 4 cm side to side and sinks it 1.5 cm in the gap.
        let mut raw = truth.clone();
        for f in 12..28 {
            let p = &mut raw.translations_mut()[f * nj];
            p.x += 4.0 * ((f - 11) as f64 / 17.0 * std::f64::consts::PI).sin();
            p.y -= 1.5;
        }
        let before = physics(&s, &map, &truth, &raw, &known);
        assert!(
            before.foot_skate > 10.0 && before.penetration > 1.0,
            "{before:?}"
        );
        let mut clean = raw.clone();
        let contacts = clean_feet(
            &s,
            &map,
            &Ground::default(),
            &mut clean,
            &known,
            &FeetCleanup::default(),
        )
        .expect("test data");
        let after = physics(&s, &map, &truth, &clean, &known);
        assert!(after.penetration < 1e-9, "{after:?}");
        assert!(
            after.foot_skate < 0.02 * before.foot_skate,
            "{before:?} → {after:?}"
        );
        let toe = s.find("LeftToeBase").expect("test data");
        assert!((12..28).all(|f| contacts.is_contact(f, toe)));
        // Keyframes bit for bit; the same input gives the same output.
        for f in (0..40).filter(|&f| known.is_known(f)) {
            assert_eq!(clean.frame_rotations(f), raw.frame_rotations(f));
            assert_eq!(clean.frame_translations(f), raw.frame_translations(f));
        }
        let mut again = raw.clone();
        clean_feet(
            &s,
            &map,
            &Ground::default(),
            &mut again,
            &known,
            &FeetCleanup::default(),
        )
        .expect("test data");
        assert_eq!(again, clean);
    }

    #[test]
    fn generated_frames_continue_the_keyframes_velocity() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let nj = s.len();
        let head = s.find("Spine").expect("test data");
        // Keyframes walk the hips at 1 cm per frame and turn the spine at 0.01 rad per frame;
        // the gap is 5 cm ahead and 0.1 rad off.
        let mut truth = rest(&s, 30, |f| DVec3::new(0.0, 90.0, f as f64));
        for f in 0..30 {
            truth.rotations_mut()[f * nj + head] = DQuat::from_rotation_y(0.01 * f as f64);
        }
        let known = KnownFrames::from_gaps(30, &[10..20]).expect("test data");
        let mut raw = truth.clone();
        for f in 10..20 {
            raw.translations_mut()[f * nj].z += 5.0;
            raw.rotations_mut()[f * nj + head] *= DQuat::from_rotation_y(0.1);
        }
        let opts = FeetCleanup {
            lift: false,
            glide: false,
            pin: false,
            ..FeetCleanup::default()
        };
        let mut clean = raw.clone();
        clean_feet(&s, &map, &Ground::default(), &mut clean, &known, &opts).expect("test data");
        assert!(physics(&s, &map, &truth, &raw, &known).boundary_pop > 1.0);
        // A constant offset over the gap: translations get all of it back, rotations
        // ROTATION_SHARE of it.
        for (a, b) in clean.translations().iter().zip(truth.translations()) {
            assert!(a.distance(*b) < 1e-9);
        }
        for f in 10..20 {
            let off = clean
                .rotation(f, head)
                .angle_between(truth.rotation(f, head));
            assert!(
                (off - 0.1 * (1.0 - ROTATION_SHARE)).abs() < 1e-6,
                "{f}: {off}"
            );
        }
        let pop = physics(&s, &map, &truth, &clean, &known).boundary_pop;
        assert!(pop < 0.6 * physics(&s, &map, &truth, &raw, &known).boundary_pop);
        // A translation offset alone comes back whole: the capture's own pop.
        let mut shifted = truth.clone();
        for f in 10..20 {
            shifted.translations_mut()[f * nj].z += 5.0;
        }
        clean_feet(&s, &map, &Ground::default(), &mut shifted, &known, &opts).expect("test data");
        let pop = physics(&s, &map, &truth, &shifted, &known).boundary_pop;
        assert!((pop - 1.0).abs() < 1e-6, "{pop}");
        // A motion that already continues its keyframes is left as it is.
        let mut same = truth.clone();
        clean_feet(&s, &map, &Ground::default(), &mut same, &known, &opts).expect("test data");
        for (a, b) in same.translations().iter().zip(truth.translations()) {
            assert!(a.distance(*b) < 1e-9);
        }
    }

    #[test]
    fn a_sinking_body_is_lifted_and_a_slide_both_feet_share_is_the_bodys() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let nj = s.len();
        let truth = rest(&s, 40, |_| DVec3::new(0.0, 90.0, 0.0));
        let known = KnownFrames::from_gaps(40, &[12..28]).expect("test data");
        // A "model" that slides the standing body 6 cm forward and back and sinks it 1.5 cm.
        let mut raw = truth.clone();
        for f in 12..28 {
            let p = &mut raw.translations_mut()[f * nj];
            p.z += 6.0 * ((f - 11) as f64 / 17.0 * std::f64::consts::PI).sin();
            p.y -= 1.5;
        }
        let ground = Ground::default();
        let stages = |lift, glide| FeetCleanup {
            boundaries: false,
            lift,
            glide,
            pin: false,
            ..FeetCleanup::default()
        };
        let feet = foot_joints(&map);
        let lifted = {
            let mut m = raw.clone();
            clean_feet(&s, &map, &ground, &mut m, &known, &stages(true, false)).expect("test data");
            m
        };
        // Past the fade-in, the lowest foot joint is back on the floor.
        let poses = forward_kinematics(&s, &lifted).expect("test data");
        let floor = floor_height(&poses, &feet, &ground, 0..12).expect("test data");
        let fade = (FeetCleanup::default().fade_seconds / raw.frame_time()).round() as usize;
        for f in 12 + fade + 1..28 - fade - 1 {
            let lowest = floor_height(&poses, &feet, &ground, [f]).expect("test data");
            assert!((lowest - floor).abs() < 1e-9, "{f}: {lowest} vs {floor}");
        }
        // The glide takes much of the shared slide off the feet (all of it past its fade-in from
        // the keyframes), without any leg IK.
        let mut glided = raw.clone();
        clean_feet(&s, &map, &ground, &mut glided, &known, &stages(true, true)).expect("test data");
        let before = physics(&s, &map, &truth, &lifted, &known).foot_skate;
        let after = physics(&s, &map, &truth, &glided, &known).foot_skate;
        assert!(after < 0.7 * before, "{before} → {after}");
        for f in (0..40).filter(|&f| known.is_known(f)) {
            assert_eq!(glided.frame_translations(f), raw.frame_translations(f));
        }
        assert_eq!(glided.rotations(), raw.rotations());
        // A gap longer than glide_max_seconds (here 17 frames between keys, 0.57 s) is left as
        // the lift stage leaves it.
        let short_limit = FeetCleanup {
            glide_max_seconds: 16.5 * raw.frame_time(),
            ..stages(true, true)
        };
        let mut aside = raw.clone();
        clean_feet(&s, &map, &ground, &mut aside, &known, &short_limit).expect("test data");
        assert_eq!(aside, lifted);
    }

    #[test]
    fn raised_to_the_keys_line_a_straightened_leg_keeps_the_body_where_it_is() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let nj = s.len();
        let legs = legs(&map).expect("test data");
        // Keys: knees bent, the hips at 85. The "model" straightens the legs in the gap and keeps
        // the hips on the keys' line, so its feet go below the keys' floor: a leg's shape, not a
        // low body.
        let mut raw = rest(&s, 40, |_| DVec3::new(0.0, 85.0, 0.0));
        let known = KnownFrames::from_gaps(40, &[12..28]).expect("test data");
        for f in (0..40).filter(|&f| known.is_known(f)) {
            for leg in &legs {
                raw.rotations_mut()[f * nj + leg.upper] = DQuat::from_rotation_x(0.5);
                raw.rotations_mut()[f * nj + leg.lower] = DQuat::from_rotation_x(-1.0);
            }
        }
        let ground = Ground::default();
        let lift_only = |rig| FeetCleanup {
            boundaries: false,
            glide: false,
            pin: false,
            key_blend: false,
            rig,
            ..FeetCleanup::default()
        };
        let cleaned = |rig, m: &Motion| {
            let mut m = m.clone();
            clean_feet(&s, &map, &ground, &mut m, &known, &lift_only(rig)).expect("test data");
            m
        };
        let hips_y = |m: &Motion, f: usize| m.frame_translations(f)[0].y;
        let to_floor = cleaned(Rig::Model, &raw);
        assert!(
            hips_y(&to_floor, 20) > 85.0 + 1.0,
            "{}",
            hips_y(&to_floor, 20)
        );
        assert_eq!(cleaned(Rig::Retargeted, &raw), raw);
        // Auto is Model when clean_feet runs alone.
        assert_eq!(cleaned(Rig::Auto, &raw), to_floor);
        // A body that sinks below the keys' line is still raised, up to the line.
        let mut sunk = raw.clone();
        for f in 12..28 {
            sunk.translations_mut()[f * nj].y -= 1.5;
        }
        let back = cleaned(Rig::Retargeted, &sunk);
        let fade = (FeetCleanup::default().fade_seconds / raw.frame_time()).round() as usize;
        for f in 12 + fade + 2..28 - fade - 2 {
            assert!(
                (hips_y(&back, f) - 85.0).abs() < 1e-9,
                "{f}: {}",
                hips_y(&back, f)
            );
        }
    }

    #[test]
    fn at_120_fps_a_fill_leaves_its_keys_at_their_velocity() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let nj = s.len();
        let (frames, gap) = (120, 40..80);
        // The capture walks 1 cm a frame; the "fill" adds a bump, so it leaves the left key at
        // 1.46 cm a frame and arrives at the right one at 0.54: a velocity jump at both keys.
        let clip = |dt: f64| {
            let mut m = rest(&s, frames, |f| DVec3::new(f as f64, 90.0, 0.0));
            let mut pos = m.translations().to_vec();
            for f in gap.clone() {
                let u = (f + 1 - gap.start) as f64 / (gap.len() + 1) as f64;
                pos[f * nj].x += 6.0 * (std::f64::consts::PI * u).sin();
            }
            m = Motion::new(nj, dt, m.rotations().to_vec(), pos).expect("test data");
            m
        };
        let known = KnownFrames::from_gaps(frames, std::slice::from_ref(&gap)).expect("test data");
        let blend_only = |rig| FeetCleanup {
            boundaries: false,
            lift: false,
            glide: false,
            pin: false,
            rig,
            ..FeetCleanup::default()
        };
        let cleaned = |m: &Motion, rig| {
            let mut m = m.clone();
            clean_feet(
                &s,
                &map,
                &Ground::default(),
                &mut m,
                &known,
                &blend_only(rig),
            )
            .expect("test data");
            m
        };
        // The velocity change at each key (the hips' second difference there); the capture's
        // is 0.
        let jumps = |m: &Motion| {
            let x = |f: usize| m.frame_translations(f)[0].x;
            let at = |c: usize| (x(c + 1) - 2.0 * x(c) + x(c - 1)).abs();
            [at(gap.start - 1), at(gap.end)]
        };
        let raw = clip(1.0 / 120.0);
        let before = jumps(&raw);
        for (rig, share) in [(Rig::Model, 0.2), (Rig::Retargeted, 0.02)] {
            let after = jumps(&cleaned(&raw, rig));
            for (b, a) in before.iter().zip(after) {
                assert!(a < share * b, "{rig:?}: {b} → {a}");
            }
        }
        // Known frames stay bit for bit.
        let out = cleaned(&raw, Rig::Retargeted);
        for f in (0..frames).filter(|&f| known.is_known(f)) {
            assert_eq!(out.frame_translations(f), raw.frame_translations(f));
        }
        // At the model's 30 fps no frame is closer to a key than a model frame: unchanged.
        let slow = clip(1.0 / 30.0);
        assert_eq!(cleaned(&slow, Rig::Model), slow);
    }

    #[test]
    fn a_floating_body_with_slow_feet_settles_and_a_hop_stays() {
        let s = skeleton();
        let truth = rest(&s, 40, |_| DVec3::new(0.0, 90.0, 0.0));
        let known = KnownFrames::from_gaps(40, &[12..28]).expect("test data");
        let fade = (FeetCleanup::default().fade_seconds / truth.frame_time()).round() as usize;
        // The standing body raised by `dy` over the gap; the lowest foot joint after the lift.
        let lowest_after = |dy: f64| {
            lowest_after_lift(&truth, &known, 12..28, dy)[12 + fade + 1..28 - fade - 1]
                .iter()
                .fold(0.0f64, |a, b| a.max(b.abs()))
        };
        // 4 cm up with feet still: back on the floor. 10 cm up (over settle_cm): a hop, kept.
        assert!(lowest_after(4.0) < 1e-9);
        assert!((lowest_after(10.0) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_foot_let_go_of_leaves_from_rest_and_a_fast_foot_clears_the_floor() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let (frames, gap) = (120, 40..90);
        // At 120 fps the body stands until frame 59, then glides 1.8 cm a frame (216 cm/s, faster
        // than a contact; frame 59's central difference is half that, slower) with its toes on
        // the floor: the raw fill's toes skim the floor from frame 60 on, 20 frames (1/6 s) after
        // they were in contact.
        let glide = 1.8;
        let hips = |f: usize| DVec3::new(0.0, 90.0, glide * f.saturating_sub(59) as f64);
        let raw = at_120_fps(&s, frames, hips);
        let known = KnownFrames::from_gaps(frames, std::slice::from_ref(&gap)).expect("test data");
        for (rig, clear) in [
            (Rig::Model, SWING_CLEARANCE_CM),
            (Rig::Retargeted, FeetCleanup::default().contact_height_cm),
        ] {
            let pin_only = pins_on(rig);
            let ground = Ground::default();
            let mut clean = raw.clone();
            let contacts =
                clean_feet(&s, &map, &ground, &mut clean, &known, &pin_only).expect("test data");
            let poses = forward_kinematics(&s, &clean).expect("test data");
            let toe = s.find("LeftToeBase").expect("test data");
            let at = |f: usize| poses.frame_positions(f)[toe];
            let floor = contacts.floor;
            assert!((40..60).all(|f| contacts.is_contact(f, toe)));
            assert!(!(60..90).any(|f| contacts.is_contact(f, toe)));
            // Let go of at frame 59, the toe starts from rest: its first step is under a fifth of
            // the sampled one, and its speed grows without a jump.
            let step = |f: usize| ground.horizontal(at(f) - at(f - 1)).length();
            assert!(step(60) < 0.2 * glide, "first step {} cm", step(60));
            for f in 61..70 {
                assert!(
                    step(f) - step(f - 1) < 0.8,
                    "step {f}: {} → {}",
                    step(f - 1),
                    step(f)
                );
            }
            // 0.1 s after it was let go of and before the next keyframe, it clears the floor by the
            // contact height, raised smoothly (no jump in height from one frame to the next).
            for f in 72..78 {
                let h = ground.height(at(f)) - floor;
                assert!(
                    h >= clear - 1e-6,
                    "{rig:?}, frame {f}: {h} cm above the floor"
                );
            }
            for f in 60..=90 {
                let dh = (ground.height(at(f)) - ground.height(at(f - 1))).abs();
                assert!(dh < 0.6, "frame {f}: {dh} cm up or down in a frame");
            }
            // Keyframes bit for bit.
            for f in (0..frames).filter(|&f| known.is_known(f)) {
                assert_eq!(clean.frame_rotations(f), raw.frame_rotations(f));
                assert_eq!(clean.frame_translations(f), raw.frame_translations(f));
            }
        }
    }

    /// `rest` at 120 fps with the hips at `hips(f)`.
    fn at_120_fps(s: &Skeleton, frames: usize, hips: impl Fn(usize) -> DVec3) -> Motion {
        let m = rest(s, frames, hips);
        Motion::new(
            s.len(),
            1.0 / 120.0,
            m.rotations().to_vec(),
            m.translations().to_vec(),
        )
        .expect("test data")
    }

    fn pins_on(rig: Rig) -> FeetCleanup {
        FeetCleanup {
            boundaries: false,
            lift: false,
            glide: false,
            key_blend: false,
            rig,
            ..FeetCleanup::default()
        }
    }

    #[test]
    fn on_another_rig_a_touch_shorter_than_a_step_is_lifted_not_held() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let (frames, gap, touch) = (120, 20..100, 58..64);
        // The raw fill floats 10 cm up and touches the floor for 6 frames (0.05 s) mid-gap.
        let raw = at_120_fps(&s, frames, |f| {
            let up = gap.contains(&f) && !touch.contains(&f);
            DVec3::new(0.0, if up { 100.0 } else { 90.0 }, 0.0)
        });
        let known = KnownFrames::from_gaps(frames, std::slice::from_ref(&gap)).expect("test data");
        let ground = Ground::default();
        let toe = s.find("LeftToeBase").expect("test data");
        for rig in [Rig::Model, Rig::Retargeted] {
            let mut clean = raw.clone();
            let contacts = clean_feet(&s, &map, &ground, &mut clean, &known, &pins_on(rig))
                .expect("test data");
            let poses = forward_kinematics(&s, &clean).expect("test data");
            for f in touch.clone() {
                let h = ground.height(poses.frame_positions(f)[toe]) - contacts.floor;
                match rig {
                    // On the model's skeleton a touch is held as it is.
                    Rig::Model => assert!(contacts.is_contact(f, toe) && h.abs() < 1e-6),
                    _ => {
                        assert!(!contacts.is_contact(f, toe), "frame {f} held");
                        let clear = FeetCleanup::default().contact_height_cm;
                        assert!(h >= clear - 1e-6, "frame {f}: the toe {h} cm up");
                    }
                }
            }
        }
    }

    #[test]
    fn on_another_rig_a_held_toe_stands_while_the_heel_rises_and_lets_go_when_left_behind() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let (frames, gap) = (120, 40..100);
        let toe = s.find("LeftToeBase").expect("test data");
        let ground = Ground::default();
        let known = KnownFrames::from_gaps(frames, std::slice::from_ref(&gap)).expect("test data");
        // The body stands until frame 39, then moves at `speed` cm a frame along +Z with its
        // toes on the floor (a contact, slower than 120 cm/s), and from frame 80 on it is 10 cm
        // up: the toes' hold runs from the first keyframe to frame 79, pinned where they stand
        // at the keyframe. The ankle is free (6 cm up).
        let run = |speed: f64| {
            let raw = at_120_fps(&s, frames, |f| {
                let z = speed * f.clamp(39, 80).saturating_sub(39) as f64;
                DVec3::new(0.0, if f >= 80 { 100.0 } else { 90.0 }, z)
            });
            let mut clean = raw.clone();
            let contacts = clean_feet(
                &s,
                &map,
                &ground,
                &mut clean,
                &known,
                &pins_on(Rig::Retargeted),
            )
            .expect("test data");
            let poses = forward_kinematics(&s, &clean).expect("test data");
            let at = |f: usize| ground.horizontal(poses.frame_positions(f)[toe]);
            (contacts, (40..80).map(at).collect::<Vec<_>>(), at(39))
        };
        // Forward by 0.1 cm a frame (12 cm/s, 4 cm in all): the ankle comes nearer the toe than
        // the foot is long and the heel rises; the toe stands where it was at the keyframe.
        let (contacts, toes, key) = run(0.1);
        assert!((40..80).all(|f| contacts.is_contact(f, toe)));
        for (i, p) in toes.iter().enumerate() {
            assert!(
                p.distance(key) < 0.05,
                "frame {}: the toe {} cm off",
                40 + i,
                p.distance(key)
            );
        }
        // Backwards by 0.5 cm a frame: from about 4 cm on the ankle is more than 1.25 foot
        // lengths from the pin, so the hold ends and the toe goes with the body (catching up
        // with the sampled toe over the rest of the gap) instead of staying behind it.
        let (contacts, toes, key) = run(-0.5);
        assert!(contacts.is_contact(40, toe));
        assert!(!(60..80).any(|f| contacts.is_contact(f, toe)));
        let (last, sampled) = (toes[39].z, key.z - 20.0);
        assert!(
            last < key.z - 14.0 && last > sampled,
            "the toe at {last} cm"
        );
    }

    #[test]
    fn a_seated_body_stays_on_the_floor() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let nj = s.len();
        let hips = s.find("Hips").expect("test data");
        let thighs = [
            s.find("LeftUpLeg").expect("test data"),
            s.find("RightUpLeg").expect("test data"),
        ];
        // Sitting on the floor, legs straight out in front: the hips at the heels' height.
        let seated = |f: usize, dip: f64, tilt: f64, m: &mut Motion| {
            m.translations_mut()[f * nj + hips] = DVec3::new(0.0, 10.0 - dip, 0.0);
            for t in thighs {
                m.rotations_mut()[f * nj + t] =
                    DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2 - tilt);
            }
        };
        let mut truth = rest(&s, 40, |_| DVec3::ZERO);
        for f in 0..40 {
            seated(f, 0.0, 0.0, &mut truth);
        }
        let known = KnownFrames::from_gaps(40, &[12..28]).expect("test data");
        // A "model" that sinks the hips up to 4 cm through the floor while it lifts the legs
        // (the heels up to 8 cm off it): no foot joint goes below the floor.
        let mut raw = truth.clone();
        let bump = |f: usize| ((f - 11) as f64 / 17.0 * std::f64::consts::PI).sin();
        for f in 12..28 {
            seated(f, 4.0 * bump(f), 0.15 * bump(f), &mut raw);
        }
        let ground = Ground::default();
        let height = |m: &Motion, f: usize| {
            let p = forward_kinematics(&s, m).expect("test data");
            ground.height(p.frame_positions(f)[hips])
        };
        assert!(height(&raw, 20) < 6.5, "the raw hips sink");
        let mut clean = raw.clone();
        clean_feet(
            &s,
            &map,
            &ground,
            &mut clean,
            &known,
            &FeetCleanup::default(),
        )
        .expect("test data");
        for f in 12..28 {
            let h = height(&clean, f) - 10.0;
            let tolerance = if (16..24).contains(&f) { 0.25 } else { 1.0 };
            assert!(
                h > -tolerance && h < 1.0,
                "frame {f}: the hips {h} cm off the floor"
            );
        }
    }

    #[test]
    fn a_short_float_comes_down_onto_the_floor_and_a_shorter_one_stays() {
        let s = skeleton();
        let truth = rest(&s, 40, |_| DVec3::new(0.0, 90.0, 0.0));
        let known = KnownFrames::from_gaps(40, &[10..30]).expect("test data");
        // The standing body raised 4 cm (under settle_cm, with still feet) over `frames`;
        // each frame's lowest foot joint above the floor after the lift.
        let after = |frames: std::ops::Range<usize>| lowest_after_lift(&truth, &known, frames, 4.0);
        // 0.2 s afloat (6 frames): down onto the floor, and no frame around it goes below.
        let h = after(17..23);
        assert!((17..23).all(|f| h[f].abs() < 1e-9), "{h:?}");
        assert!(h.iter().all(|&x| x > -1e-9), "{h:?}");
        // 2 frames (under SETTLE_MIN_SECONDS): a hop, left as it is.
        let h = after(19..21);
        assert!((19..21).all(|f| (h[f] - 4.0).abs() < 1e-9), "{h:?}");
    }

    #[test]
    fn the_series_rotation_is_the_librarys_to_rounding() {
        // Angles from 0 to past the series' 1 rad, about axes all round.
        for i in 0..=400 {
            let angle = i as f64 * 0.003;
            let axis = DVec3::new((i as f64).sin(), (2.0 * i as f64).cos(), 0.3).normalize();
            let v = axis * angle;
            let (ours, glam) = (exp(v), DQuat::from_scaled_axis(v));
            assert!(ours.abs_diff_eq(glam, 4e-16), "{v}: {ours} against {glam}");
            let q = renormalize(ours * DQuat::from_rotation_y(0.7));
            assert!(
                (q.length() - 1.0).abs() < 4e-16,
                "{v}: length {}",
                q.length()
            );
        }
        assert_eq!(exp(DVec3::ZERO), DQuat::IDENTITY);
        // Far from unit length: normalised by the library.
        let long = DQuat::from_xyzw(0.0, 2.0, 0.0, 0.0);
        assert_eq!(renormalize(long), DQuat::from_xyzw(0.0, 1.0, 0.0, 0.0));
    }

    #[test]
    fn two_bone_ik_puts_the_ankle_on_a_reachable_target() {
        let s = skeleton();
        let map = HumanoidMap::detect(&s, None).expect("test data");
        let [leg, _] = legs(&map).expect("test data");
        let mut m = rest(&s, 1, |_| DVec3::new(0.0, 90.0, 0.0));
        let g = Ground::default();
        for target in [
            DVec3::new(13.0, 12.0, 6.0),
            DVec3::new(8.0, 30.0, -10.0),
            DVec3::new(10.0, 8.5, 0.0), // a straight leg: bends forward
        ] {
            let nj = s.len();
            let mut g_rot = vec![DQuat::IDENTITY; nj];
            let mut g_pos = vec![DVec3::ZERO; nj];
            let trans = m.frame_translations(0).to_vec();
            forward_kinematics_frame(
                s.parents(),
                m.frame_rotations(0),
                &trans,
                &mut g_rot,
                &mut g_pos,
            );
            let rot = &mut m.rotations_mut()[0..nj];
            two_bone_ik(s.parents(), rot, &mut g_rot, &g_pos, &leg, target, &g);
            forward_kinematics_frame(s.parents(), rot, &trans, &mut g_rot, &mut g_pos);
            assert!(
                g_pos[leg.foot].distance(target) < 1e-9,
                "{target} → {}",
                g_pos[leg.foot]
            );
            assert!(g_pos[leg.lower].z > -1e-9, "the knee bends forward");
        }
    }
}
