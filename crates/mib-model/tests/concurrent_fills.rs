//! `Inbetweener` is shared between threads: two fills at once on two threads give the same bits
//! as the same fills one after the other, and so do two transitions.

use std::path::Path;

use mib_core::{BvhClip, KnownFrames, Motion};
use mib_model::{FillOptions, Inbetweener, SamplerKind, Target, TransitionOptions};

const SAMPLE: &str = include_str!("../../mib-cli/assets/sample.bvh");

fn assert_send_sync<T: Send + Sync>() {}

#[test]
fn fills_on_two_threads_at_once_match_fills_one_after_the_other() {
    assert_send_sync::<Inbetweener>();
    let model = Inbetweener::default_model().expect("default model");
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let n = model.window();
    let windows = [
        clip.motion.slice(0..n).expect("window"),
        clip.motion.slice(60..60 + n).expect("window"),
    ];
    let knowns = [
        KnownFrames::from_gaps(n, &[17..32]).expect("gap"),
        KnownFrames::from_gaps(n, &[5..12, 25..45]).expect("gaps"),
    ];
    let opts = |seed| FillOptions {
        sampler: SamplerKind::Ddim { steps: 10 },
        seed,
        ..FillOptions::default()
    };
    let fill = |i: usize| -> Motion {
        model
            .fill(&Target::Model, &windows[i], &knowns[i], &opts(i as u64 + 3))
            .expect("fills")
    };
    let sequential = [fill(0), fill(1)];
    for _ in 0..3 {
        let concurrent = std::thread::scope(|s| {
            let h0 = s.spawn(|| fill(0));
            let h1 = s.spawn(|| fill(1));
            [h0.join().expect("thread 0"), h1.join().expect("thread 1")]
        });
        assert_eq!(concurrent, sequential);
    }

    // Transitions too (they fill through the same path).
    let (a, b) = (
        clip.motion.slice(0..45).expect("A"),
        clip.motion.slice(70..115).expect("B"),
    );
    let t = |frames: usize| {
        let o = TransitionOptions {
            fill: opts(7),
            ..TransitionOptions::default()
        };
        model
            .transition(&Target::Model, &a, &b, frames, &o)
            .expect("transition")
    };
    let sequential = [t(10), t(20)];
    let concurrent = std::thread::scope(|s| {
        let h0 = s.spawn(|| t(10));
        let h1 = s.spawn(|| t(20));
        [h0.join().expect("thread 0"), h1.join().expect("thread 1")]
    });
    assert_eq!(concurrent, sequential);
}
