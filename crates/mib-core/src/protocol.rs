//! Evaluation protocols as data: window length and offset, how windows are enumerated, the facing
//! frame, and for each case the known-frame mask and the frames evaluated.

use crate::error::{Error, Result};
use crate::known::KnownFrames;
use crate::window::window_starts;
use serde::{Deserialize, Serialize};

/// A named protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProtocolKind {
    /// The report's protocol: 50-frame windows every 20 frames, one centred gap of 5, 10 or 15.
    Seed,
    /// The LaFAN1 benchmark: 65-frame windows every 40 frames, 10 context frames, a target at
    /// frame `10 + n`, transitions of n = 5, 15, 30, 45.
    Lafan1,
    /// Long gaps: the seed protocol's centred gap in 120-frame windows every 40 frames, so that
    /// gaps up to 90 frames (3 s at 30 fps) keep at least 15 known frames on each side.
    Long,
}

crate::named_enum! {
    ProtocolKind, "protocol", Error, Error::InvalidArgument;
    Seed => "seed",
    Lafan1 => "lafan1",
    Long => "long",
}

impl ProtocolKind {
    /// The default gap lengths.
    pub fn default_gaps(self) -> &'static [usize] {
        match self {
            ProtocolKind::Seed => &[5, 10, 15],
            ProtocolKind::Lafan1 => &[5, 15, 30, 45],
            ProtocolKind::Long => &[30, 45, 60, 90],
        }
    }
}

/// One evaluation case: the frames of each window used, which are known, which are evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// The gap (transition) length.
    pub gap: usize,
    /// Only the first `frames` frames of each window take part (LaFAN1 crops after the target).
    pub frames: usize,
    /// Known frames of the cropped window.
    pub known: KnownFrames,
}

/// A protocol with its cases.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// Which protocol.
    pub kind: ProtocolKind,
    /// Window length.
    pub window: usize,
    /// Offset between window starts.
    pub offset: usize,
    /// The facing frame of canonicalisation.
    pub facing_frame: usize,
    /// The cases, one per gap.
    pub cases: Vec<Case>,
}

impl Protocol {
    /// The protocol with the given gaps (`None`: its defaults).
    pub fn new(kind: ProtocolKind, gaps: Option<&[usize]>) -> Result<Self> {
        let gaps = gaps.unwrap_or(kind.default_gaps());
        let (window, offset) = match kind {
            ProtocolKind::Seed => (50, 20),
            ProtocolKind::Lafan1 => (65, 40),
            ProtocolKind::Long => (120, 40),
        };
        let cases = gaps
            .iter()
            .map(|&gap| match kind {
                ProtocolKind::Seed | ProtocolKind::Long => {
                    // The gap must leave known frames on both sides.
                    if gap == 0 || gap + 2 > window {
                        return Err(Error::InvalidArgument(format!(
                            "gap {gap} does not fit a {window}-frame window with a known frame on each side"
                        )));
                    }
                    let start = (window - gap) / 2;
                    Ok(Case { gap, frames: window, known: KnownFrames::from_gaps(window, &[start..start + gap])? })
                }
                ProtocolKind::Lafan1 => {
                    if gap == 0 || 10 + gap >= window {
                        return Err(Error::InvalidArgument(format!(
                            "transition {gap} does not fit a {window}-frame window after 10 context frames"
                        )));
                    }
                    let frames = 10 + gap + 1;
                    Ok(Case { gap, frames, known: KnownFrames::from_gaps(frames, &[10..10 + gap])? })
                }
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Protocol {
            kind,
            window,
            offset,
            facing_frame: 9,
            cases,
        })
    }

    /// Window start frames in a clip of `frames` frames.
    pub fn window_starts(&self, frames: usize) -> Vec<usize> {
        window_starts(frames, self.window, self.offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_gaps_are_centred() {
        let p = Protocol::new(ProtocolKind::Seed, None).expect("valid");
        assert_eq!(p.cases[0].known.gaps(), vec![22..27]);
        assert_eq!(p.cases[2].known.gaps(), vec![17..32]);
        let l = Protocol::new(ProtocolKind::Lafan1, None).expect("valid");
        assert_eq!(l.cases[3].known.gaps(), vec![10..55]);
        let long = Protocol::new(ProtocolKind::Long, None).expect("valid");
        assert_eq!(long.window, 120);
        assert_eq!(long.cases[3].known.gaps(), vec![15..105]);
        assert!(Protocol::new(ProtocolKind::Long, Some(&[119])).is_err());
        assert_eq!(l.cases[3].frames, 56);
        assert!(Protocol::new(ProtocolKind::Seed, Some(&[49])).is_err());
    }
}
