//! Progress output: an indicatif bar with ETA on a TTY, one plain line per step otherwise.
use std::io::IsTerminal;
use std::time::Instant;

/// A progress reporter for `total` steps of `what`.
pub(crate) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    what: String,
    total: u64,
    start: Instant,
    last_plain: Instant,
}

impl Progress {
    /// Start reporting; draws a bar only when stderr is a terminal.
    pub(crate) fn new(what: &str, total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total);
            let style = indicatif::ProgressStyle::with_template(
                "{msg:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {prefix}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
            b.set_style(style);
            b.set_message(what.to_string());
            b
        });
        Progress {
            bar,
            what: what.to_string(),
            total,
            start: Instant::now(),
            last_plain: Instant::now(),
        }
    }

    /// Set the position; `info` is shown beside the bar (e.g. the running loss). Off a TTY a plain
    /// line is printed at most every 10 s.
    pub(crate) fn set(&mut self, pos: u64, info: &str) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
            b.set_prefix(info.to_string());
        } else if self.last_plain.elapsed().as_secs() >= 10 {
            self.last_plain = Instant::now();
            eprintln!("{}: {pos}/{} {info}", self.what, self.total);
        }
    }

    /// Finish the bar (a no-op off a TTY); returns the elapsed seconds.
    pub(crate) fn finish(self) -> f64 {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        self.start.elapsed().as_secs_f64()
    }
}
