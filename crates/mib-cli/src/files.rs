//! Shared plumbing of the subcommands: finding BVH files, loading them with progress, resolving
//! canonicalisation options, progress bars.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle, TermLike};
use mib_core::{BvhClip, Canonical, Skeleton};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// All BVH files named or found (recursively, sorted) under the inputs.
pub fn collect_bvh(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let before = out.len();
            walk(input, &mut out).with_context(|| format!("{}", input.display()))?;
            if out.len() == before {
                bail!("{}: no .bvh files in this directory", input.display());
            }
        } else if input.is_file() {
            out.push(input.clone());
        } else {
            bail!("{}: no such file or directory", input.display());
        }
    }
    Ok(out)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out)?;
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
    Ok(())
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: usize, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    if !std::io::stderr().is_terminal() {
        // A log file or CI: plain lines now and then instead of nothing.
        pb.set_draw_target(ProgressDrawTarget::term_like_with_hz(
            Box::new(LogLines::new()),
            1,
        ));
    }
    pb.set_message(what.to_string());
    pb
}

/// A progress "terminal" for a stderr that is not one: after the first 5 s, the bar's line at
/// most every 15 s, as plain text (no cursor movement).
#[derive(Debug)]
struct LogLines {
    start: Instant,
    last: Mutex<Option<Instant>>,
}

impl LogLines {
    const QUIET_START: Duration = Duration::from_secs(5);
    const INTERVAL: Duration = Duration::from_secs(15);

    fn new() -> Self {
        Self {
            start: Instant::now(),
            last: Mutex::new(None),
        }
    }
}

impl TermLike for LogLines {
    fn width(&self) -> u16 {
        100
    }

    fn move_cursor_up(&self, _n: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_down(&self, _n: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_right(&self, _n: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_left(&self, _n: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn write_line(&self, s: &str) -> std::io::Result<()> {
        self.write_str(s)
    }

    fn write_str(&self, s: &str) -> std::io::Result<()> {
        let now = Instant::now();
        if s.trim().is_empty() || now.duration_since(self.start) < Self::QUIET_START {
            return Ok(());
        }
        let Ok(mut last) = self.last.lock() else {
            return Ok(());
        };
        if last.is_some_and(|t| now.duration_since(t) < Self::INTERVAL) {
            return Ok(());
        }
        *last = Some(now);
        eprintln!("{}", s.trim());
        Ok(())
    }

    fn clear_line(&self) -> std::io::Result<()> {
        Ok(())
    }

    fn flush(&self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Loads every file, with a progress bar; the first failure aborts.
pub fn load_all(paths: &[PathBuf], what: &str) -> Result<Vec<BvhClip>> {
    let pb = progress(paths.len(), what);
    let mut clips = Vec::with_capacity(paths.len());
    for p in paths {
        clips.push(BvhClip::load(p)?);
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(clips)
}

/// Canonicalisation settings from the command-line options.
pub fn canonical(
    skeleton: &Skeleton,
    joint: Option<&str>,
    axis: Option<[f64; 3]>,
    facing_frame: usize,
) -> Result<Canonical> {
    let trajectory_joint = match joint {
        Some(name) => Some(skeleton.find(name).with_context(|| {
            format!("--trajectory-joint: no joint named '{name}' in the skeleton")
        })?),
        None => None,
    };
    Ok(Canonical {
        trajectory_joint,
        forward_axis: axis.map(|a| glam::DVec3::from_array(a).normalize()),
        facing_frame,
    })
}

/// Refuses clips whose joints differ from the first clip's.
pub fn check_topology(reference: &Skeleton, clip: &Skeleton, path: &Path) -> Result<()> {
    let diffs = reference.topology_differences(clip);
    if !diffs.is_empty() {
        bail!(
            "{}: skeleton differs from the first clip's ({})",
            path.display(),
            diffs.join("; ")
        );
    }
    Ok(())
}
