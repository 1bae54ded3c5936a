//! Which joints are the body and which are bookkeeping: the rule that decides, from the clip
//! alone, that a joint at the top of the hierarchy (Bandai's `joint_Root`, Character Creator's
//! `CC_Base_BoneRoot`, Unreal's `root`, a `Reference` joint) does not follow the body, so that
//! the viewer neither draws a bone from it nor frames the camera around it.

use glam::DVec3;

/// A top joint further than this many body sizes from the body root does not follow the body.
pub const FAR: f64 = 1.0;
/// The body root must travel more than this many body sizes before "travels much less than the
/// body root" is judged at all (a clip that stands perfectly still says nothing about who follows
/// whom). Small: a Bandai actor raising a hand moves the hips by 0.4 % of the body size.
pub const MOVES: f64 = 1e-4;
/// A top joint that travels less than this fraction of the body root's travel lags behind it.
pub const LAG: f64 = 0.25;

/// The bookkeeping joints of a clip, top-down (root first); empty when the whole skeleton is
/// the body.
///
/// `parents` is the skeleton's parent array (parents before children); `frames` holds the world
/// position of every joint at each frame.
///
/// # The rule
///
/// Only the *top chain* is considered: the root and the chain of single-child joints below it,
/// down to the **body root** — the first joint with two or more child joints (the hips). Below
/// the body root everything is body. When the chain ends in a leaf (a single joint, a pure
/// chain), or the skeleton has several roots, there is no body to compare with and nothing is
/// excluded.
///
/// With the **body size** `S` (the median over frames of the largest side of the box around the
/// body root and its descendants), the **travel** of a joint (the largest side of the box around
/// its world positions over the clip) and its **distance** to the body root (median over frames),
/// a top-chain joint does **not follow the body** when either
///
/// - it is **far**: its distance to the body root is at least [`FAR`]` · S` (a bone longer
///   than the whole character is not part of it — Bandai's static `joint_Root` at the origin
///   with the hips metres away), or
/// - it **lags**: the body root travels more than [`MOVES`]` · S` and the joint travels less
///   than [`LAG`] times as far (a static or nearly static root while the character moves; a
///   generated clip's root jitters by model noise, so "static" must not mean "bit-exact").
///
/// The deepest top-chain joint that does not follow the body, and every joint above it, are
/// bookkeeping (the body hangs below them). A top joint that moves with the body root at a
/// small offset (3ds Max's `Bip01` above `Bip01 Pelvis`, a root-motion `root` carried on the
/// floor under the hips) follows the body: it is kept and its bone drawn, since it is where the
/// body is and shows how the character is carried. A body size of zero or a non-finite position
/// excludes nothing.
pub fn bookkeeping_joints(parents: &[Option<usize>], frames: &[&[DVec3]]) -> Vec<usize> {
    let n = parents.len();
    if n < 2 || frames.is_empty() || frames.iter().any(|f| f.len() != n) {
        return Vec::new();
    }
    let mut children = vec![Vec::new(); n];
    let mut roots = Vec::new();
    for (j, p) in parents.iter().enumerate() {
        match p {
            Some(p) if *p < n => children[*p].push(j),
            Some(_) => return Vec::new(),
            None => roots.push(j),
        }
    }
    let [root] = roots[..] else {
        return Vec::new();
    };
    let mut chain = Vec::new();
    let mut body_root = root;
    while let [only] = children[body_root][..] {
        chain.push(body_root);
        body_root = only;
    }
    if chain.is_empty() || children[body_root].is_empty() {
        return Vec::new();
    }

    let mut body = vec![body_root];
    let mut i = 0;
    while let Some(&j) = body.get(i) {
        body.extend_from_slice(&children[j]);
        i += 1;
    }
    let mut sizes: Vec<f64> = frames
        .iter()
        .map(|pos| extent(body.iter().map(|&j| pos[j])))
        .collect();
    let size = median(&mut sizes);
    if !(size.is_finite() && size > 0.0) {
        return Vec::new();
    }
    let travel = |j: usize| extent(frames.iter().map(|pos| pos[j]));
    let hips_travel = travel(body_root);
    let follows = |j: usize| {
        let mut d: Vec<f64> = frames
            .iter()
            .map(|pos| pos[j].distance(pos[body_root]))
            .collect();
        let far = median(&mut d) >= FAR * size;
        let lags = hips_travel > MOVES * size && travel(j) < LAG * hips_travel;
        !(far || lags)
    };
    match chain.iter().rposition(|&j| !follows(j)) {
        Some(deepest) => chain[..=deepest].to_vec(),
        None => Vec::new(),
    }
}

/// The largest side of the box around `points` (0 for none; NaN if any is not finite).
fn extent(points: impl Iterator<Item = DVec3>) -> f64 {
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for p in points {
        if !p.is_finite() {
            return f64::NAN;
        }
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if lo.cmple(hi).all() {
        (hi - lo).max_element()
    } else {
        0.0
    }
}

/// The median (upper one for an even count; NaN for none or if any value is NaN).
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() || v.iter().any(|x| x.is_nan()) {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small body (hips, spine, two legs; about 1.7 tall) at `hips` in each frame, under a
    /// top chain whose joints are at `top[k](frame, hips)`.
    fn clip(
        top: &[&dyn Fn(usize, DVec3) -> DVec3],
        hips: &dyn Fn(usize) -> DVec3,
        frames: usize,
    ) -> (Vec<Option<usize>>, Vec<Vec<DVec3>>) {
        let t = top.len();
        let mut parents: Vec<Option<usize>> = (0..t).map(|k| k.checked_sub(1)).collect();
        let h = t;
        parents.push(t.checked_sub(1));
        parents.extend([Some(h), Some(h), Some(h)]);
        let poses = (0..frames)
            .map(|f| {
                let p = hips(f);
                let mut pos: Vec<DVec3> = top.iter().map(|g| g(f, p)).collect();
                pos.push(p);
                pos.push(p + DVec3::new(0.0, 0.8, 0.0));
                pos.push(p + DVec3::new(0.1, -0.9, 0.0));
                pos.push(p + DVec3::new(-0.1, -0.9, 0.0));
                pos
            })
            .collect();
        (parents, poses)
    }

    fn run(parents: &[Option<usize>], poses: &[Vec<DVec3>]) -> Vec<usize> {
        let frames: Vec<&[DVec3]> = poses.iter().map(Vec::as_slice).collect();
        bookkeeping_joints(parents, &frames)
    }

    /// Hips walking along +X at 1.5 per second (30 fps), 4 away from the origin in Z.
    fn walking(f: usize) -> DVec3 {
        DVec3::new(0.05 * f as f64, 0.9, -4.0)
    }

    #[test]
    fn bandai_static_root_at_the_origin_is_bookkeeping() {
        let (parents, poses) = clip(&[&|_, _| DVec3::ZERO], &walking, 30);
        assert_eq!(run(&parents, &poses), vec![0]);
        // A generated clip: the root jitters by model noise.
        let (parents, poses) = clip(
            &[&|f, _| DVec3::splat(1e-4 * (f as f64).sin())],
            &walking,
            30,
        );
        assert_eq!(run(&parents, &poses), vec![0]);
        // Far even when nothing moves (a single rest frame).
        let (parents, poses) = clip(&[&|_, _| DVec3::ZERO], &walking, 1);
        assert_eq!(run(&parents, &poses), vec![0]);
        // Static at the origin right under standing hips that sway by 10 cm, or drift by 6 mm
        // (Bandai's raise-up-left-hand clips): it lags.
        for amplitude in [0.05, 0.003] {
            let sway = move |f: usize| DVec3::new(amplitude * (f as f64 * 0.3).sin(), 0.9, 0.0);
            let (parents, poses) = clip(&[&|_, _| DVec3::ZERO], &sway, 30);
            assert_eq!(run(&parents, &poses), vec![0], "sway {amplitude}");
        }
    }

    #[test]
    fn a_chain_of_bookkeeping_joints_is_excluded_down_to_the_deepest() {
        // Reference (static, at the origin) → root (static) → Hips.
        let (parents, poses) = clip(
            &[&|_, _| DVec3::ZERO, &|_, _| DVec3::new(0.0, 0.0, -0.1)],
            &walking,
            30,
        );
        assert_eq!(run(&parents, &poses), vec![0, 1]);
        // A static Reference above a root that follows the hips: only the Reference.
        let (parents, poses) = clip(
            &[&|_, _| DVec3::ZERO, &|_, h| h - DVec3::new(0.0, 0.05, 0.0)],
            &walking,
            30,
        );
        assert_eq!(run(&parents, &poses), vec![0]);
    }

    #[test]
    fn root_that_is_the_hips_excludes_nothing() {
        let (parents, poses) = clip(&[], &walking, 30);
        assert_eq!(parents[0], None);
        assert!(run(&parents, &poses).is_empty());
    }

    #[test]
    fn root_moving_with_the_hips_at_a_small_offset_is_body() {
        // Bip01 above Bip01 Pelvis: a constant small offset.
        let (parents, poses) = clip(&[&|_, h| h + DVec3::new(0.0, 0.05, 0.02)], &walking, 30);
        assert!(run(&parents, &poses).is_empty());
        // A root-motion root carried on the floor under the hips.
        let (parents, poses) = clip(&[&|_, h| DVec3::new(h.x, 0.0, h.z)], &walking, 30);
        assert!(run(&parents, &poses).is_empty());
    }

    #[test]
    fn degenerate_skeletons_exclude_nothing() {
        // One joint.
        assert!(run(&[None], &[vec![DVec3::ZERO], vec![DVec3::X]]).is_empty());
        // A pure chain (no joint with two children): no body to compare with.
        let parents = [None, Some(0), Some(1)];
        let poses = vec![vec![DVec3::ZERO, DVec3::Y * 5.0, DVec3::Y * 6.0]; 3];
        assert!(run(&parents, &poses).is_empty());
        // A body of size zero, no frames, mismatched lengths, non-finite positions.
        let (parents, _) = clip(&[&|_, _| DVec3::ZERO], &walking, 1);
        let flat = vec![vec![DVec3::ONE; parents.len()]; 2];
        assert!(run(&parents, &flat).is_empty());
        assert!(bookkeeping_joints(&parents, &[]).is_empty());
        assert!(run(&parents, &[vec![DVec3::ONE; 2]]).is_empty());
        let (parents, mut poses) = clip(&[&|_, _| DVec3::ZERO], &walking, 3);
        poses[1][2].x = f64::NAN;
        assert!(run(&parents, &poses).is_empty());
        // Several roots, or a parent out of range.
        assert!(run(&[None, None], &[vec![DVec3::ZERO; 2]]).is_empty());
        assert!(run(&[None, Some(7)], &[vec![DVec3::ZERO; 2]]).is_empty());
    }
}
