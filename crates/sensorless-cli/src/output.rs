//! Output helpers: files in the chosen directory and a progress bar on standard error.

use std::io::Write;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Writes `text` to `path`, creating the parent directory.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), String> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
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
        if *shown != pct {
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
