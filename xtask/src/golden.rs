//! `cargo xtask golden`: regenerates the golden fixtures in `tests/golden/` by running the seeded
//! PyTorch reference (`weights_convert/golden.py`). Needs `weights_convert/.venv` with torch
//! (`python3 -m venv weights_convert/.venv && weights_convert/.venv/bin/pip install -r
//! weights_convert/requirements.txt`).

use anyhow::{Context, Result, bail};
use std::path::Path;
use std::process::Command;

/// Runs the generator.
pub fn run() -> Result<()> {
    let python = Path::new("weights_convert/.venv/bin/python");
    if !python.exists() {
        bail!(
            "{} not found: create it with `python3 -m venv weights_convert/.venv && \
             weights_convert/.venv/bin/pip install -r weights_convert/requirements.txt` (torch is needed)",
            python.display()
        );
    }
    let status = Command::new(python)
        .args(["weights_convert/golden.py", "--out", "tests/golden"])
        .status()
        .context("running weights_convert/golden.py")?;
    if !status.success() {
        bail!("golden.py failed");
    }
    println!("tests/golden regenerated; `git diff --stat tests/golden` shows what changed");
    Ok(())
}
