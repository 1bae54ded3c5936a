use mib_core::{BvhClip, HumanoidMap};
fn main() {
    for a in std::env::args().skip(1) {
        let clip = BvhClip::load(a.as_ref()).unwrap();
        let m = HumanoidMap::detect_partial(&clip.skeleton, Some((&clip.motion, 0))).unwrap();
        println!("== {a}\n{m}{:?}", m.validate().err());
    }
}
