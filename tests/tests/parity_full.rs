//! Full-size parity: a bundle converted from Lightning checkpoints of the report's exact
//! configuration (UNet 256/512/1024, 22 joints; LSTM 3 × 256) loads strictly, and one forward of
//! each network matches PyTorch within 1e-4 on both backends.
//!
//! The fixture (~85 MB) is not committed: `cargo xtask parity-full` writes it to
//! `target/parity-full/` with torch and then runs this test (`--ignored`). The folder can be
//! overridden with `MIB_PARITY_DIR`.

use std::path::PathBuf;

use mib_model::burn::tensor::Tensor;
use mib_model::weights::HostTensor;
use mib_model::{Backend, Bundle, Kernels};
use mib_tests::{assert_close, host, to_tensor};

const ATOL: f32 = 1e-4;

fn dir() -> PathBuf {
    std::env::var_os("MIB_PARITY_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/parity-full"),
        PathBuf::from,
    )
}

fn golden(name: &str, st: &safetensors::SafeTensors<'_>) -> HostTensor {
    let v = st
        .tensor(&format!("golden.{name}"))
        .unwrap_or_else(|e| panic!("golden.{name}: {e}"));
    HostTensor {
        shape: v.shape().to_vec(),
        data: v
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
    }
}

#[test]
#[ignore = "needs the fixture from `cargo xtask parity-full` (torch)"]
fn full_size_bundle_matches_pytorch() {
    let dir = dir();
    let bytes = std::fs::read(dir.join("full_golden.safetensors"))
        .unwrap_or_else(|e| panic!("{}: {e}; run `cargo xtask parity-full`", dir.display()));
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("golden parses");
    for backend in Backend::ALL {
        let device = backend.device();
        let start = std::time::Instant::now();
        let bundle = Bundle::from_file(dir.join("full.mib.safetensors"), &device)
            .unwrap_or_else(|e| panic!("the full-size bundle does not load: {e}"));
        let cfg = bundle.unet().config();
        assert_eq!(cfg.down_channels, vec![256, 512, 1024]);
        assert_eq!(cfg.n_joints, 22);
        eprintln!("{backend}: bundle loaded in {:.2?}", start.elapsed());
        let input: Tensor<3> = to_tensor(&golden("input", &st), &device);
        let t = golden("t", &st).data;
        let tr = bundle.unet_trace(input, &t, Kernels::default());
        let mut worst = 0f32;
        let mut checks = vec![
            ("time_emb".to_string(), host(tr.time_emb)),
            ("conv0".to_string(), host(tr.conv0)),
        ];
        checks.extend(
            tr.downs
                .into_iter()
                .enumerate()
                .map(|(i, d)| (format!("downs.{i}"), host(d))),
        );
        checks.extend(
            tr.ups
                .into_iter()
                .enumerate()
                .map(|(i, u)| (format!("ups.{i}"), host(u))),
        );
        checks.push(("output_conv".into(), host(tr.output_conv)));
        checks.push(("output".into(), host(tr.output)));
        for (key, got) in &checks {
            let d = assert_close(
                &format!("parity_full/{backend}/{key}"),
                got,
                &golden(key, &st),
                ATOL,
            );
            eprintln!("parity_full {backend:<8} unet {key:<12} max abs diff {d:.3e}");
            worst = worst.max(d);
        }
        let out = bundle
            .lstm_forward(
                to_tensor(&golden("lstm_input", &st), &device),
                Kernels::default(),
            )
            .expect("the full-size bundle has an LSTM");
        let d = assert_close(
            &format!("parity_full/{backend}/lstm_output"),
            &host(out),
            &golden("lstm_output", &st),
            ATOL,
        );
        eprintln!("parity_full {backend:<8} lstm output       max abs diff {d:.3e}");
        println!("PARITY {backend}: unet max abs diff {worst:.3e}, lstm max abs diff {d:.3e}");
    }
}
