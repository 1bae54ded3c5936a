//! The skeleton: joint names, parents, rest offsets and BVH channel layout as parallel arrays,
//! parents before children, validated once when built.

use crate::error::{Error, Result};
use crate::rotation::{Axis, EulerOrder};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// One BVH motion channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    /// Translation along X.
    Xposition,
    /// Translation along Y.
    Yposition,
    /// Translation along Z.
    Zposition,
    /// Rotation about X, degrees.
    Xrotation,
    /// Rotation about Y, degrees.
    Yrotation,
    /// Rotation about Z, degrees.
    Zrotation,
}

impl Channel {
    /// Positions then `Zrotation Xrotation Yrotation`: the six channels of a Bandai or LaFAN1
    /// joint, and the nominal layout of skeletons that come without a file (model bundles).
    pub const POSITION_ZXY: [Channel; 6] = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Zrotation,
        Channel::Xrotation,
        Channel::Yrotation,
    ];

    /// The axis this channel acts on.
    pub fn axis(self) -> Axis {
        match self {
            Channel::Xposition | Channel::Xrotation => Axis::X,
            Channel::Yposition | Channel::Yrotation => Axis::Y,
            Channel::Zposition | Channel::Zrotation => Axis::Z,
        }
    }

    /// Whether this is a rotation channel.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    /// The name used on BVH CHANNELS lines.
    pub fn as_str(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
}

/// A skeleton: parallel arrays indexed by joint, parents before children.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    offsets: Vec<DVec3>,
    channels: Vec<Vec<Channel>>,
    end_sites: Vec<Option<DVec3>>,
    rotation_orders: Vec<Option<EulerOrder>>,
}

impl Skeleton {
    /// Builds and validates a skeleton. `channels[j]` lists joint `j`'s channels in file order;
    /// `end_sites[j]` is the offset of its End Site, if it has one.
    ///
    /// Requirements: all arrays have one entry per joint, joint 0 is the only root, every parent
    /// index is smaller than its child's, joint names are unique, each joint has either no
    /// rotation channels or three about distinct axes, and no channel repeats.
    pub fn new(
        names: Vec<String>,
        parents: Vec<Option<usize>>,
        offsets: Vec<DVec3>,
        channels: Vec<Vec<Channel>>,
        end_sites: Vec<Option<DVec3>>,
    ) -> Result<Self> {
        let n = names.len();
        if n == 0 {
            return Err(Error::InvalidArgument(
                "a skeleton needs at least one joint".into(),
            ));
        }
        if parents.len() != n || offsets.len() != n || channels.len() != n || end_sites.len() != n {
            return Err(Error::Mismatch(
                "skeleton arrays have different lengths".into(),
            ));
        }
        let mut rotation_orders = Vec::with_capacity(n);
        for j in 0..n {
            match parents[j] {
                None if j != 0 => {
                    return Err(Error::InvalidArgument(format!(
                        "joint '{}' has no parent; only joint 0 may be the root",
                        names[j]
                    )));
                }
                Some(_) if j == 0 => {
                    return Err(Error::InvalidArgument("joint 0 must be the root".into()));
                }
                Some(p) if p >= j => {
                    return Err(Error::InvalidArgument(format!(
                        "joint '{}' comes before its parent",
                        names[j]
                    )));
                }
                _ => {}
            }
            if names[..j].contains(&names[j]) {
                return Err(Error::InvalidArgument(format!(
                    "joint name '{}' repeats",
                    names[j]
                )));
            }
            let chans = &channels[j];
            for (i, c) in chans.iter().enumerate() {
                if chans[..i].contains(c) {
                    return Err(Error::InvalidArgument(format!(
                        "joint '{}' lists channel {} twice",
                        names[j],
                        c.as_str()
                    )));
                }
            }
            let rot: Vec<Axis> = chans
                .iter()
                .filter(|c| c.is_rotation())
                .map(|c| c.axis())
                .collect();
            let order = match rot.len() {
                0 => None,
                3 => EulerOrder::from_axes([rot[0], rot[1], rot[2]]),
                k => {
                    return Err(Error::InvalidArgument(format!(
                        "joint '{}' has {k} rotation channels; mib supports 0 or 3",
                        names[j]
                    )));
                }
            };
            rotation_orders.push(order);
        }
        Ok(Skeleton {
            names,
            parents,
            offsets,
            channels,
            end_sites,
            rotation_orders,
        })
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Always false: a skeleton has at least one joint.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Joint names, file order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Parent of each joint (`None` for joint 0).
    pub fn parents(&self) -> &[Option<usize>] {
        &self.parents
    }

    /// Parent indices with `-1` for the root, as PyTorch code stores them.
    pub fn parents_i64(&self) -> Vec<i64> {
        self.parents
            .iter()
            .map(|p| p.map_or(-1, |p| p as i64))
            .collect()
    }

    /// Rest offset of each joint from its parent.
    pub fn offsets(&self) -> &[DVec3] {
        &self.offsets
    }

    /// Channels of each joint, file order.
    pub fn channels(&self) -> &[Vec<Channel>] {
        &self.channels
    }

    /// End Site offset of each joint, if any.
    pub fn end_sites(&self) -> &[Option<DVec3>] {
        &self.end_sites
    }

    /// Euler order of each joint's rotation channels (`None`: the joint has no rotation channels).
    pub fn rotation_orders(&self) -> &[Option<EulerOrder>] {
        &self.rotation_orders
    }

    /// Total number of channels of one frame.
    pub fn channel_count(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }

    /// Index of the joint called `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Whether `ancestor` is `joint` or one of its ancestors.
    pub fn is_ancestor_or_self(&self, ancestor: usize, mut joint: usize) -> bool {
        loop {
            if joint == ancestor {
                return true;
            }
            match self.parents[joint] {
                Some(p) => joint = p,
                None => return false,
            }
        }
    }

    /// Whether two skeletons have the same joints (names and parents) in the same order.
    /// Offsets may differ (actors differ slightly).
    pub fn same_topology(&self, other: &Skeleton) -> bool {
        self.names == other.names && self.parents == other.parents
    }

    /// Human-readable differences in names/parents between two skeletons (empty when the
    /// topology matches).
    pub fn topology_differences(&self, other: &Skeleton) -> Vec<String> {
        let mut out = Vec::new();
        if self.len() != other.len() {
            out.push(format!("{} joints vs {}", self.len(), other.len()));
        }
        for j in 0..self.len().min(other.len()) {
            if self.names[j] != other.names[j] {
                out.push(format!(
                    "joint {j}: '{}' vs '{}'",
                    self.names[j], other.names[j]
                ));
            } else if self.parents[j] != other.parents[j] {
                out.push(format!("joint '{}': different parent", self.names[j]));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(parents: Vec<Option<usize>>) -> Result<Skeleton> {
        let n = parents.len();
        Skeleton::new(
            (0..n).map(|i| format!("j{i}")).collect(),
            parents,
            vec![DVec3::ZERO; n],
            vec![vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]; n],
            vec![None; n],
        )
    }

    #[test]
    fn validates_parent_order() {
        assert!(chain(vec![None, Some(0), Some(1)]).is_ok());
        assert!(chain(vec![None, Some(2), Some(0)]).is_err());
        assert!(chain(vec![None, None]).is_err());
        let s = chain(vec![None, Some(0), Some(0)]).expect("valid");
        assert_eq!(s.rotation_orders()[1], Some(EulerOrder::ZXY));
        assert!(s.is_ancestor_or_self(0, 2));
        assert!(!s.is_ancestor_or_self(1, 2));
    }

    #[test]
    fn rejects_two_rotation_channels() {
        let r = Skeleton::new(
            vec!["a".into()],
            vec![None],
            vec![DVec3::ZERO],
            vec![vec![Channel::Xrotation, Channel::Yrotation]],
            vec![None],
        );
        assert!(r.is_err());
    }
}
