//! `cargo xtask data`: unpacks the Bandai-Namco motion archive into a git-ignored folder, where
//! the dataset tests (`MIB_DATA_DIR`, default `data/bandai2`) find it.

use anyhow::{Context, Result, bail};
use std::path::Path;
use std::process::Command;

/// Unpacks `archive` into `out` unless `out` already holds `train/` and `val/`.
pub fn run(archive: &Path, out: &Path) -> Result<()> {
    if out.join("train").is_dir() && out.join("val").is_dir() {
        println!(
            "{} already holds train/ and val/; nothing to do",
            out.display()
        );
        return Ok(());
    }
    if !archive.is_file() {
        bail!(
            "{}: archive not found (it lives in ../shared/data beside the repository)",
            archive.display()
        );
    }
    let tmp = out.with_extension("partial");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).with_context(|| tmp.display().to_string())?;
    let status = Command::new("tar")
        .arg("-xJf")
        .arg(archive)
        .arg("-C")
        .arg(&tmp)
        .status()
        .context("running tar")?;
    if !status.success() {
        bail!("tar failed on {}", archive.display());
    }
    if out.exists() {
        std::fs::remove_dir_all(out)?;
    }
    std::fs::rename(&tmp, out)?;
    let count = |d: &str| {
        std::fs::read_dir(out.join(d))
            .map(|r| r.count())
            .unwrap_or(0)
    };
    println!(
        "unpacked {} train and {} val clips into {}",
        count("train"),
        count("val"),
        out.display()
    );
    Ok(())
}
