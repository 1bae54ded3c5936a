//! `cargo xtask data`: unpacks the Bandai-Namco motion archive into a git-ignored folder, where
//! the dataset tests (`MIB_DATA_DIR`, default `data/bandai2`) find it, and lays out the CMU pool
//! beside it (`data/pool/{train,val}`, links to the files in `../shared/data/cmu-pool`) by the
//! fixed split of [`POOL_VAL_SUBJECTS`].

use anyhow::{Context, Result, bail};
use std::path::Path;
use std::process::Command;

/// The CMU subjects of the pool's validation split, on both rigs (`cmu-daz/09_*.bvh`,
/// `cmu-cc/003_*.bvh`, …): walks on uneven terrain (3), runs (9) and everyday actions (13). Fixed:
/// models are compared on it.
pub const POOL_VAL_SUBJECTS: &[u32] = &[3, 9, 13];

/// The pool's rigs that map onto the model. ReActIdle (`reactidle/`) is not among them: its arms
/// end at the forearms (the hands are end sites), and a hand is a required role.
const POOL_RIGS: &[&str] = &["cmu-daz", "cmu-cc"];

/// Links the pool's clips into `out/train` and `out/val` by subject (idempotent).
pub fn pool(src: &Path, out: &Path) -> Result<()> {
    if !src.is_dir() {
        println!("{}: not found; no pool laid out", src.display());
        return Ok(());
    }
    let src = std::fs::canonicalize(src)?;
    let tmp = out.with_extension("partial");
    let _ = std::fs::remove_dir_all(&tmp);
    let mut counts = [0usize; 2];
    for rig in POOL_RIGS {
        let mut files: Vec<_> = std::fs::read_dir(src.join(rig))
            .with_context(|| src.join(rig).display().to_string())?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
            .collect();
        files.sort();
        for f in files {
            let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            let Some(subject) = name.split('_').next().and_then(|s| s.parse::<u32>().ok()) else {
                bail!("{}: no subject number in the name", f.display());
            };
            let val = POOL_VAL_SUBJECTS.contains(&subject);
            let dir = tmp.join(if val { "val" } else { "train" }).join(rig);
            std::fs::create_dir_all(&dir)?;
            std::os::unix::fs::symlink(&f, dir.join(name))?;
            counts[usize::from(val)] += 1;
        }
    }
    if out.exists() {
        std::fs::remove_dir_all(out)?;
    }
    std::fs::rename(&tmp, out)?;
    println!(
        "laid out {} train and {} val clips of the CMU pool in {} (val subjects {:?})",
        counts[0],
        counts[1],
        out.display(),
        POOL_VAL_SUBJECTS
    );
    Ok(())
}

/// Unpacks `archive` into `out` unless `out` already holds `train/` and `val/`; then lays out the
/// pool (`cmu-pool` beside the archive) in `pool` beside `out`.
pub fn run(archive: &Path, out: &Path) -> Result<()> {
    let pool_src = archive.with_file_name("cmu-pool");
    let pool_out = out.with_file_name("pool");
    unpack(archive, out)?;
    pool(&pool_src, &pool_out)
}

fn unpack(archive: &Path, out: &Path) -> Result<()> {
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
