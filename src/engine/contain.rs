//! Panics inside a stage are that artefact's failure, not the run's end: [`run`] catches the
//! unwind and returns the panic's message and where it was raised, and while any stage runs the
//! panic hook records that text instead of printing it through the progress bar.
//!
//! The hook is installed once per process and hands panics raised outside a stage to the hook
//! it replaced. Panics on other threads that a stage waits on (rayon's workers) reach the stage
//! thread with their payload; the hook matched them to their location by message.

use std::panic::{AssertUnwindSafe, PanicHookInfo};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, Once};

/// Stages running now.
static RUNNING: AtomicUsize = AtomicUsize::new(0);
/// Panics raised while a stage ran, `(message, location)`, not yet claimed.
static RAISED: Mutex<Vec<(String, String)>> = Mutex::new(Vec::new());
static HOOK: Once = Once::new();

/// Runs `work`, turning a panic into `Err("panicked at FILE:LINE:COL: MESSAGE")`.
pub(crate) fn run<R>(work: impl FnOnce() -> R) -> Result<R, String> {
    HOOK.call_once(install);
    RUNNING.fetch_add(1, Ordering::SeqCst);
    let out = std::panic::catch_unwind(AssertUnwindSafe(work));
    RUNNING.fetch_sub(1, Ordering::SeqCst);
    out.map_err(|payload| {
        let message = message_of(payload.as_ref());
        let mut raised = RAISED.lock().unwrap_or_else(|p| p.into_inner());
        match raised.iter().position(|(m, _)| *m == message) {
            Some(k) => format!("panicked at {}: {message}", raised.remove(k).1),
            None => format!("panicked: {message}"),
        }
    })
}

fn install() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info: &PanicHookInfo<'_>| {
        if RUNNING.load(Ordering::SeqCst) == 0 {
            return previous(info);
        }
        let at = info.location().map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column())).unwrap_or_default();
        let mut raised = RAISED.lock().unwrap_or_else(|p| p.into_inner());
        raised.push((message_of(info.payload()), at));
        // Unclaimed records (a panic some stage caught itself) stay bounded.
        if raised.len() > 64 {
            raised.remove(0);
        }
    }));
}

fn message_of(payload: &(dyn std::any::Any + Send)) -> String {
    match (payload.downcast_ref::<&str>(), payload.downcast_ref::<String>()) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "a panic without a message".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_its_message_and_location() {
        let e = run(|| -> u32 { panic!("the {} went wrong", "thing") }).unwrap_err();
        assert!(e.starts_with("panicked at src/engine/contain.rs:"), "{e}");
        assert!(e.ends_with(": the thing went wrong"), "{e}");
        assert_eq!(run(|| 7), Ok(7));
    }

    #[test]
    fn a_panic_on_a_rayon_worker_is_located_too() {
        use rayon::prelude::*;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let e = pool
            .install(|| {
                run(|| (0..64u32).into_par_iter().map(|i| if i == 63 { panic!("worker {i}") } else { i }).sum::<u32>())
            })
            .unwrap_err();
        assert!(e.contains("src/engine/contain.rs:") && e.ends_with(": worker 63"), "{e}");
    }
}
