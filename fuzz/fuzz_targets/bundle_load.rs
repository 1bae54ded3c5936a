//! Fuzz target: arbitrary bytes through mib-model's bundle loaders, the metadata-only reader
//! (`BundleMeta::from_bundle_bytes`) and the full one (`Inbetweener::from_bytes`: tensors,
//! networks, packed kernels). Untrusted `.safetensors` bytes must give an error, never a panic,
//! an abort or a huge allocation. Run with `cargo +nightly fuzz run bundle_load` from the
//! repository root (see fuzz/README.md).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let meta = mib_model::BundleMeta::from_bundle_bytes(data);
    let model = mib_model::Inbetweener::from_bytes(data.to_vec());
    // Both read the same metadata document: the full loader accepts only what the metadata
    // reader accepts, and reads the same metadata from it.
    if let Ok(model) = &model {
        let meta = meta
            .as_ref()
            .expect("the metadata reader accepts a loadable bundle");
        assert_eq!(model.meta(), meta);
    }
});
