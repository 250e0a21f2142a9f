//! Progress reports out of the core, and the one way in: a request to stop.

/// Where a running scene is.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Progress {
    /// Which solve of the scene (0-based; an interaction scene has three).
    pub solve: usize,
    pub solves: usize,
    /// Load step (1-based) and the number of steps.
    pub step: usize,
    pub steps: usize,
    /// Iteration within the step.
    pub iteration: usize,
    /// 0; 1 while a solve is made again with the load path's linkages
    /// solved, after the solve without them drew one taut (its steps count
    /// from 1 again).
    pub attempt: usize,
    /// Current max residual force `max_i |dE/dr_i|`.
    pub max_force: f64,
    /// Current objective `E_s + E_b + E_d'` (where the solver has it; NaN
    /// otherwise), so observers can watch the descent.
    pub energy: f64,
}

/// The observer's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// Receives progress; may ask the core to stop (cancellation, time limits).
/// Called at every iteration: implementations must be cheap (throttle there).
pub trait Observer {
    fn progress(&mut self, p: &Progress) -> Flow;
}

/// Observes nothing, never stops.
pub struct NoObserver;

impl Observer for NoObserver {
    fn progress(&mut self, _: &Progress) -> Flow {
        Flow::Continue
    }
}

impl<F: FnMut(&Progress) -> Flow> Observer for F {
    fn progress(&mut self, p: &Progress) -> Flow {
        self(p)
    }
}
