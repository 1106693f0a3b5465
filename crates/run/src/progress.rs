//! What a run shows while it trains: a progress bar on a terminal, a plain line every
//! ten seconds when stderr is not one (logs, CI), or nothing.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How much a run reports while it trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// A progress bar on a terminal, plain periodic lines otherwise.
    Auto,
    /// Nothing.
    Quiet,
}

/// Reports the position of a run in its budget (episodes, steps, batches).
pub struct Reporter {
    bar: Option<indicatif::ProgressBar>,
    plain: bool,
    label: String,
    unit: &'static str,
    total: u64,
    last_line: Instant,
}

/// Between two plain lines.
const PLAIN_EVERY: Duration = Duration::from_secs(10);

impl Reporter {
    /// A reporter for a run called `label` that counts `unit`s up to `total`,
    /// starting at `position` (a resumed run).
    pub fn new(
        mode: Progress,
        label: String,
        unit: &'static str,
        total: u64,
        position: u64,
    ) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (mode == Progress::Auto && terminal).then(|| {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] [{bar:30}] {pos}/{len} {msg} ({eta} left)",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(label.clone());
            bar.set_position(position.min(total));
            bar
        });
        Self {
            bar,
            plain: mode == Progress::Auto && !terminal,
            label,
            unit,
            total,
            last_line: Instant::now(),
        }
    }

    /// Moves to `position`; `message` (called only when something is shown) says how
    /// the run is doing.
    pub fn update(&mut self, position: u64, message: impl FnOnce() -> String) {
        if let Some(bar) = &self.bar {
            bar.set_position(position.min(self.total));
            bar.set_message(message());
        } else if self.plain && self.last_line.elapsed() >= PLAIN_EVERY {
            eprintln!(
                "{}: {} {position}/{}, {}",
                self.label,
                self.unit,
                self.total,
                message()
            );
            self.last_line = Instant::now();
        }
    }

    /// Removes the bar.
    pub fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
