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

/// Runs `step` on a worker of the current rayon pool (on this thread if it is one) and
/// returns its result.
pub fn on_pool<R: Send>(step: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| step())
}
