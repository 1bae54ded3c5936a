//! Robustness: thousands of deterministic mutations of real BVH text (truncations, byte flips,
//! inserted huge numbers, NaN, deleted lines) go through the loader, which must return `Ok` or
//! `Err` and never panic.

use mib_core::BvhClip;
use std::path::Path;

/// SplitMix64: a tiny deterministic generator, so every run tries the same mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "99999999999999999999999",
    "{",
    "}",
    "JOINT",
    "ROOT",
    "End Site",
    "CHANNELS 6",
    "CHANNELS 0",
    "CHANNELS 9999999999",
    "OFFSET",
    "MOTION",
    "Frames:",
    "Frame Time:",
    "Frames: 18446744073709551616",
    "Frame Time: 0",
    "Xrotation",
    "\t",
    "\r\n",
    "\0",
    "é",
];

fn mutate(base: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            break;
        }
        let at = rng.below(b.len());
        match rng.below(6) {
            0 => b.truncate(at),
            1 => b[at] = rng.next() as u8,
            2 => {
                let tok = TOKENS[rng.below(TOKENS.len())].as_bytes();
                b.splice(at..at, tok.iter().copied());
            }
            3 => {
                // Replace the number at `at` with a hostile token.
                let end = (at..b.len())
                    .find(|&i| b[i].is_ascii_whitespace())
                    .unwrap_or(b.len());
                let tok = TOKENS[rng.below(6)].as_bytes();
                b.splice(at..end, tok.iter().copied());
            }
            4 => {
                // Delete one line.
                let start = b[..at]
                    .iter()
                    .rposition(|&c| c == b'\n')
                    .map_or(0, |i| i + 1);
                let end = (at..b.len())
                    .find(|&i| b[i] == b'\n')
                    .map_or(b.len(), |i| i + 1);
                b.drain(start..end);
            }
            _ => {
                // Duplicate a span.
                let len = rng.below(200).min(b.len() - at);
                let span: Vec<u8> = b[at..at + len].to_vec();
                b.splice(at..at, span);
            }
        }
    }
    b
}

#[test]
fn thousands_of_mutations_never_panic() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/test_mocapbank.bvh");
    let full = std::fs::read(&fixture).expect("fixture");
    // A short version of the capture keeps each parse cheap: hierarchy plus 20 frames.
    let text = String::from_utf8(full).expect("utf-8");
    let motion = text.find("MOTION").expect("motion");
    let lines: Vec<&str> = text[motion..].lines().take(3 + 20).collect();
    let short =
        format!("{}{}\n", &text[..motion], lines.join("\n")).replace("Frames:\t455", "Frames:\t20");
    assert!(BvhClip::parse(short.as_bytes(), Path::new("short.bvh")).is_ok());
    let mut rng = Rng(0x5EED);
    let (mut ok, mut err) = (0, 0);
    for _ in 0..4000 {
        let m = mutate(short.as_bytes(), &mut rng);
        match BvhClip::parse(&m, Path::new("mutant.bvh")) {
            Ok(clip) => {
                ok += 1;
                assert!(clip.motion.is_finite());
                // What loads must also write.
                assert!(clip.to_bvh_string(&clip.motion).is_ok());
            }
            Err(e) => {
                err += 1;
                assert!(e.to_string().starts_with("mutant.bvh"), "{e}");
            }
        }
    }
    // Both outcomes occur: the mutations are neither all harmless nor all fatal.
    assert!(ok > 50 && err > 50, "ok {ok}, err {err}");
}
