//! Output helpers: a staging directory that replaces the output directory only once every file is
//! written, and a progress bar on standard error.

pub(crate) use sensorless_sim::trace::polarity_name;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The files of one run, written into a hidden sibling of the output directory and moved into place
/// by [`Staging::commit`], so that the output directory holds either the previous run's files or this
/// run's, never a mixture. Dropped without a commit, it removes what it wrote.
pub(crate) struct Staging {
    out: PathBuf,
    tmp: PathBuf,
    old: PathBuf,
    committed: bool,
}

impl Staging {
    /// Prepares `out` for the files `names`. An existing `out` must be a directory holding none but
    /// such files: it is replaced whole, and nothing else may be lost with it.
    pub(crate) fn new(out: &Path, names: &[&str]) -> Result<Self, String> {
        let shown = out.display();
        let name = out.file_name().ok_or_else(|| format!("--out {shown}: must name a directory"))?;
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        match std::fs::symlink_metadata(out) {
            Ok(m) if !m.is_dir() => return Err(format!("--out {shown}: exists and is not a directory")),
            Ok(_) => {
                let entries = std::fs::read_dir(out).map_err(|e| format!("cannot read {shown}: {e}"))?;
                for entry in entries {
                    let entry = entry.map_err(|e| format!("cannot read {shown}: {e}"))?;
                    let file = entry.file_name();
                    if !names.iter().any(|n| file == *n) {
                        return Err(format!(
                            "--out {shown}: holds {}, which this command does not write; the directory is \
                             replaced whole, so choose a new or an output directory",
                            file.to_string_lossy()
                        ));
                    }
                }
            }
            Err(_) => {}
        }
        std::fs::create_dir_all(&parent).map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
        let hidden = |what: &str| {
            let mut n = std::ffi::OsString::from(".");
            n.push(name);
            n.push(format!(".{what}-{}", std::process::id()));
            parent.join(n)
        };
        let (tmp, old) = (hidden("partial"), hidden("previous"));
        // A leftover of a killed run with the same process id.
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir(&tmp).map_err(|e| format!("cannot create {}: {e}", tmp.display()))?;
        Ok(Self { out: out.to_path_buf(), tmp, old, committed: false })
    }

    /// A buffered writer for the staged file `name`.
    pub(crate) fn create(&self, name: &str) -> Result<Writer, String> {
        let path = self.tmp.join(name);
        let file = File::create(&path).map_err(|e| format!("cannot write {}: {e}", self.shown(name)))?;
        Ok(Writer { inner: BufWriter::new(file), name: self.shown(name) })
    }

    /// Writes the staged file `name`.
    pub(crate) fn write(&self, name: &str, text: &str) -> Result<(), String> {
        self.write_bytes(name, text.as_bytes())
    }

    /// Writes the staged file `name` (binary contents).
    pub(crate) fn write_bytes(&self, name: &str, bytes: &[u8]) -> Result<(), String> {
        let mut w = self.create(name)?;
        w.write_bytes(bytes)?;
        w.finish()
    }

    fn shown(&self, name: &str) -> String {
        self.out.join(name).display().to_string()
    }

    /// Moves the staged files into place: the previous directory aside, the new one in, the previous
    /// one removed (or put back if the new one cannot move in).
    pub(crate) fn commit(mut self) -> Result<(), String> {
        let shown = self.out.display().to_string();
        let had_previous = self.out.exists();
        if had_previous {
            std::fs::rename(&self.out, &self.old).map_err(|e| format!("cannot replace {shown}: {e}"))?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.out) {
            if had_previous {
                let _ = std::fs::rename(&self.old, &self.out);
            }
            return Err(format!("cannot move the new files into {shown}: {e}"));
        }
        self.committed = true;
        if had_previous && let Err(e) = std::fs::remove_dir_all(&self.old) {
            eprintln!("warning: cannot remove the previous outputs {}: {e}", self.old.display());
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// A staged file being written; errors name the file as it will be called.
pub(crate) struct Writer {
    inner: BufWriter<File>,
    name: String,
}

impl Writer {
    pub(crate) fn write(&mut self, text: &str) -> Result<(), String> {
        self.write_bytes(text.as_bytes())
    }

    pub(crate) fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), String> {
        self.inner.write_all(bytes).map_err(|e| format!("cannot write {}: {e}", self.name))
    }

    pub(crate) fn finish(mut self) -> Result<(), String> {
        self.inner.flush().map_err(|e| format!("cannot write {}: {e}", self.name))
    }
}

/// A thread-safe progress bar that redraws only when the percentage changes.
pub(crate) struct Progress {
    label: &'static str,
    total: usize,
    done: AtomicUsize,
    shown: Mutex<usize>,
}

impl Progress {
    pub(crate) fn new(label: &'static str, total: usize) -> Self {
        Self { label, total: total.max(1), done: AtomicUsize::new(0), shown: Mutex::new(usize::MAX) }
    }

    pub(crate) fn tick(&self) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        let pct = done * 100 / self.total;
        let Ok(mut shown) = self.shown.lock() else { return };
        // Threads reach the lock in any order: a count behind the one shown is not drawn.
        if *shown == usize::MAX || pct > *shown {
            *shown = pct;
            let bar = "#".repeat(pct / 4) + &" ".repeat(25 - pct / 4);
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r{} [{bar}] {pct:3}% ({done}/{})", self.label, self.total);
            let _ = err.flush();
        }
    }

    pub(crate) fn finish(&self) {
        let _ = writeln!(std::io::stderr());
    }
}
