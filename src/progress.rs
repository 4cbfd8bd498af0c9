//! Progress on stderr for long runs: a bar (or a spinner where the amount of work is unknown)
//! that appears only on a terminal, only when not `--quiet`, and only once the run has taken
//! more than a second, so that short runs print nothing but their summary.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::Duration;

/// How long a run goes before its progress is drawn.
const SHOW_AFTER: Duration = Duration::from_secs(1);

/// One progress display for a whole command, moved through its stages.
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A display that draws when `enabled` and stderr is a terminal.
    pub fn new(enabled: bool) -> Progress {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
            bar.enable_steady_tick(Duration::from_millis(200));
            // Drawn from the first second on, whatever the stage is doing then.
            let later = bar.clone();
            std::thread::spawn(move || {
                std::thread::sleep(SHOW_AFTER);
                if !later.is_finished() {
                    later.set_draw_target(ProgressDrawTarget::stderr());
                }
            });
            bar
        });
        Progress { bar }
    }

    /// Starts a stage: a bar over `len` steps, or a spinner where `len` is `None`.
    pub fn stage(&self, message: &str, len: Option<u64>) {
        let Some(bar) = &self.bar else { return };
        let style = match len {
            Some(_) => ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({eta} left)")
                .map(|s| s.progress_chars("=> ")),
            None => ProgressStyle::with_template("{spinner} {msg} ({elapsed})"),
        };
        if let Ok(style) = style {
            bar.set_style(style);
        }
        bar.set_length(len.unwrap_or(0));
        bar.set_position(0);
        bar.set_message(message.to_owned());
    }

    /// Moves the current stage's bar to `pos` steps done.
    pub fn set(&self, pos: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(pos);
        }
    }

    /// A handle the solver can call from any thread with the number of steps done.
    pub fn hook(&self) -> Option<impl Fn(u64) + Send + Sync + use<>> {
        let bar = self.bar.clone()?;
        Some(move |pos: u64| bar.set_position(pos))
    }

    /// Prints a line on stderr, above the display while it is drawn.
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    /// Removes the display, leaving the terminal as it was.
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}
