//! Output files, written atomically (temporary file + rename): an interrupted run leaves no
//! half-written file.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!("{}{}", temp_prefix(&name), std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        // a full disk, or a folder where the file should go: no temporary file is left behind
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// The name of [`write_atomic`]'s temporary file for a file `name`, less the process id.
fn temp_prefix(name: &str) -> String {
    format!(".{name}.tmp")
}

/// Removes the temporary files that interrupted [`write_atomic`]s of `path` left beside it (from
/// any process).
pub fn remove_stale_temporaries(path: &Path) {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let Some(name) = path.file_name() else { return };
    let prefix = temp_prefix(&name.to_string_lossy());
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Writes a value as pretty JSON atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> std::io::Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(std::io::Error::other)?;
    write_atomic(path, (s + "\n").as_bytes())
}

/// What an output path names: a folder of files or one file (whose siblings may be written too).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutKind {
    Folder,
    File,
}

/// Checks, before any simulation, that an output path can be written: a folder is not an existing
/// file (a file not an existing folder), the nearest existing folder above it is a folder, and a
/// file can be created there (a probe file, removed at once). Creates nothing that stays: a long
/// run does not find out at its end that its `--out` was unusable.
pub fn check_out_path(path: &Path, kind: OutKind) -> Result<(), String> {
    let shown = path.display();
    match kind {
        OutKind::Folder if path.is_file() => return Err(format!("--out {shown}: is a file, not a folder")),
        OutKind::File if path.is_dir() => return Err(format!("--out {shown}: is a folder, not a file")),
        _ => {}
    }
    let start = match kind {
        OutKind::Folder => path,
        OutKind::File => path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")),
    };
    let mut at = start;
    while !at.exists() {
        match at.parent().filter(|p| !p.as_os_str().is_empty()) {
            Some(p) => at = p,
            None => {
                at = Path::new(".");
                break;
            }
        }
    }
    if !at.is_dir() {
        return Err(format!("--out {shown}: {} is a file, so no folder can be made below it", at.display()));
    }
    let probe = at.join(format!(".gpu-dem-write-probe-{}", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(format!("--out {shown}: cannot write in {}: {e}", at.display())),
    }
}

thread_local! {
    /// The run folders [`new_run_dir`] reserved on this thread (a command runs its choice of
    /// folder on the thread that called it).
    static RESERVED: std::cell::RefCell<Vec<PathBuf>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A new run folder `runs/<prefix>-<n>`, reserved: it is created at once (an atomic create that
/// fails where the folder exists), so two commands started side by side never choose the same
/// folder. A command that fails leaves no empty reserved folder ([`release_reserved_dirs`]).
/// Where `runs/` cannot be written the first free name is returned unreserved, and the command's
/// own check of its output path names the problem.
pub fn new_run_dir(prefix: &str) -> PathBuf {
    let base = PathBuf::from("runs");
    let _ = std::fs::create_dir_all(&base);
    for n in 1.. {
        let d = base.join(format!("{prefix}-{n:03}"));
        match std::fs::create_dir(&d) {
            Ok(()) => {
                RESERVED.with(|r| r.borrow_mut().push(d.clone()));
                return d;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(_) if !d.exists() => return d,
            Err(_) => continue,
        }
    }
    unreachable!()
}

/// Ends the reservations of this thread's run folders; with `remove_empty` (a command that
/// failed) removes those still empty.
pub fn release_reserved_dirs(remove_empty: bool) {
    for d in RESERVED.with(|r| std::mem::take(&mut *r.borrow_mut())) {
        if remove_empty {
            // remove_dir removes only an empty folder
            let _ = std::fs::remove_dir(&d);
        }
    }
}

/// The sets of files the lab commands write into a folder, each marked by its summary file (written
/// last): `specimen`, `bending` / `compression`, `rate-study`. Names as in [`remove_earlier_set`].
const FILE_SETS: [(&str, &[&str]); 3] = [
    ("specimen.json", &["specimen.png", "particles.vtk", "bonds.vtk"]),
    (
        "result.json",
        &[
            "curve.csv",
            "broken_bonds.csv",
            "curve.png",
            "crack_peak.png",
            "crack_end.png",
            "particles_peak.vtk",
            "bonds_peak.vtk",
            "particles_end.vtk",
            "bonds_end.vtk",
        ],
    ),
    ("rate.json", &["rate.md", "rate.png", "curve-*.csv"]),
];

/// Before a command writes its set (summary file `own`) into a folder used before: removes the
/// whole set of any other command found there (its summary and the files of its set), so that a
/// folder never holds the files of two commands' runs side by side. A checkpoint is kept.
pub fn remove_other_sets(out: &Path, own: &str) -> std::io::Result<()> {
    for (marker, files) in FILE_SETS {
        if marker != own {
            remove_earlier_set(out, marker, files)?;
        }
    }
    Ok(())
}

/// Before a command writes its set of files into a folder used before: where the folder holds an
/// earlier set's summary file `marker` (written last, it marks a whole set), removes it first (a
/// failure while the new set is written then never leaves new files beside the old summary) and
/// the other files of that set this run will not write again (`stale`: exact names, or
/// `prefix*suffix` with one `*`). A folder without the summary loses nothing.
pub fn remove_earlier_set(out: &Path, marker: &str, stale: &[&str]) -> std::io::Result<()> {
    let gone = |p: &Path| match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(std::io::Error::new(e.kind(), format!("removing the earlier run's {}: {e}", p.display()))),
        _ => Ok(()),
    };
    // only a folder that holds an earlier set (its summary) loses files by name or pattern
    if !out.join(marker).is_file() {
        return Ok(());
    }
    gone(&out.join(marker))?;
    let Ok(entries) = std::fs::read_dir(out) else { return Ok(()) };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let matches = stale.iter().any(|pat| match pat.split_once('*') {
            Some((pre, suf)) => name.len() >= pre.len() + suf.len() && name.starts_with(pre) && name.ends_with(suf),
            None => name == *pat,
        });
        if matches && e.path().is_file() {
            gone(&e.path())?;
        }
    }
    Ok(())
}
