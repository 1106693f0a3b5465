//! Graceful stops: after [`install`], the first SIGINT or SIGTERM asks the training
//! loops to stop at the end of the current step ([`requested`]); they write a
//! checkpoint and return, and the program exits with 128 + the signal's number (130,
//! 143). A second signal exits at once with that status. A host that embeds the loops
//! asks with [`request`], or lets [`requested`] ask it with [`set_poll`] (the Python
//! package checks for KeyboardInterrupt that way, at most every 50 ms).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// A host's check for a stop ([`set_poll`]).
type Poll = Box<dyn Fn() -> bool + Send>;

/// The host's check and when it last ran.
static POLL: Mutex<Option<(Poll, Instant)>> = Mutex::new(None);

/// How often [`requested`] runs the host's check at most.
const POLL_EVERY: Duration = Duration::from_millis(50);

/// The signals of a graceful stop, with their conventional exit statuses.
pub const SIGNALS: [(i32, &str); 2] = [(2, "SIGINT"), (15, "SIGTERM")];

struct State {
    /// Set by the first signal (or [`request`]); a signal with it set exits at once.
    asked: Arc<AtomicBool>,
    /// The number of the signal that asked (0: [`request`] without one).
    signal: Arc<AtomicUsize>,
}

fn state() -> &'static State {
    static STATE: OnceLock<State> = OnceLock::new();
    STATE.get_or_init(|| State {
        asked: Arc::new(AtomicBool::new(false)),
        signal: Arc::new(AtomicUsize::new(0)),
    })
}

/// Registers the handlers of SIGINT and SIGTERM (once; later calls do nothing).
pub fn install() -> Result<(), String> {
    static INSTALLED: Mutex<bool> = Mutex::new(false);
    let mut installed = INSTALLED.lock().unwrap_or_else(|e| e.into_inner());
    if *installed {
        return Ok(());
    }
    #[cfg(unix)]
    {
        let s = state();
        for (number, name) in SIGNALS {
            let fail = |e: std::io::Error| format!("cannot handle {name}: {e}");
            // The order matters: the exit runs only when the flag was already set.
            signal_hook::flag::register_conditional_shutdown(number, 128 + number, s.asked.clone())
                .map_err(fail)?;
            signal_hook::flag::register_usize(number, s.signal.clone(), number as usize)
                .map_err(fail)?;
            signal_hook::flag::register(number, s.asked.clone()).map_err(fail)?;
        }
    }
    *installed = true;
    Ok(())
}

/// Asks the loops to stop as a signal would (`signal` 0 for none in particular).
pub fn request(signal: i32) {
    let s = state();
    s.signal.store(signal.max(0) as usize, Ordering::SeqCst);
    s.asked.store(true, Ordering::SeqCst);
}

/// Clears a request (a host that goes on after a stopped run).
pub fn clear() {
    let s = state();
    s.asked.store(false, Ordering::SeqCst);
    s.signal.store(0, Ordering::SeqCst);
}

/// Sets (or, with `None`, removes) a check that [`requested`] runs at most every 50
/// ms; when it returns true, a stop is asked for as by [`request`]`(2)`.
pub fn set_poll(poll: Option<Poll>) {
    let mut slot = POLL.lock().unwrap_or_else(|e| e.into_inner());
    *slot = poll.map(|p| (p, Instant::now()));
}

/// Whether a stop was asked for, and by which signal (0: by [`request`] without one).
pub fn requested() -> Option<i32> {
    let s = state();
    if !s.asked.load(Ordering::SeqCst)
        && let Ok(mut slot) = POLL.try_lock()
        && let Some((poll, last)) = slot.as_mut()
        && last.elapsed() >= POLL_EVERY
    {
        *last = Instant::now();
        if poll() {
            request(2);
        }
    }
    s.asked
        .load(Ordering::SeqCst)
        .then(|| s.signal.load(Ordering::SeqCst) as i32)
}

/// The exit status after a graceful stop asked for by `signal`: 128 + its number, 130
/// (as for SIGINT) when none is known.
pub fn exit_status(signal: i32) -> i32 {
    if signal > 0 { 128 + signal } else { 130 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_and_clear() {
        clear();
        assert_eq!(requested(), None);
        request(15);
        assert_eq!(requested(), Some(15));
        assert_eq!(exit_status(15), 143);
        assert_eq!(exit_status(0), 130);
        clear();
        assert_eq!(requested(), None);
        install().unwrap();
        install().unwrap();
        // A host's check, run at most every 50 ms.
        let calls = Arc::new(AtomicUsize::new(0));
        let counted = calls.clone();
        set_poll(Some(Box::new(move || {
            counted.fetch_add(1, Ordering::SeqCst) >= 1
        })));
        assert_eq!(requested(), None);
        std::thread::sleep(POLL_EVERY);
        assert_eq!(requested(), None);
        assert_eq!(calls.load(Ordering::SeqCst), 1);
        std::thread::sleep(POLL_EVERY);
        assert_eq!(requested(), Some(2));
        set_poll(None);
        clear();
    }
}
