//! `cargo xtask blender-addon`: packs `integrations/blender/mib_blender/` into the zip that
//! Blender's "Install add-on" takes (`target/mib_blender.zip`, the package folder at its root).
//!
//! The zip is written here (stored entries, no compression: the add-on is a few tens of kB), so
//! packaging needs neither a zip crate nor a system tool, and the same sources give the same
//! bytes: entries sorted by path, fixed timestamps, `__pycache__` and `.pyc` files left out.
//! The Blender test of `mib-cli` (`tests/blender_addon.rs`) builds its zip with this same file.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// The add-on's package folder, relative to the workspace root.
pub const SOURCE: &str = "integrations/blender/mib_blender";
/// Where `cargo xtask blender-addon` writes the zip by default, relative to the workspace root.
pub const DEFAULT_OUT: &str = "target/mib_blender.zip";

/// Writes the add-on zip of the package folder `source` to `out`; returns the entry names.
pub fn build_zip(source: &Path, out: &Path) -> io::Result<Vec<String>> {
    let package = source
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| io::Error::other(format!("{}: not a folder name", source.display())))?
        .to_string();
    let mut files = Vec::new();
    collect(source, &mut files)?;
    files.sort();
    if !files.iter().any(|f| f == Path::new("__init__.py")) {
        return Err(io::Error::other(format!(
            "{}: no __init__.py, not a Blender add-on",
            source.display()
        )));
    }
    let mut zip = ZipWriter::default();
    let mut names = Vec::new();
    for rel in &files {
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        let name = format!("{package}/{}", parts.join("/"));
        zip.add(&name, &fs::read(source.join(rel))?)?;
        names.push(name);
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir)?;
    }
    fs::write(out, zip.finish()?)?;
    Ok(names)
}

/// Runs the task: the zip at `out`, with a line naming it.
pub fn run(out: &Path) -> anyhow::Result<()> {
    let names = build_zip(Path::new(SOURCE), out)?;
    println!(
        "{}: {} files of {SOURCE}; install it in Blender (Edit ▸ Preferences ▸ Add-ons ▸ Install…)",
        out.display(),
        names.len()
    );
    Ok(())
}

/// Files under `dir` (relative paths), without caches and compiled Python.
fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> io::Result<()> {
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        for entry in fs::read_dir(dir.join(&rel))? {
            let entry = entry?;
            let name = entry.file_name();
            let name_s = name.to_string_lossy();
            if name_s == "__pycache__" || name_s.ends_with(".pyc") || name_s.starts_with('.') {
                continue;
            }
            let path = rel.join(&name);
            if entry.file_type()?.is_dir() {
                stack.push(path);
            } else {
                out.push(path);
            }
        }
    }
    Ok(())
}

/// A minimal writer of zip archives with stored (uncompressed) entries (APPNOTE 6.3, no zip64).
#[derive(Default)]
struct ZipWriter {
    bytes: Vec<u8>,
    central: Vec<u8>,
    entries: u16,
}

/// 1980-01-01 00:00 in MS-DOS date and time (the zip epoch): every entry gets it.
const DOS_TIME: u16 = 0;
const DOS_DATE: u16 = (1 << 5) | 1;

impl ZipWriter {
    fn add(&mut self, name: &str, data: &[u8]) -> io::Result<()> {
        let too_big = || io::Error::other(format!("{name}: too large for a zip without zip64"));
        let offset = u32::try_from(self.bytes.len()).map_err(|_| too_big())?;
        let size = u32::try_from(data.len()).map_err(|_| too_big())?;
        let name_len = u16::try_from(name.len()).map_err(|_| too_big())?;
        self.entries = self.entries.checked_add(1).ok_or_else(too_big)?;
        let crc = crc32(data);
        // Bit 11: the name is UTF-8.
        let flags: u16 = 1 << 11;
        let local = &mut self.bytes;
        local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        for v in [20u16, flags, 0, DOS_TIME, DOS_DATE] {
            local.extend_from_slice(&v.to_le_bytes());
        }
        for v in [crc, size, size] {
            local.extend_from_slice(&v.to_le_bytes());
        }
        for v in [name_len, 0] {
            local.extend_from_slice(&v.to_le_bytes());
        }
        local.extend_from_slice(name.as_bytes());
        local.extend_from_slice(data);

        let c = &mut self.central;
        c.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        // Made by: Unix (3), spec 2.0; needed 2.0.
        for v in [(3u16 << 8) | 20, 20, flags, 0, DOS_TIME, DOS_DATE] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        for v in [crc, size, size] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        // Name length, extra, comment, disk, internal attributes.
        for v in [name_len, 0, 0, 0, 0] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        // External attributes: a regular file, rw-r--r--.
        c.extend_from_slice(&((0o100_644u32) << 16).to_le_bytes());
        c.extend_from_slice(&offset.to_le_bytes());
        c.extend_from_slice(name.as_bytes());
        Ok(())
    }

    fn finish(mut self) -> io::Result<Vec<u8>> {
        let too_big = || io::Error::other("the add-on is too large for a zip without zip64");
        let start = u32::try_from(self.bytes.len()).map_err(|_| too_big())?;
        let size = u32::try_from(self.central.len()).map_err(|_| too_big())?;
        self.bytes.extend_from_slice(&self.central);
        self.bytes.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
        for v in [0u16, 0, self.entries, self.entries] {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        self.bytes.extend_from_slice(&size.to_le_bytes());
        self.bytes.extend_from_slice(&start.to_le_bytes());
        self.bytes.extend_from_slice(&0u16.to_le_bytes());
        Ok(self.bytes)
    }
}

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), as zip wants it.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_check_value() {
        // The standard check value of CRC-32/ISO-HDLC.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }
}
