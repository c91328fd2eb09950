//! Progress lines for runs whose stderr is not a terminal (a log file, `nohup`, CI).
//!
//! The progress bar draws only on a terminal; a long run written to a log would otherwise say
//! nothing between its first line and its summary. [`LineLog`] prints a plain line to stderr at
//! most once per interval (`--log-every SECONDS`, default 60) when stderr is not a terminal and
//! the run is not `--quiet`. What it prints never reaches a result file.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The default interval between progress lines, seconds.
pub const DEFAULT_LOG_EVERY_S: f64 = 60.0;

/// The interval in microseconds; 0: no lines.
static LOG_EVERY_US: AtomicU64 = AtomicU64::new((DEFAULT_LOG_EVERY_S * 1e6) as u64);

/// Checks a `--log-every` value (seconds, finite, >= 0; 0 turns the lines off).
pub fn check_log_every(seconds: f64) -> Result<(), String> {
    if seconds.is_finite() && seconds >= 0.0 {
        Ok(())
    } else {
        Err(format!("--log-every: must be a number of seconds >= 0 (0: no progress lines), got {seconds}"))
    }
}

/// Sets the interval for the lines of every later [`LineLog`] of this process (after
/// [`check_log_every`]).
pub fn set_log_every(seconds: f64) {
    LOG_EVERY_US.store((seconds * 1e6).round() as u64, Ordering::Relaxed);
}

/// Prints a line at most once per interval (see the module).
pub struct LineLog {
    every: Option<Duration>,
    last: Instant,
    start: Instant,
}

impl LineLog {
    /// A log that prints when the run is not quiet, stderr is not a terminal and the interval is
    /// above 0; otherwise it stays silent.
    pub fn new(quiet: bool) -> LineLog {
        let us = LOG_EVERY_US.load(Ordering::Relaxed);
        let on = !quiet && us > 0 && !std::io::stderr().is_terminal();
        let now = Instant::now();
        LineLog {
            every: on.then(|| Duration::from_micros(us)),
            last: now,
            start: now,
        }
    }

    /// Whether this log prints at all.
    pub fn enabled(&self) -> bool {
        self.every.is_some()
    }

    /// Prints a line at once (when enabled), prefixed by the time since the log began.
    pub fn line(&mut self, text: &str) {
        if self.every.is_some() {
            self.last = Instant::now();
            eprintln!("[{}] {text}", hms(self.start.elapsed()));
        }
    }

    /// Prints the line `text` builds when the interval has passed since the last line.
    pub fn tick(&mut self, text: impl FnOnce() -> String) {
        if let Some(every) = self.every {
            if self.last.elapsed() >= every {
                self.line(&text());
            }
        }
    }
}

/// `h:mm:ss`.
pub fn hms(d: Duration) -> String {
    let s = d.as_secs();
    format!("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}
