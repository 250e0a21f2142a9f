//! A progress bar on stderr for long solves, shown only when stderr is a
//! terminal (the CLI decides; see [`TermProgress::if_terminal`]).

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use crate::observer::{Flow, Observer, Progress};

/// Draws `[#####.....] solve 1/1  step 3/10  it 12  |F| 1.2e-5  4.1 s`,
/// redrawn at most ten times a second, erased by [`TermProgress::finish`].
pub struct TermProgress {
    start: Instant,
    last: Option<Instant>,
    every: Duration,
    width: usize,
    drawn: bool,
    out: Box<dyn Write + Send>,
}

impl TermProgress {
    /// A bar on stderr, or `None` when stderr is not a terminal.
    pub fn if_terminal() -> Option<TermProgress> {
        if std::io::stderr().is_terminal() {
            Some(TermProgress::new(Box::new(std::io::stderr())))
        } else {
            None
        }
    }

    /// A bar written to `out` (tests).
    pub fn new(out: Box<dyn Write + Send>) -> TermProgress {
        TermProgress {
            start: Instant::now(),
            last: None,
            every: Duration::from_millis(100),
            width: 30,
            drawn: false,
            out,
        }
    }

    /// Fraction done: whole solves, then whole steps of the current solve.
    pub fn fraction(p: &Progress) -> f64 {
        let solves = p.solves.max(1) as f64;
        let steps = p.steps.max(1) as f64;
        let step_done = p.step.saturating_sub(1) as f64;
        ((p.solve as f64 + step_done / steps) / solves).clamp(0.0, 1.0)
    }

    /// The bar line for `p` (without the carriage return).
    pub fn line(&self, p: &Progress) -> String {
        let f = Self::fraction(p);
        let fill = (f * self.width as f64).round() as usize;
        format!(
            "[{}{}] {:3.0}%  solve {}/{}  step {}/{}{}  it {}  |F| {:.1e}  {:.1} s",
            "#".repeat(fill),
            ".".repeat(self.width - fill.min(self.width)),
            100.0 * f,
            p.solve + 1,
            p.solves.max(1),
            p.step,
            p.steps,
            // The solve made again with the load path's linkages.
            if p.attempt > 0 { " again" } else { "" },
            p.iteration,
            p.max_force,
            self.start.elapsed().as_secs_f64()
        )
    }

    /// Erases the bar.
    pub fn finish(&mut self) {
        if self.drawn {
            let _ = write!(self.out, "\r\x1b[2K");
            let _ = self.out.flush();
            self.drawn = false;
        }
    }
}

impl Observer for TermProgress {
    fn progress(&mut self, p: &Progress) -> Flow {
        let now = Instant::now();
        if self
            .last
            .is_none_or(|t| now.duration_since(t) >= self.every)
        {
            self.last = Some(now);
            let line = self.line(p);
            let _ = write!(self.out, "\r\x1b[2K{line}");
            let _ = self.out.flush();
            self.drawn = true;
        }
        Flow::Continue
    }
}

impl Drop for TermProgress {
    fn drop(&mut self) {
        self.finish();
    }
}
