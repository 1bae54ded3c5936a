//! # mib-core
//!
//! Motion data for mib: BVH reading and writing, skeletons, forward kinematics, rotation
//! conversions, the interpolation and zero-velocity baselines, windowing and canonicalisation,
//! the LaFAN1 metrics and evaluation protocols. No tensors: this crate depends on glam, serde and
//! serde_json (the mask sidecar) only.
//!
//! ## Conventions
//! - Quaternions are glam's `DQuat`, components `(x, y, z, w)`; the metrics flatten them as
//!   `(w, x, y, z)` like the LaFAN1 code (the order does not change any metric).
//! - Everything is f64 (`DQuat`, `DVec3`), so files round-trip and metrics match the f64 reference.
//! - Angles are radians in the API, degrees in BVH files. A joint with channels
//!   `Zrotation Xrotation Yrotation` has the local rotation `Rz · Rx · Ry` ([`EulerOrder::ZXY`]).
//! - Motion is frame-major: frame `f`, joint `j` at `f * joints + j`. Joints are in file order,
//!   parents before children.
//! - ortho6D is the first two columns of the rotation matrix, column 0 first (Zhou et al. 2019).
//! - Frame ranges that a person types or reads (command lines, messages, JSON files) name their
//!   first and last frame, both included ([`FrameRange`]: `40..54`, `{"first": 40, "last": 54}`);
//!   Rust `Range<usize>` values in the API are half-open as in Rust (`40..55`).
//!
//! ```
//! use mib_core::{BvhClip, KnownFrames, baseline};
//! # let text = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 3\nFrame Time: 0.0333333\n0 0 0 0 0 0\n1 0 0 0 0 0\n2 0 0 0 0 0\n";
//! let clip = BvhClip::parse(text.as_bytes(), "example.bvh".as_ref())?;
//! let known = KnownFrames::from_gaps(clip.motion.frames(), &[1..2])?;
//! let filled = baseline::interpolate(&clip.motion, &known)?;
//! assert_eq!(filled.translation(1, 0).x, 1.0);
//! # Ok::<(), mib_core::Error>(())
//! ```

pub mod baseline;
pub mod bvh;
mod bvh_hierarchy;
pub mod cleanup;
mod error;
pub mod fk;
pub mod humanoid;
pub mod known;
pub mod metrics;
pub mod motion;
pub mod names;
pub mod physics;
pub mod protocol;
pub mod retarget;
pub mod rotation;
pub mod sidecar;
pub mod skeleton;
pub mod window;

pub use bvh::{BvhClip, ChannelData, save_bvh, write_atomic, write_bvh_string};
pub use cleanup::{Contacts, FeetCleanup, Rig, clean_feet};
pub use error::{Error, Result};
pub use fk::{GlobalPoses, forward_kinematics};
pub use humanoid::{HumanoidMap, Role};
pub use known::{FrameRange, KnownFrames};
pub use metrics::{
    Metrics, MetricsAccumulator, PosStats, PosStatsBuilder, frame_l2p_distance, frame_l2q,
};
pub use motion::Motion;
pub use physics::{Ground, Physics, PhysicsAccumulator};
pub use protocol::{Protocol, ProtocolKind};
pub use rotation::{Axis, EulerOrder};
pub use sidecar::{MaskSidecar, ModelProvenance};
pub use skeleton::{Channel, Skeleton};
pub use window::{Canonical, ResolvedCanonical, Rigid};
