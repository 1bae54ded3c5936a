//! The default model, embedded in the binary: a rotation UNet and position LSTM trained on the
//! Bandai-Namco-Research-Motiondataset-2 train split (CC BY-NC 4.0 — the weights are for
//! non-commercial use only). `MODEL_CARD.md` at the repository root gives its provenance and
//! validation metrics.

use crate::error::Result;
use crate::fill::inbetweener::Inbetweener;

/// The bytes of the embedded default bundle (256-byte aligned).
pub fn bytes() -> &'static [u8] {
    crate::include_bundle!("../../assets/default.mib.safetensors")
}

impl Inbetweener {
    /// The embedded default model (see [`bytes`]). Fails only if the embedded bundle is corrupt,
    /// which the test suite rules out.
    pub fn default_model() -> Result<Inbetweener> {
        Inbetweener::from_bytes(bytes())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn embedded_bundle_loads_and_is_aligned() {
        let b = super::bytes();
        assert_eq!(b.as_ptr() as usize % 256, 0);
        let model = crate::fill::inbetweener::Inbetweener::default_model()
            .expect("the embedded bundle loads");
        assert_eq!(model.window(), 50);
        assert!(model.has_lstm());
        assert_eq!(model.skeleton().len(), 22);
    }
}
