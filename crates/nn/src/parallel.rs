//! Where a training step runs: on a worker of the rayon pool.
//!
//! A fork-join called from a thread outside the pool (the program's main thread) hands
//! its work to the pool and sleeps on a lock until the pool is done; called from a
//! worker, it pushes its second half for the other workers to steal and runs the first
//! itself. On this project's 2-core machine a `rayon::join` of two 200 µs halves cost
//! 10–12 µs more than its halves from the main thread, 50–75 µs after a 100 µs serial
//! stretch (the workers had gone to sleep), and 2–8 µs from a worker; an off-policy
//! step makes about ten fork-joins (the twin critics side by side, the products split
//! by rows). So the training loops run each step through [`on_pool`]. Where a step
//! runs changes no result: every parallel part splits its work the same way on any
//! thread.

use std::cell::Cell;

thread_local! {
    /// Whether this thread runs a step that [`on_pool`] moved onto the pool.
    static RUNS_STEP: Cell<bool> = const { Cell::new(false) };
}

/// Runs `step` on a worker of the current rayon pool and returns its result. Called
/// from a worker (a run among others, as in an experiment grid), it runs `step` there
/// as it is: the caller's tasks are the parallelism.
pub fn on_pool<R: Send>(step: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        return step();
    }
    rayon::scope(|_| {
        let _step = StepMark::enter();
        step()
    })
}

/// Whether a product called here should split its work over the pool: off the pool
/// (the main thread), or on the worker that runs an [`on_pool`] step — not inside a
/// task of a caller that already parallelises, where splitting only adds overhead.
pub fn may_split() -> bool {
    rayon::current_thread_index().is_none() || RUNS_STEP.with(Cell::get)
}

/// Marks this thread as running an [`on_pool`] step until dropped (also on a panic).
struct StepMark(bool);

impl StepMark {
    fn enter() -> Self {
        Self(RUNS_STEP.with(|mark| mark.replace(true)))
    }
}

impl Drop for StepMark {
    fn drop(&mut self) {
        RUNS_STEP.with(|mark| mark.set(self.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_runs_on_a_marked_worker_and_the_mark_ends_with_it() {
        // From this test's thread (off the pool), the step runs on a worker, marked.
        let (worker, split) = on_pool(|| (rayon::current_thread_index(), may_split()));
        assert!(worker.is_some() && split);
        assert!(may_split(), "off the pool");
        // Tasks of the pool are unmarked, also on the worker that ran the step.
        assert_eq!(rayon::join(may_split, may_split), (false, false));
        // on_pool inside a task runs the step there, unmarked.
        assert!(!rayon::join(|| on_pool(may_split), || ()).0);
    }
}
