//! One fill target: [`Inbetweener::target`] looks at a clip and decides whether the model fills
//! it directly ([`Target::Model`]: the model's own skeleton at its frame rate) or through a
//! retarget ([`Target::Character`]: any other humanoid rig or rate). Every operation that
//! depends on that choice — [`Inbetweener::check`], [`Inbetweener::fill`],
//! [`Inbetweener::clean_up`], [`Inbetweener::ground`], [`Inbetweener::check_gain`] and
//! [`Inbetweener::transition`] — takes the target, so a front end (the CLI, the viewer, an
//! engine) asks once and never chooses between two code paths itself.

use mib_core::{Contacts, FeetCleanup, Ground, HumanoidMap, KnownFrames, Motion, Skeleton};

use crate::error::Result;
use crate::fill::character::Character;
use crate::fill::inbetweener::{Inbetweener, Progress};
use crate::fill::options::FillOptions;

/// What a fill runs on, as [`Inbetweener::target`] chose it for a clip.
#[derive(Debug, Clone)]
pub enum Target {
    /// The model's own skeleton (same joints and parents) at the model's frame rate: the
    /// motion goes to the networks as it is.
    Model,
    /// Any other humanoid rig, or the model's at another rate: the known frames are retargeted
    /// onto the model's skeleton and resampled to its rate, and the fill is brought back.
    Character(Box<Character>),
}

impl From<Character> for Target {
    fn from(character: Character) -> Self {
        Target::Character(Box::new(character))
    }
}

impl Target {
    /// The character, for a retargeted target.
    pub fn character(&self) -> Option<&Character> {
        match self {
            Target::Model => None,
            Target::Character(c) => Some(c),
        }
    }

    /// Whether the model fills the clip directly.
    pub fn is_model(&self) -> bool {
        matches!(self, Target::Model)
    }
}

impl Inbetweener {
    /// The target of a clip with `skeleton` and `motion` (its known frames in `known`): the
    /// model's own skeleton at the model's rate is filled directly; any other clip is a
    /// [`Character`], its humanoid detected ([`Character::detect`]) and calibrated on the known
    /// frames. Fails if the clip is not the model's and no humanoid is found in it.
    pub fn target(
        &self,
        skeleton: &Skeleton,
        motion: &Motion,
        known: &KnownFrames,
    ) -> Result<Target> {
        if self.is_model_skeleton(skeleton) && self.runs_at_rate(motion.frame_time()) {
            return Ok(Target::Model);
        }
        Character::detect(skeleton, motion, known).map(Target::from)
    }

    /// The target of a clip whose humanoid map is given (for example edited with a joint-map
    /// file): always a [`Character`] with that map, even on the model's own skeleton, so that
    /// the map the caller chose is the one used.
    pub fn target_with_map(
        &self,
        skeleton: &Skeleton,
        map: HumanoidMap,
        motion: &Motion,
        known: &KnownFrames,
    ) -> Result<Target> {
        Character::with_map(skeleton, map, motion, known).map(Target::from)
    }

    /// Checks everything [`Inbetweener::fill`] requires of its input on `target`, so that a
    /// front end can refuse a request before starting it: the motion fits the target's
    /// skeleton and is finite, the mask covers it with at least one known frame, the options
    /// fit the model ([`FillOptions::validate`]), the clip's first and last frames are known
    /// (unless [`GapPolicy::Any`](crate::GapPolicy::Any)), and under
    /// [`GapPolicy::Trained`](crate::GapPolicy::Trained) every gap fits the model: at most
    /// [`Inbetweener::max_gap`] frames on the model's skeleton, at most
    /// [`Inbetweener::gap_limit`] at a character's rate. Errors name the gap as a person writes
    /// it (first and last frame, both included).
    pub fn check(
        &self,
        target: &Target,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
    ) -> Result<()> {
        match target {
            Target::Model => self.check_model(motion, known, opts),
            Target::Character(c) => self.check_character(c, motion, known, opts),
        }
    }

    /// Fills the generated frames of `motion` (those not known in `known`) on `target`. The
    /// input must pass [`Inbetweener::check`]. Known frames come back bit for bit; generated
    /// frames get unit-quaternion rotations. With [`FillOptions::cleanup`] set, the clean-up
    /// runs once on the result, on the target's skeleton.
    pub fn fill(
        &self,
        target: &Target,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
    ) -> Result<Motion> {
        self.fill_with_progress(target, motion, known, opts, &mut |_| {})
    }

    /// [`Inbetweener::fill`], calling `progress` after every sampler step.
    pub fn fill_with_progress(
        &self,
        target: &Target,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        match target {
            Target::Model => self.fill_model(motion, known, opts, progress),
            Target::Character(c) => self.fill_character(c, motion, known, opts, progress),
        }
    }

    /// The up direction and units of `target`'s skeleton: the model's calibration (Y up, in
    /// centimetres) for the model's own; a character's up from its calibration, its units
    /// scaled by its body height against the model's, so that the clean-up's and the physics
    /// measures' thresholds stand for the same lengths on a body of any size and unit.
    pub fn ground(&self, target: &Target) -> Ground {
        match target {
            Target::Model => self.model_ground(),
            Target::Character(c) => self.character_ground(c),
        }
    }

    /// Runs the clean-up `cleanup` on a fill of `target` (what [`Inbetweener::fill`] does after
    /// sampling when [`FillOptions::cleanup`] is set) and returns the feet contacts it held;
    /// `None`, and nothing changed, on a model skeleton that is not a humanoid.
    pub fn clean_up(
        &self,
        target: &Target,
        motion: &mut Motion,
        known: &KnownFrames,
        cleanup: &FeetCleanup,
    ) -> Result<Option<Contacts>> {
        match target {
            Target::Model => self.clean_up_model(motion, known, cleanup),
            Target::Character(c) => self.clean_up_character(c, motion, known, cleanup).map(Some),
        }
    }
}
