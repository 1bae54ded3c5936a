//! mib in Bevy: a BVH motion as joint entities and as an [`AnimationClip`], and gap fills and
//! clip-to-clip transitions that run on Bevy's [`AsyncComputeTaskPool`], never blocking a frame.
//!
//! ```no_run
//! use bevy::prelude::*;
//! use mib_bevy::{FillRequest, MibModel, MibPlugin, spawn_fill};
//! use mib_model::Target;
//! # fn clips() -> (mib_core::Motion, mib_core::Motion) { unimplemented!() }
//!
//! fn start(mut commands: Commands, model: Res<MibModel>) {
//!     let (a, b) = clips();
//!     let request = FillRequest::Transition {
//!         a,
//!         b,
//!         frames: 20,
//!         options: Default::default(),
//!     };
//!     let entity = commands.spawn_empty().id();
//!     // The entity gets `Filled` (or `FillFailed`) a few frames later. The clips are on the
//!     // model's own skeleton; `model.0.target(..)` finds the target of any other humanoid.
//!     spawn_fill(&mut commands, entity, &model, Target::Model, request);
//! }
//!
//! # fn main() -> Result<(), mib_bevy::Error> {
//! App::new()
//!     .add_plugins((MinimalPlugins, MibPlugin))
//!     .insert_resource(MibModel::default_model()?)
//!     .add_systems(Startup, start)
//!     .run();
//! # Ok(()) }
//! ```
//!
//! - [`spawn_skeleton`] makes one entity per joint (a `Transform` hierarchy under one root that
//!   holds the [`AnimationPlayer`]), each with its [`Joint`] index, its `Name`, its
//!   [`AnimationTargetId`] (the path of joint names from the skeleton's root) and [`AnimatedBy`].
//! - [`motion_clip`] turns a motion into an [`AnimationClip`] for those targets: a rotation curve
//!   per joint and a translation curve for every joint whose translation moves (the root's
//!   trajectory), keyframed at the motion's frame times; [`play`] plays it on the root.
//! - [`spawn_fill`] starts a [`FillRequest`] (a gap fill or a transition) on the pool; the
//!   [`MibPlugin`]'s system polls it each `Update` and inserts [`Filled`] or [`FillFailed`].
//!
//! Lengths are the motion's own (centimetres for mib's default model): scale the root's
//! `Transform` to put them in the game's units. Bevy's animation runs in `f32`; mib in `f64`.
//!
//! # Picking a step count
//!
//! A fill's cost grows with its DDIM steps ([`mib_model::SamplerKind::Ddim`] in
//! [`FillOptions::sampler`]); its quality, on mib's default model, does not. One transition of 15
//! frames on one core of a 2-core Xeon (BENCHMARKS.md, "Real-time use"), and the quality of the
//! cleaned output on the val split at gap 15 (1,184 windows):
//!
//! | DDIM steps | latency (median ms) | L2Q | L2P | NPSS |
//! |---|---|---|---|---|
//! | **5 (default)** | **24.0** | **0.1702** | **1.238** | **0.01112** |
//! | 10 | 40.4 | 0.1710 | 1.250 | 0.01123 |
//! | 20 | 69.3 | 0.1736 | 1.260 | 0.01145 |
//! | 50 | 129.8 | 0.1768 | 1.275 | 0.01175 |
//!
//! None of them fits in a 16 ms frame, which is why fills run on the task pool. Concurrent
//! fills share one model: 2 threads give 2.0× the fills per second of one (DDIM-50).

use std::sync::Arc;

use bevy::animation::{
    AnimatedBy, AnimationClip, AnimationPlayer, AnimationTargetId, animated_field,
    animation_curves::{AnimatableCurve, AnimatableKeyframeCurve},
    graph::{AnimationGraph, AnimationGraphHandle},
};
use bevy::asset::{Assets, Handle};
use bevy::math::{Quat, Vec3};
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use mib_core::{KnownFrames, Motion, Skeleton};
use mib_model::{FillOptions, Inbetweener, Target, TransitionOptions};

/// Errors of mib-bevy.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From mib's model (a fill, a transition, loading a bundle).
    #[error(transparent)]
    Model(#[from] mib_model::Error),
    /// From mib-core (a motion, a mask).
    #[error(transparent)]
    Core(#[from] mib_core::Error),
    /// A motion that cannot become an animation clip.
    #[error("{0}")]
    Clip(String),
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The plugin: polls the fills started with [`spawn_fill`] every `Update`. Needs Bevy's task
/// pools (`TaskPoolPlugin`, part of `MinimalPlugins` and `DefaultPlugins`). Add
/// [`MibModel`] as a resource to fill with it.
#[derive(Debug, Default, Clone, Copy)]
pub struct MibPlugin;

impl Plugin for MibPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Update, poll_fills);
    }
}

/// A model shared by every fill; `Inbetweener` is `Send + Sync`, so fills on the pool's
/// threads run at once.
#[derive(Resource, Clone, Debug)]
pub struct MibModel(pub Arc<Inbetweener>);

impl MibModel {
    /// mib's embedded default model.
    pub fn default_model() -> Result<Self> {
        Ok(Self(Arc::new(Inbetweener::default_model()?)))
    }
}

/// What a fill task computes.
#[derive(Debug, Clone)]
pub enum FillRequest {
    /// Fill the frames of `motion` that `known` does not keep ([`Inbetweener::fill`]).
    Gap {
        /// The motion, its generated frames' values ignored.
        motion: Motion,
        /// Which frames are kept.
        known: KnownFrames,
        /// Sampler, seed, clean-up, …
        options: FillOptions,
    },
    /// `frames` new frames from the end of `a` to the start of `b`
    /// ([`Inbetweener::transition`]); the result is A, the transition, then B.
    Transition {
        /// The clip played before.
        a: Motion,
        /// The clip played after.
        b: Motion,
        /// Frames generated between them.
        frames: usize,
        /// Context, placement of B, fill options.
        options: TransitionOptions,
    },
}

/// A finished fill: the whole motion, and which of its frames were kept (the rest generated).
#[derive(Component, Debug, Clone, PartialEq)]
pub struct Filled {
    /// The motion, generated frames filled in.
    pub motion: Motion,
    /// The kept frames.
    pub known: KnownFrames,
}

/// A fill that failed, with the reason.
#[derive(Component, Debug)]
pub struct FillFailed(pub Error);

/// A fill running on the [`AsyncComputeTaskPool`]; replaced by [`Filled`] or [`FillFailed`].
#[derive(Component, Debug)]
pub struct FillTask(Task<Result<Filled>>);

/// Starts `request` on Bevy's [`AsyncComputeTaskPool`] for `entity`, which gets a [`FillTask`]
/// now and [`Filled`] or [`FillFailed`] in the first `Update` after the fill ends. `target` is
/// what [`Inbetweener::target`] chose for the clip: [`Target::Model`] for the model's own
/// skeleton at its rate, a character for any other humanoid rig or rate.
pub fn spawn_fill(
    commands: &mut Commands,
    entity: Entity,
    model: &MibModel,
    target: Target,
    request: FillRequest,
) {
    let model = Arc::clone(&model.0);
    let task = AsyncComputeTaskPool::get().spawn(async move { run(&model, &target, request) });
    commands.entity(entity).insert(FillTask(task));
}

/// The fill itself (what the task runs).
pub fn run(model: &Inbetweener, target: &Target, request: FillRequest) -> Result<Filled> {
    Ok(match request {
        FillRequest::Gap {
            motion,
            known,
            options,
        } => Filled {
            motion: model.fill(target, &motion, &known, &options)?,
            known,
        },
        FillRequest::Transition {
            a,
            b,
            frames,
            options,
        } => {
            let t = model.transition(target, &a, &b, frames, &options)?;
            Filled {
                motion: t.motion,
                known: t.known,
            }
        }
    })
}

fn poll_fills(mut commands: Commands, mut tasks: Query<(Entity, &mut FillTask)>) {
    for (entity, mut task) in &mut tasks {
        if let Some(result) = check_ready(&mut task.0) {
            let mut e = commands.entity(entity);
            e.remove::<FillTask>();
            match result {
                Ok(filled) => e.insert(filled),
                Err(error) => e.insert(FillFailed(error)),
            };
        }
    }
}

/// A joint entity's index in its skeleton.
#[derive(Component, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Joint(pub usize);

/// The joint entities of a skeleton spawned by [`spawn_skeleton`], on its root entity.
#[derive(Component, Debug, Clone)]
pub struct SkeletonJoints {
    /// Entity of each joint, in the skeleton's order.
    pub joints: Vec<Entity>,
    /// Parent joint of each joint.
    pub parents: Vec<Option<usize>>,
}

/// The [`AnimationTargetId`] of every joint: the path of joint names from its root joint.
pub fn target_ids(skeleton: &Skeleton) -> Vec<AnimationTargetId> {
    (0..skeleton.len())
        .map(|j| {
            let mut path = vec![j];
            while let Some(p) = skeleton.parents()[*path.last().unwrap_or(&j)] {
                path.push(p);
            }
            path.reverse();
            let names: Vec<Name> = path
                .iter()
                .map(|&k| Name::new(skeleton.names()[k].clone()))
                .collect();
            AnimationTargetId::from_names(names.iter())
        })
        .collect()
}

/// The motion has one value per joint of the skeleton.
fn check_joints(skeleton: &Skeleton, motion: &Motion) -> Result<()> {
    if motion.joints() == skeleton.len() {
        Ok(())
    } else {
        Err(Error::Clip(format!(
            "the motion has {} joints, the skeleton {}",
            motion.joints(),
            skeleton.len()
        )))
    }
}

fn vec3(v: glam::DVec3) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

fn quat(q: glam::DQuat) -> Quat {
    Quat::from_xyzw(q.x as f32, q.y as f32, q.z as f32, q.w as f32).normalize()
}

/// Spawns `skeleton` posed as frame `frame` of `motion`: a root entity with an
/// [`AnimationPlayer`] and [`SkeletonJoints`], and below it one entity per joint with
/// [`Joint`], `Name`, `Transform` (the joint's local rotation and translation),
/// [`AnimationTargetId`] and [`AnimatedBy`] the root. Returns the root.
pub fn spawn_skeleton(
    commands: &mut Commands,
    skeleton: &Skeleton,
    motion: &Motion,
    frame: usize,
) -> Result<Entity> {
    check_joints(skeleton, motion)?;
    if frame >= motion.frames() {
        return Err(Error::Clip(format!(
            "frame {frame} is past the motion's {} frames",
            motion.frames()
        )));
    }
    let root = commands
        .spawn((
            Name::new("mib skeleton"),
            Transform::IDENTITY,
            AnimationPlayer::default(),
        ))
        .id();
    let ids = target_ids(skeleton);
    let mut joints: Vec<Entity> = Vec::with_capacity(skeleton.len());
    for j in 0..skeleton.len() {
        // A BVH lists parents before their children.
        let parent = match skeleton.parents()[j] {
            Some(p) => joints[p],
            None => root,
        };
        let e = commands
            .spawn((
                Joint(j),
                Name::new(skeleton.names()[j].clone()),
                Transform {
                    translation: vec3(motion.translation(frame, j)),
                    rotation: quat(motion.rotation(frame, j)),
                    scale: Vec3::ONE,
                },
                ids[j],
                AnimatedBy(root),
                ChildOf(parent),
            ))
            .id();
        joints.push(e);
    }
    commands.entity(root).insert(SkeletonJoints {
        joints,
        parents: skeleton.parents().to_vec(),
    });
    Ok(root)
}

/// An [`AnimationClip`] of `motion` for a skeleton spawned with [`spawn_skeleton`]: a rotation
/// curve on every joint and a translation curve on every joint whose translation changes,
/// keyframed at `frame · frame_time` seconds and interpolated as Bevy does (slerp, lerp).
pub fn motion_clip(skeleton: &Skeleton, motion: &Motion) -> Result<AnimationClip> {
    check_joints(skeleton, motion)?;
    if motion.frames() < 2 {
        return Err(Error::Clip(
            "an animation clip needs at least two frames".into(),
        ));
    }
    let times: Vec<f32> = (0..motion.frames())
        .map(|f| (f as f64 * motion.frame_time()) as f32)
        .collect();
    let curve_error = |e| Error::Clip(format!("keyframes: {e}"));
    let mut clip = AnimationClip::default();
    for (j, id) in target_ids(skeleton).into_iter().enumerate() {
        let rotations = (0..motion.frames()).map(|f| quat(motion.rotation(f, j)));
        clip.add_curve_to_target(
            id,
            AnimatableCurve::new(
                animated_field!(Transform::rotation),
                AnimatableKeyframeCurve::new(times.iter().copied().zip(rotations))
                    .map_err(curve_error)?,
            ),
        );
        let first = motion.translation(0, j);
        if (1..motion.frames()).any(|f| motion.translation(f, j) != first) {
            let translations = (0..motion.frames()).map(|f| vec3(motion.translation(f, j)));
            clip.add_curve_to_target(
                id,
                AnimatableCurve::new(
                    animated_field!(Transform::translation),
                    AnimatableKeyframeCurve::new(times.iter().copied().zip(translations))
                        .map_err(curve_error)?,
                ),
            );
        }
    }
    Ok(clip)
}

/// Plays `clip` on the skeleton rooted at `root` (from [`spawn_skeleton`]), from its start,
/// looping when `repeat`: makes a one-clip [`AnimationGraph`], puts its handle on the root and
/// starts it on the root's [`AnimationPlayer`], replacing what it played before.
pub fn play(commands: &mut Commands, root: Entity, clip: Handle<AnimationClip>, repeat: bool) {
    commands
        .entity(root)
        .queue(move |mut entity: EntityWorldMut| {
            let (graph, node) = AnimationGraph::from_clip(clip);
            let Some(handle) = entity.world_scope(|world| {
                world
                    .get_resource_mut::<Assets<AnimationGraph>>()
                    .map(|mut graphs| graphs.add(graph))
            }) else {
                warn!("mib-bevy: no Assets<AnimationGraph>; add Bevy's AnimationPlugin");
                return;
            };
            entity.insert(AnimationGraphHandle(handle));
            if let Some(mut player) = entity.get_mut::<AnimationPlayer>() {
                player.stop_all();
                let active = player.start(node);
                if repeat {
                    active.repeat();
                }
            }
        });
}
