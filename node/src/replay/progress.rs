//! Progress: a bar on a terminal, plain log lines otherwise (CI, files, pipes).

use std::io::{IsTerminal, Write};
use std::time::Instant;

pub struct Progress {
    total: Option<u64>,
    tty: bool,
    start: Instant,
    last_line: Instant,
}

impl Progress {
    pub fn new(total: Option<u64>) -> Self {
        Self { total, tty: std::io::stderr().is_terminal(), start: Instant::now(), last_line: Instant::now() }
    }

    /// `done` frames so far; `note` is a short status (latest metrics).
    pub fn update(&mut self, done: u64, note: &str) {
        let elapsed = self.start.elapsed().as_secs_f64();
        let rate = done as f64 / elapsed.max(1e-9);
        if self.tty {
            let bar = match self.total {
                Some(t) if t > 0 => {
                    let filled = ((done as f64 / t as f64) * 30.0).round() as usize;
                    format!("[{}{}] {done}/{t}", "#".repeat(filled.min(30)), " ".repeat(30 - filled.min(30)))
                }
                _ => format!("{done} frames"),
            };
            eprint!("\r{bar} {rate:.2} fps {note}\x1b[K");
            let _ = std::io::stderr().flush();
        } else if self.last_line.elapsed().as_secs_f64() >= 5.0 || Some(done) == self.total {
            self.last_line = Instant::now();
            let of = self.total.map(|t| format!("/{t}")).unwrap_or_default();
            eprintln!("replay: {done}{of} frames, {rate:.2} fps, {elapsed:.0} s {note}");
        }
    }

    pub fn finish(&self) {
        if self.tty {
            eprintln!();
        }
    }
}
