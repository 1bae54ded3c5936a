//! `cargo xtask parity-full`: full-size parity of mib-model with PyTorch. Runs
//! `weights_convert/parity_full.py` (needs `weights_convert/.venv` with torch) to write a bundle
//! converted from Lightning checkpoints of the report's exact configuration (256/512/1024, 22
//! joints; LSTM 3 × 256) and one forward of each network into `target/parity-full/` (~85 MB, not
//! committed), then runs the ignored test `mib-tests/tests/parity_full.rs`, which loads the bundle
//! on both backends and prints the max abs difference of every layer.

use anyhow::{Context, Result, bail};
use std::path::Path;
use std::process::Command;

/// Generates the fixture and runs the comparison.
pub fn run() -> Result<()> {
    let python = Path::new("weights_convert/.venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found: create it with `python3 -m venv weights_convert/.venv && \
             weights_convert/.venv/bin/pip install -r weights_convert/requirements.txt` (torch is needed)",
            python.display()
        );
    }
    let out = "target/parity-full";
    let status = Command::new(python)
        .args(["weights_convert/parity_full.py", "--out", out])
        .status()
        .context("running weights_convert/parity_full.py")?;
    if !status.success() {
        bail!("parity_full.py failed");
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "test",
            "-p",
            "mib-tests",
            "--test",
            "parity_full",
            "--",
            "--ignored",
            "--nocapture",
        ])
        .env("MIB_PARITY_DIR", Path::new(out).canonicalize()?)
        .status()
        .context("running the parity_full test")?;
    if !status.success() {
        bail!("full-size parity failed (see the differences above)");
    }
    Ok(())
}
